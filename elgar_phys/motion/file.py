"""The motion file: a whole-body SMPL-X performance plus the bow, as a validated `Motion`.

Format (`.npz`, never pickled): AMASS-style `poses` (T,165) axis-angle [root 3, body 63, jaw 3,
eyes 6, left hand 45, right hand 45], `trans` (T,3) m, `betas` (10,), `gender`,
`mocap_frame_rate` (also written as `mocap_framerate`; `fps` is read too),
`surface_model_type` "smplx" and AMASS's split keys `root_orient`, `pose_body`, `pose_jaw`,
`pose_eye`, `pose_hand` (checked against `poses` where a file has them); plus `bow_dir`
(T,3) unit frog→tip, `format` and `format_version`; optional `f0`, `contact_string`,
`contact_fraction`, `audio_sha256`. A file without a bow (raw SMPL-X
exports such as SPD-GEN's) loads with `bow_dir = None`.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import torch

from elgar_phys.core import atomic, inputs
from elgar_phys.core.inputs import LIMITS, NUMERIC, TEXT, ArraySpec, InputError
from elgar_phys.geometry import skeleton
from elgar_phys.geometry.rotations import (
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
    if a.dtype == object or a.dtype.kind not in NUMERIC:
        _fail(f"'{name}' must be numeric (float or integer), got dtype {a.dtype}")
    if a.ndim != len(shape) or any(s is not None and s != d for s, d in zip(shape, a.shape,
                                                                              strict=True)):
        want = "(" + ", ".join("T" if s is None else str(s) for s in shape) + ")"
        _fail(f"'{name}' has shape {a.shape}, expected {want}")
    if not np.all(np.isfinite(a)):
        _fail(f"'{name}' contains NaN or Inf")


def _check_bounds(name: str, a: np.ndarray, max_abs: float, unit: str) -> None:
    try:
        inputs.bounded(a, name, max_abs, unit)
    except InputError as err:
        _fail(str(err))


def unit_vectors(v: np.ndarray, name: str = "bow_dir") -> np.ndarray:
    """Rows of `v` scaled to unit length in float64; a row that is (near) zero is refused.

    Each row is divided by its largest component first, so a vector ×1e200 is not squared
    into an overflow (and then a zero vector)."""
    v = np.asarray(v, dtype=np.float64)
    peak = np.max(np.abs(v), axis=-1, keepdims=True)
    zero = peak[:, 0] * np.sqrt(3.0) < 1e-6
    if np.any(zero):
        _fail(f"'{name}' has a zero vector (first at frame {int(np.argmax(zero))})")
    scaled = v / peak
    return scaled / np.linalg.norm(scaled, axis=-1, keepdims=True)


def validate(m: Motion) -> None:
    """Normalise dtypes in place and raise `MotionError` on anything unusable: wrong shapes,
    NaN/Inf, and values no performance has (positions beyond `LIMITS.max_position_m`, angles
    beyond `max_angle_rad`, a frame rate outside [min_fps, max_fps])."""
    m.poses = np.asarray(m.poses)
    _check_array("poses", m.poses, (None, POSE_DIM))
    t = m.poses.shape[0]
    if t == 0:
        _fail("the motion has no frames")
    if t > LIMITS.max_frames:
        _fail(f"the motion has {t} frames, more than {LIMITS.max_frames}")
    m.trans = np.asarray(m.trans)
    _check_array("trans", m.trans, (t, 3))
    m.betas = np.asarray(m.betas).reshape(-1)
    _check_array("betas", m.betas, (None,))
    if m.betas.size < skeleton.NUM_BETAS:
        m.betas = np.concatenate([m.betas, np.zeros(skeleton.NUM_BETAS - m.betas.size)])
    m.betas = m.betas[: skeleton.NUM_BETAS].astype(np.float64)
    fps = np.asarray(m.fps)
    if isinstance(m.fps, bool | np.bool_) or fps.dtype.kind not in NUMERIC or fps.size != 1:
        _fail(f"frame rate must be a number, got {inputs.shown(m.fps)}")
    m.fps = float(fps.reshape(()))
    if not np.isfinite(m.fps) or m.fps <= 0:
        _fail(f"frame rate must be positive, got {m.fps}")
    if not LIMITS.min_fps <= m.fps <= LIMITS.max_fps:
        _fail(f"frame rate must be in [{LIMITS.min_fps:g}, {LIMITS.max_fps:g}] fps, "
              f"got {m.fps:g}")
    m.fps = float(m.fps)
    _check_bounds("poses", m.poses, LIMITS.max_angle_rad, " rad")
    _check_bounds("trans", m.trans, LIMITS.max_position_m, " m")
    _check_bounds("betas", m.betas, LIMITS.max_abs_beta, "")
    m.poses = m.poses.astype(np.float64)
    m.trans = m.trans.astype(np.float64)
    if m.bow_dir is not None:
        m.bow_dir = np.asarray(m.bow_dir)
        _check_array("bow_dir", m.bow_dir, (t, 3))
        m.bow_dir = unit_vectors(m.bow_dir)
    for name in ("f0", "contact_string", "contact_fraction"):
        a = getattr(m, name)
        if a is not None:
            a = np.asarray(a)
            _check_array(name, a, (t,))
            setattr(m, name, a)
    if m.f0 is not None:
        _check_bounds("f0", m.f0, LIMITS.max_f0_hz, " Hz")
    if m.contact_string is not None:
        m.contact_string = m.contact_string.astype(np.int64)
        if np.any((m.contact_string < -1) | (m.contact_string > 3)):
            _fail("'contact_string' must be -1 (none) or 0..3 (C, G, D, A)")
    if m.contact_fraction is not None:
        _check_bounds("contact_fraction", m.contact_fraction, 1e3, "")
    m.gender = _text("gender", m.gender)
    if m.audio_sha256 is not None:
        m.audio_sha256 = _text("audio_sha256", m.audio_sha256)


def _text(name: str, value: object) -> str:
    if not isinstance(value, str):
        _fail(f"'{name}' must be text, got {type(value).__name__}")
    try:
        return inputs.printable(value, name)
    except InputError as err:
        _fail(str(err))
    raise AssertionError("unreachable")


_FRAMES = ArraySpec(("T",))
# AMASS SMPL-X's split pose keys: (width, joints of the 55 they hold), in `poses` order.
SPLIT_POSE_KEYS: dict[str, tuple[int, tuple[int, ...]]] = {
    "root_orient": (3, (0,)),
    "pose_body": (63, skeleton.BODY_JOINTS),
    "pose_jaw": (3, (22,)),
    "pose_eye": (6, (23, 24)),
    "pose_hand": (90, skeleton.LEFT_HAND_JOINTS + skeleton.RIGHT_HAND_JOINTS),
}
SURFACE_MODEL = "smplx"
# A split key and `poses` agree when they differ by no more than this (rad): both written as
# float32 they are equal, and a tool that rounds one of them stays well within it.
SPLIT_POSE_TOLERANCE = 1e-4
# Every key a motion file may hold that this tool reads; anything else is never decompressed.
MOTION_KEYS: dict[str, ArraySpec] = {
    "poses": ArraySpec(("T", POSE_DIM)),
    "trans": ArraySpec(("T", 3)),
    "betas": ArraySpec(None, max_elements=1024),
    "gender": ArraySpec(kinds=TEXT, scalar=True),
    "mocap_frame_rate": ArraySpec(scalar=True),  # AMASS SMPL-X files
    "mocap_framerate": ArraySpec(scalar=True),  # AMASS SMPL+H files, this tool's older files
    "fps": ArraySpec(scalar=True),
    "format": ArraySpec(kinds=TEXT, scalar=True),
    "format_version": ArraySpec(kinds=NUMERIC + TEXT, scalar=True),
    "surface_model_type": ArraySpec(kinds=TEXT, scalar=True),
    **{key: ArraySpec(("T", width)) for key, (width, _) in SPLIT_POSE_KEYS.items()},
    "bow_dir": ArraySpec(("T", 3)),
    "f0": _FRAMES,
    "contact_string": _FRAMES,
    "contact_fraction": _FRAMES,
    "audio_sha256": ArraySpec(kinds=TEXT, scalar=True),
}
BOW_KEYS: dict[str, ArraySpec] = {
    "bow_dir": ArraySpec(("T", 3)),
    "bow_frog": ArraySpec(("T", 3)),
    "bow_tip": ArraySpec(("T", 3)),
}


def _open_npz(path: Path, keys: dict[str, ArraySpec] = MOTION_KEYS,
              what: str = ".npz motion file") -> dict[str, np.ndarray]:
    try:
        return inputs.read_npz(path, keys, what)
    except InputError as err:
        raise MotionError(str(err)) from None


def _scalar(data: dict[str, np.ndarray], key: str, default):
    return inputs.scalar(data, key, default)


def _format_version(path: Path, data: dict[str, np.ndarray]) -> int:
    value = _scalar(data, "format_version", FORMAT_VERSION)
    if isinstance(value, bool) or not isinstance(value, int | float) or not np.isfinite(value) \
            or value != int(value) or value < 1:
        _fail(f"{path}: 'format_version' must be a positive integer, got {inputs.shown(value)}")
    return int(value)


def load_bow_dir(path: str | Path) -> np.ndarray:
    """`bow_dir` (T,3) from a `.npy` array, or an `.npz` with `bow_dir` or `bow_frog`/`bow_tip`."""
    path = Path(path)
    if path.suffix == ".npy":
        try:
            return inputs.read_npy(path, ArraySpec(("T", 3)), "bow array")
        except InputError as err:
            raise MotionError(str(err)) from None
    data = _open_npz(path, BOW_KEYS, "bow file")
    if "bow_dir" in data:
        return data["bow_dir"]
    if "bow_frog" in data and "bow_tip" in data:
        frog, tip = data["bow_frog"], data["bow_tip"]
        if frog.shape != tip.shape:
            _fail(f"{path}: 'bow_frog' and 'bow_tip' differ in shape")
        for name, a in (("bow_frog", frog), ("bow_tip", tip)):
            _check_array(name, a, (None, 3))
            _check_bounds(name, a, LIMITS.max_position_m, " m")
        return tip.astype(np.float64) - frog.astype(np.float64)
    _fail(f"{path}: has neither 'bow_dir' nor 'bow_frog'/'bow_tip'")
    raise AssertionError("unreachable")


FRAME_RATE_KEYS = ("mocap_frame_rate", "mocap_framerate", "fps")  # in the order they are read
DEFAULT_FPS = 30.0


def _frame_rate(data: dict[str, np.ndarray]):
    """The first frame-rate key present, by AMASS's names first; two that disagree are refused."""
    present = [(k, _scalar(data, k, None)) for k in FRAME_RATE_KEYS if k in data]
    if not present:
        return DEFAULT_FPS
    first_key, first = present[0]
    for key, value in present[1:]:
        numbers = all(isinstance(v, int | float) and not isinstance(v, bool)
                      for v in (first, value))
        if numbers and np.isfinite(first) and np.isfinite(value) and \
                not np.isclose(float(first), float(value)):
            _fail(f"'{first_key}' ({first}) and '{key}' ({value}) disagree on the frame rate")
    return first


