"""The motion file: a whole-body SMPL-X performance plus the bow, as a validated `Motion`.

Format (`.npz`, never pickled): AMASS-style `poses` (T,165) axis-angle [root 3, body 63, jaw 3,
eyes 6, left hand 45, right hand 45], `trans` (T,3) m, `betas` (10,), `gender`,
`mocap_framerate`; plus `bow_dir` (T,3) unit frog→tip, `format` and `format_version`; optional
`f0`, `contact_string`, `contact_fraction`, `audio_sha256`. A file without a bow (raw SMPL-X
exports such as SPD-GEN's) loads with `bow_dir = None`.
"""

from __future__ import annotations

import os
import tempfile
import zipfile
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import torch

from elgar_phys import skeleton
from elgar_phys.rotations import (
    axis_angle_to_matrix,
    axis_angle_to_rot6d,
    matrix_to_axis_angle,
    rot6d_to_matrix,
)

FORMAT_TAG = "elgar-phys-motion"
FORMAT_VERSION = 1
POSE_DIM = skeleton.NUM_JOINTS * 3
MODEL_DIM = len(skeleton.MODEL_JOINTS) * 6 + 3  # 309
CONVERSION_BLOCK_FRAMES = 4096  # frames converted from the model vector at once


class MotionError(ValueError):
    """A motion file or array that cannot be used; the message is meant for the user."""


@dataclass
class Motion:
    poses: np.ndarray  # (T, 165) axis-angle
    trans: np.ndarray  # (T, 3)
    betas: np.ndarray  # (10,)
    fps: float = 30.0
    gender: str = "neutral"
    bow_dir: np.ndarray | None = None  # (T, 3) unit vectors, or None when there is no bow
    f0: np.ndarray | None = None  # (T,) Hz, 0 where unvoiced
    contact_string: np.ndarray | None = None  # (T,) int, -1 none, 0 C .. 3 A
    contact_fraction: np.ndarray | None = None  # (T,) vibrating fraction, 1 = open
    audio_sha256: str | None = None

    def __post_init__(self) -> None:
        validate(self)

    @property
    def num_frames(self) -> int:
        return int(self.poses.shape[0])

    @property
    def duration_s(self) -> float:
        return self.num_frames / self.fps

    def axis_angles(self) -> np.ndarray:
        """(T, 55, 3)."""
        return self.poses.reshape(-1, skeleton.NUM_JOINTS, 3)

    def rotation_matrices(self, dtype: torch.dtype = torch.float64) -> torch.Tensor:
        return axis_angle_to_matrix(torch.as_tensor(self.axis_angles(), dtype=dtype))

    def with_bow(self, bow_dir: np.ndarray) -> Motion:
        return replace(self, bow_dir=np.asarray(bow_dir, dtype=np.float64))

    def slice(self, start: int, stop: int) -> Motion:
        def cut(a: np.ndarray | None) -> np.ndarray | None:
            return None if a is None else a[start:stop]

        return replace(self, poses=self.poses[start:stop], trans=self.trans[start:stop],
                       bow_dir=cut(self.bow_dir), f0=cut(self.f0),
                       contact_string=cut(self.contact_string),
                       contact_fraction=cut(self.contact_fraction))


def _fail(msg: str) -> None:
    raise MotionError(msg)


def _check_array(name: str, a: np.ndarray, shape: tuple[int | None, ...]) -> None:
    if a.dtype == object or not np.issubdtype(a.dtype, np.number):
        _fail(f"'{name}' must be numeric, got dtype {a.dtype}")
    if a.ndim != len(shape) or any(s is not None and s != d for s, d in zip(shape, a.shape,
                                                                              strict=True)):
        want = "(" + ", ".join("T" if s is None else str(s) for s in shape) + ")"
        _fail(f"'{name}' has shape {a.shape}, expected {want}")
    if not np.all(np.isfinite(a)):
        _fail(f"'{name}' contains NaN or Inf")


