"""SPD-GEN's released motion (JSON per piece, or the windowed hdf5) as `WindowDataset` items.

Layout read (SPD-GEN cello release; array shapes as its data scripts write them):

- JSON, one file per piece: `body` (T, 126) = 21 body joints (SMPL-X order, pelvis excluded)
  x 6D; `lh_pose`, `rh_pose` (T, 90) = 15 hand joints (SMPL-X order: index, middle, pinky,
  ring, thumb, three each) x 6D; `bow` (T, 3); `cp_info` (T, 2) = [string, vibrating ratio];
  `used_finger` (T,); `instrument` (11, 3) keypoints.
- hdf5: the same names as datasets of windows (N, 150, D) cut every 30 frames and padded by
  repeating the last frame, plus `cp_pos` (N, 150, 3), `instrument` (11, 3) and `sample_num`
  (pieces,) = windows per piece, in order.

Assumptions (documented, not verified against released files here):

- 6D = the first two *rows* of each local rotation matrix (SPD-GEN's body 6D is written as
  `R[:, :2, :]` of SMPL-X axis-angle; the hands are taken to follow the same convention). This
  project's 6D is the first two *columns* (`elgar_phys.geometry.rotations`); `six_d="columns"` reads
  files that already use it. The SMPL-X axis-angle of the shared real sample
  (../shared/reference, `cello01_smplx.npz`: poses (T, 165), hands relative to flat hands)
  is what the rotations mean.
- `bow` is the bow's frog-to-tip direction (normalised here).
- `cp_info` strings count from the highest: 0 = A (1st string), 1 = D, 2 = G, 3 = C, -1 none;
  the ratio is the vibrating length over the open length (the contact point sits at
  ratio * nut + (1 - ratio) * bridge), i.e. this project's `contact_fraction`; -1 = unknown,
  read as open. `f0` is the pitch the contact implies (open pitch / fraction), 0 without one.
- In the hdf5, padding is recognised as the run of frames equal to a window's last frame at
  the end of a piece's last windows; pieces are put back together from their windows.

SPD-GEN ships no per-frame features in these files: items carry `features` of width 0 unless
`features` (piece name -> (T, F) array) is given.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch

from elgar_phys.model.windows import ClipArrays, cut_window, window_starts
from elgar_phys.synth.manifest import DatasetError

SPD_STRING_TO_OURS = np.array([3, 2, 1, 0])  # SPD-GEN 0 A, 1 D, 2 G, 3 C -> 0 C .. 3 A
KEYS = ("body", "lh_pose", "rh_pose", "bow", "cp_info", "used_finger")


def spd6d_to_ours(d6: np.ndarray, six_d: str = "rows") -> np.ndarray:
    """(..., J*6) SPD-GEN 6D -> (..., J*6) this project's (column) 6D."""
    from elgar_phys.geometry.rotations import matrix_to_rot6d, rot6d_to_matrix

    x = torch.as_tensor(np.asarray(d6, dtype=np.float64))
    x = x.reshape(*x.shape[:-1], -1, 6)
    m = rot6d_to_matrix(x)  # columns b1, b2, b3 from the 6 numbers
    if six_d == "rows":
        m = m.transpose(-1, -2)  # the 6 numbers were rows: R = M^T
    elif six_d != "columns":
        raise ValueError(f"six_d must be 'rows' or 'columns', not {six_d!r}")
    return matrix_to_rot6d(m).reshape(*x.shape[:-2], -1).numpy()


def piece_arrays(data: dict[str, np.ndarray], six_d: str = "rows",
                 features: np.ndarray | None = None) -> tuple[ClipArrays, np.ndarray]:
    """One piece's SPD-GEN arrays -> (ClipArrays, used_finger (T,))."""
    from elgar_phys.geometry.cello import default_cello

    body = np.asarray(data["body"], dtype=np.float64)
    T = len(body)
    parts = [body, np.asarray(data["lh_pose"]), np.asarray(data["rh_pose"])]
    for name, a, width in zip(("body", "lh_pose", "rh_pose"), parts, (126, 90, 90),
                              strict=True):
        if a.shape != (T, width):
            raise DatasetError(f"SPD-GEN {name}: expected ({T}, {width}), got {a.shape}")
    bow = np.asarray(data["bow"], dtype=np.float64).reshape(T, 3)
    norm = np.linalg.norm(bow, axis=-1, keepdims=True)
    if np.any(norm < 1e-9):
        raise DatasetError("SPD-GEN bow: zero direction vectors")
    cp = np.asarray(data["cp_info"], dtype=np.float64).reshape(T, 2)
    spd_string = np.nan_to_num(cp[:, 0], nan=-1).astype(np.int64)
    string = np.where(spd_string >= 0, SPD_STRING_TO_OURS[np.clip(spd_string, 0, 3)], -1)
    ratio = cp[:, 1]
    fraction = np.where((string >= 0) & (ratio > 0) & (ratio <= 1), ratio, 1.0)
    f0 = np.where(string >= 0, default_cello().open_pitch_hz[np.maximum(string, 0)] / fraction,
                  0.0)
    motion = np.concatenate([spd6d_to_ours(np.concatenate(parts, -1), six_d), bow / norm], -1)
    feats = (np.zeros((T, 0), np.float32) if features is None
             else np.asarray(features, dtype=np.float32))
    if len(feats) != T:
        raise DatasetError(f"features have {len(feats)} rows for a {T}-frame piece")
    used = np.asarray(data.get("used_finger", np.full(T, -1)), dtype=np.int64).reshape(T)
    return ClipArrays(motion.astype(np.float32), feats, f0.astype(np.float32), string,
                      fraction.astype(np.float32)), used