def split_poses(poses: np.ndarray) -> dict[str, np.ndarray]:
    """AMASS SMPL-X's split keys of (T, 165) `poses`: root_orient (T,3), pose_body (T,63),
    pose_jaw (T,3), pose_eye (T,6), pose_hand (T,90)."""
    a = np.asarray(poses).reshape(len(poses), skeleton.NUM_JOINTS, 3)
    return {key: a[:, list(joints)].reshape(len(a), width)
            for key, (width, joints) in SPLIT_POSE_KEYS.items()}


def _check_amass_keys(path: Path, data: dict[str, np.ndarray]) -> None:
    """Refuse a file whose surface model is not SMPL-X or whose split keys contradict `poses`."""
    model = _scalar(data, "surface_model_type", None)
    if model is not None and str(model).lower() != SURFACE_MODEL:
        _fail(f"{path}: 'surface_model_type' is {inputs.shown(model)}, expected "
              f"{SURFACE_MODEL!r} (55 joints)")
    poses = data["poses"]
    if poses.dtype.kind not in NUMERIC or poses.ndim != 2 or poses.shape[1] != POSE_DIM \
            or not np.all(np.isfinite(poses)):
        return  # validate() names what is wrong with poses itself
    expected = split_poses(poses.astype(np.float64))
    for key in SPLIT_POSE_KEYS:
        if key not in data:
            continue
        value = data[key]
        if value.dtype.kind not in NUMERIC or value.shape != expected[key].shape:
            _fail(f"{path}: '{key}' has shape {value.shape}, expected "
                  f"{expected[key].shape} like 'poses'")
        with np.errstate(invalid="ignore", over="ignore"):
            diff = np.abs(value.astype(np.float64) - expected[key])
        bad = ~(diff <= SPLIT_POSE_TOLERANCE)  # NaN counts as disagreement
        if np.any(bad):
            frame = int(np.argmax(bad.any(axis=1)))
            _fail(f"{path}: '{key}' disagrees with 'poses' (first at frame {frame})")