def validate(m: Motion) -> None:
    """Normalise dtypes in place and raise `MotionError` on anything unusable."""
    m.poses = np.asarray(m.poses)
    _check_array("poses", m.poses, (None, POSE_DIM))
    t = m.poses.shape[0]
    if t == 0:
        _fail("the motion has no frames")
    m.trans = np.asarray(m.trans)
    _check_array("trans", m.trans, (t, 3))
    m.betas = np.asarray(m.betas).reshape(-1)
    _check_array("betas", m.betas, (None,))
    if m.betas.size < skeleton.NUM_BETAS:
        m.betas = np.concatenate([m.betas, np.zeros(skeleton.NUM_BETAS - m.betas.size)])
    m.betas = m.betas[: skeleton.NUM_BETAS].astype(np.float64)
    if not np.isfinite(m.fps) or m.fps <= 0:
        _fail(f"frame rate must be positive, got {m.fps}")
    m.fps = float(m.fps)
    m.poses = m.poses.astype(np.float64)
    m.trans = m.trans.astype(np.float64)
    if m.bow_dir is not None:
        m.bow_dir = np.asarray(m.bow_dir)
        _check_array("bow_dir", m.bow_dir, (t, 3))
        norm = np.linalg.norm(m.bow_dir, axis=-1, keepdims=True)
        if np.any(norm < 1e-6):
            first = int(np.argmax(norm[:, 0] < 1e-6))
            _fail(f"'bow_dir' has a zero vector (first at frame {first})")
        m.bow_dir = (m.bow_dir / norm).astype(np.float64)
    for name in ("f0", "contact_string", "contact_fraction"):
        a = getattr(m, name)
        if a is not None:
            a = np.asarray(a)
            _check_array(name, a, (t,))
            setattr(m, name, a)
    if m.contact_string is not None:
        m.contact_string = m.contact_string.astype(np.int64)
        if np.any((m.contact_string < -1) | (m.contact_string > 3)):
            _fail("'contact_string' must be -1 (none) or 0..3 (C, G, D, A)")


def _open_npz(path: Path) -> dict[str, np.ndarray]:
    if not path.exists():
        _fail(f"{path}: no such file")
    if path.is_dir():
        _fail(f"{path}: is a directory, expected a .npz motion file")
    if not zipfile.is_zipfile(path):
        _fail(f"{path}: not an .npz archive")
    try:
        with np.load(path, allow_pickle=False) as data:
            return {k: data[k] for k in data.files}
    except ValueError as err:
        if "allow_pickle" in str(err):
            _fail(f"{path}: holds pickled object arrays, which are refused for safety")
        _fail(f"{path}: unreadable npz ({err})")
    except (OSError, zipfile.BadZipFile, EOFError) as err:
        _fail(f"{path}: unreadable npz ({err})")
    raise AssertionError("unreachable")


def _scalar(data: dict[str, np.ndarray], key: str, default):
    if key not in data:
        return default
    a = data[key]
    if a.size != 1:
        _fail(f"'{key}' must be a scalar")
    return a.reshape(()).item()


def load_bow_dir(path: str | Path) -> np.ndarray:
    """`bow_dir` (T,3) from a `.npy` array, or an `.npz` with `bow_dir` or `bow_frog`/`bow_tip`."""
    path = Path(path)
    if path.suffix == ".npy":
        if not path.exists():
            _fail(f"{path}: no such file")
        try:
            return np.load(path, allow_pickle=False)
        except ValueError as err:
            _fail(f"{path}: unreadable bow array ({err})")
    data = _open_npz(path)
    if "bow_dir" in data:
        return data["bow_dir"]
    if "bow_frog" in data and "bow_tip" in data:
        return data["bow_tip"] - data["bow_frog"]
    _fail(f"{path}: has neither 'bow_dir' nor 'bow_frog'/'bow_tip'")
    raise AssertionError("unreachable")


def load_motion(path: str | Path, bow: str | Path | np.ndarray | None = None) -> Motion:
    """Load and validate a motion file; `bow` (array or file) supplies or overrides `bow_dir`."""
    path = Path(path)
    data = _open_npz(path)
    if "poses" not in data:
        _fail(f"{path}: missing 'poses' (T,165)")
    if "trans" not in data:
        _fail(f"{path}: missing 'trans' (T,3)")
    fmt = data.get("format")
    if fmt is not None and str(fmt) == FORMAT_TAG:
        version = int(_scalar(data, "format_version", FORMAT_VERSION))
        if version > FORMAT_VERSION:
            _fail(f"{path}: format version {version} is newer than this tool ({FORMAT_VERSION})")
    bow_dir = data.get("bow_dir")
    if bow is not None:
        bow_dir = bow if isinstance(bow, np.ndarray) else load_bow_dir(bow)
    sha = data.get("audio_sha256")
    try:
        fps = float(_scalar(data, "mocap_framerate", _scalar(data, "fps", 30.0)))
        return Motion(
            poses=data["poses"], trans=data["trans"],
            betas=data.get("betas", np.zeros(skeleton.NUM_BETAS)), fps=fps,
            gender=str(_scalar(data, "gender", "neutral")), bow_dir=bow_dir,
            f0=data.get("f0"), contact_string=data.get("contact_string"),
            contact_fraction=data.get("contact_fraction"),
            audio_sha256=None if sha is None else str(sha),
        )
    except (TypeError, ValueError) as err:
        if isinstance(err, MotionError):
            raise MotionError(f"{path}: {err}") from None
        _fail(f"{path}: {err}")
    raise AssertionError("unreachable")