def read_json_pieces(path: Path) -> dict[str, dict[str, np.ndarray]]:
    files = sorted(path.glob("*.json")) if path.is_dir() else [path]
    pieces = {}
    for f in files:
        try:
            raw = json.loads(f.read_text())
        except json.JSONDecodeError as err:
            raise DatasetError(f"{f}: not valid JSON ({err.msg})") from None
        missing = [k for k in KEYS if k not in raw]
        if missing:
            raise DatasetError(f"{f}: missing SPD-GEN keys {', '.join(missing)}")
        cp = [[-1 if v is None else v for v in row] for row in raw["cp_info"]]
        pieces[f.stem] = {k: np.asarray(cp if k == "cp_info" else raw[k], dtype=np.float64)
                          for k in KEYS}
    if not pieces:
        raise DatasetError(f"{path}: no SPD-GEN JSON files")
    return pieces


def _padding_start(windows: dict[str, np.ndarray]) -> int:
    """Frames before the trailing run that repeats the last frame in every array."""
    T = len(windows["body"])
    same = np.ones(T, dtype=bool)
    for a in windows.values():
        flat = a.reshape(T, -1)
        same &= np.all(flat == flat[-1], axis=-1)
    k = T
    while k > 1 and same[k - 2]:
        k -= 1
    return k


def read_hdf5_pieces(path: Path, hop: int = 30) -> dict[str, dict[str, np.ndarray]]:
    """Pieces put back together from SPD-GEN's windows (window j starts at frame j * hop)."""
    try:
        import h5py
    except ImportError:
        raise DatasetError("reading SPD-GEN hdf5 needs h5py (pip install h5py)") from None
    with h5py.File(path, "r") as f:
        missing = [k for k in KEYS + ("sample_num",) if k not in f]
        if missing:
            raise DatasetError(f"{path}: missing SPD-GEN datasets {', '.join(missing)}")
        arrays = {k: np.asarray(f[k]) for k in KEYS}
        counts = np.asarray(f["sample_num"], dtype=np.int64).reshape(-1)
    if counts.sum() != len(arrays["body"]):
        raise DatasetError(f"{path}: sample_num adds up to {counts.sum()} windows, the file "
                           f"holds {len(arrays['body'])}")
    pieces, first = {}, 0
    for p, n in enumerate(counts):
        wins = {k: a[first:first + n] for k, a in arrays.items()}
        W = wins["body"].shape[1]
        last = _padding_start({k: a[-1] for k, a in wins.items()})
        length = (n - 1) * hop + last
        piece = {}
        for k, a in wins.items():
            out = np.empty((length,) + a.shape[2:], a.dtype)
            for j in range(n):  # later windows overwrite the overlap with the same frames
                s = j * hop
                take = min(W, length - s)
                out[s:s + take] = a[j, :take]
            piece[k] = out
        pieces[f"piece{p:03d}"] = piece
        first += n
    return pieces


class SPDGenWindows(torch.utils.data.Dataset):
    """SPD-GEN pieces cut into `WindowDataset`-style items (+ "used_finger")."""

    def __init__(self, path: str | Path, window: int = 150, hop: int = 30, six_d: str = "rows",
                 features: dict[str, np.ndarray] | None = None, file_hop: int = 30):
        path = Path(path)
        if not path.exists():
            raise DatasetError(f"{path}: no such file or folder")
        if path.suffix in (".hdf5", ".h5"):
            raw = read_hdf5_pieces(path, file_hop)
        else:
            raw = read_json_pieces(path)
        self.window = window
        self.names = list(raw)
        self.clips, self.used_finger = [], []
        for name in self.names:
            clip, used = piece_arrays(raw[name], six_d, (features or {}).get(name))
            self.clips.append(clip)
            self.used_finger.append(used)
        self.index = [(c, int(s)) for c, clip in enumerate(self.clips)
                      for s in window_starts(clip.num_frames, window, hop)]

    def __len__(self) -> int:
        return len(self.index)

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        c, start = self.index[i]
        item = cut_window(self.clips[c], start, self.window)
        used = self.used_finger[c]
        idx = np.minimum(np.arange(start, start + self.window), len(used) - 1)
        item["used_finger"] = torch.from_numpy(used[idx])
        return item


def spdgen_windows(path: str | Path, window: int = 150, hop: int = 30, six_d: str = "rows",
                   features: dict[str, np.ndarray] | None = None) -> SPDGenWindows:
    """SPD-GEN JSON (a file or a folder of them) or hdf5 as windows of `window` frames."""
    return SPDGenWindows(path, window, hop, six_d, features)