def load_motion(path: str | Path, bow: str | Path | np.ndarray | None = None) -> Motion:
    """Load and validate a motion file; `bow` (array or file) supplies or overrides `bow_dir`."""
    path = Path(path)
    data = _open_npz(path)
    if "poses" not in data:
        _fail(f"{path}: missing 'poses' (T,165)")
    if "trans" not in data:
        _fail(f"{path}: missing 'trans' (T,3)")
    _check_amass_keys(path, data)
    fmt = _scalar(data, "format", None)
    if fmt is not None and str(fmt) == FORMAT_TAG:
        version = _format_version(path, data)
        if version > FORMAT_VERSION:
            _fail(f"{path}: format version {version} is newer than this tool ({FORMAT_VERSION})")
    bow_dir = data.get("bow_dir")
    if bow is not None:
        bow_dir = bow if isinstance(bow, np.ndarray) else load_bow_dir(bow)
    sha = _scalar(data, "audio_sha256", None)
    try:
        fps = _frame_rate(data)
        if isinstance(fps, str):
            _fail(f"the frame rate must be a number, got text {fps!r:.40}")
        return Motion(
            poses=data["poses"], trans=data["trans"],
            betas=data.get("betas", np.zeros(skeleton.NUM_BETAS)), fps=fps,
            gender=str(_scalar(data, "gender", "neutral")), bow_dir=bow_dir,
            f0=data.get("f0"), contact_string=data.get("contact_string"),
            contact_fraction=data.get("contact_fraction"),
            audio_sha256=None if sha is None else str(sha),
        )
    except (TypeError, ValueError, OverflowError) as err:
        if isinstance(err, MotionError):
            raise MotionError(f"{path}: {err}") from None
        _fail(f"{path}: {err}")
    raise AssertionError("unreachable")