def save_motion(motion: Motion, path: str | Path) -> Path:
    """Write atomically (temp file + rename), so a failed write never leaves half a file."""
    validate(motion)
    path = Path(path)
    if path.suffix != ".npz":
        path = path.with_suffix(path.suffix + ".npz") if path.suffix else path.with_suffix(".npz")
    arrays: dict[str, np.ndarray] = {
        "poses": motion.poses.astype(np.float32), "trans": motion.trans,
        "betas": motion.betas.astype(np.float32), "gender": np.asarray(motion.gender),
        "mocap_framerate": np.asarray(motion.fps), "format": np.asarray(FORMAT_TAG),
        "format_version": np.asarray(FORMAT_VERSION),
    }
    a = motion.axis_angles()
    arrays["pose_body"] = a[:, 1:22].reshape(-1, 63).astype(np.float32)
    arrays["pose_hand"] = a[:, 25:55].reshape(-1, 90).astype(np.float32)
    arrays["root_orient"] = a[:, 0].astype(np.float32)
    for name in ("bow_dir", "f0", "contact_string", "contact_fraction"):
        v = getattr(motion, name)
        if v is not None:
            arrays[name] = v
    if motion.audio_sha256 is not None:
        arrays["audio_sha256"] = np.asarray(motion.audio_sha256)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=".tmp-", suffix=".npz", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            np.savez(f, **arrays)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def to_model_vector(motion: Motion) -> torch.Tensor:
    """(T, 309): 51 joints × 6D (body without pelvis, left hand, right hand) + bow unit vector."""
    if motion.bow_dir is None:
        _fail("the model representation needs a bow direction")
    aa = torch.as_tensor(motion.axis_angles()[:, list(skeleton.MODEL_JOINTS)])
    d6 = axis_angle_to_rot6d(aa).reshape(motion.num_frames, -1)
    return torch.cat([d6, torch.as_tensor(motion.bow_dir)], -1)


def from_model_vector(x: torch.Tensor, template: Motion | None = None,
                      body: skeleton.BodyConfig | None = None, fps: float = 30.0) -> Motion:
    """Inverse of `to_model_vector`; root pose, translation and betas come from the body config
    (or a template motion), jaw and eyes stay at rest."""
    x = torch.as_tensor(x)
    t = x.shape[0]
    body = body or skeleton.BodyConfig()
    aa = np.zeros((t, skeleton.NUM_JOINTS, 3))
    # In blocks: a long motion's rotation matrices in float64 would be ~3.7 KB a frame at once.
    for start in range(0, t, CONVERSION_BLOCK_FRAMES):
        block = x[start:start + CONVERSION_BLOCK_FRAMES, :-3].to(torch.float64)
        rot = rot6d_to_matrix(block.reshape(len(block), len(skeleton.MODEL_JOINTS), 6))
        aa[start:start + len(block), list(skeleton.MODEL_JOINTS)] = \
            matrix_to_axis_angle(rot).numpy()
    if template is not None:
        aa[:, 0] = template.axis_angles()[:t, 0]
        trans, betas, fps = template.trans[:t], template.betas, template.fps
    else:
        aa[:, 0] = np.asarray(body.root_orient)
        trans = np.tile(np.asarray(body.trans), (t, 1))
        betas = np.asarray(body.betas)
    bow = x[:, -3:].to(torch.float64).numpy()
    bow = bow / np.maximum(np.linalg.norm(bow, axis=-1, keepdims=True), 1e-9)
    return Motion(poses=aa.reshape(t, -1), trans=trans, betas=betas, fps=fps, bow_dir=bow)