def save_motion(motion: Motion, path: str | Path) -> Path:
    """Write atomically (`elgar_phys.core.atomic`), so a failed write never leaves half a file."""
    validate(motion)
    path = Path(path)
    if path.suffix != ".npz":
        path = path.with_suffix(path.suffix + ".npz") if path.suffix else path.with_suffix(".npz")
    arrays: dict[str, np.ndarray] = {
        "poses": motion.poses.astype(np.float32), "trans": motion.trans,
        "betas": motion.betas.astype(np.float32), "gender": np.asarray(motion.gender),
        # AMASS SMPL-X's name, and the older one that earlier readers (and SMPL+H tools) take.
        "mocap_frame_rate": np.asarray(motion.fps), "mocap_framerate": np.asarray(motion.fps),
        "format": np.asarray(FORMAT_TAG),
        "format_version": np.asarray(FORMAT_VERSION),
    }
    arrays["surface_model_type"] = np.asarray(SURFACE_MODEL)
    arrays.update({k: v.astype(np.float32) for k, v in split_poses(motion.poses).items()})
    for name in ("bow_dir", "f0", "contact_string", "contact_fraction"):
        v = getattr(motion, name)
        if v is not None:
            arrays[name] = v
    if motion.audio_sha256 is not None:
        arrays["audio_sha256"] = np.asarray(motion.audio_sha256)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic.atomic_open(path, "wb") as f:
        np.savez(f, **arrays)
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


def demo_motion_path() -> Path:
    """The built-in demo performance (made by scripts/make_demo_motion.py with the performer)."""
    from importlib import resources

    return Path(str(resources.files("elgar_phys.data").joinpath("demo_scale.npz")))
