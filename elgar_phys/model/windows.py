"""Training windows of a dataset folder (the layout `elgar-phys synth` writes).

```
DIR/manifest.json       format, version, seed, fps, feature_spec, clips [{name, frames, split,
                        voice, piece}]; split (train / val / test) chosen by piece
DIR/clips/<name>.npz    motion (elgar_phys.motion.file format, with f0, contact_string,
                        contact_fraction, bow_dir)
DIR/clips/<name>.wav    its audio (16 kHz mono)
DIR/features/<name>.npy (T, F) float16 features, as many rows as the motion has frames
DIR/stats.npz           motion_mean, motion_std (309,), feature_mean, feature_std (F,) over
                        the train split
DIR/voices/<tag>/<name>.npy  optional: the features of the same performance sounded by
                        another voice (a clip's manifest entry lists them under "variants":
                        [{voice, features, conditions}], written by elgar_phys.synth.variants)
```

`WindowDataset` loads every clip of a split into memory once (motion already as model vectors)
and cuts it into windows of `window` frames every `hop` frames; the last window of a clip (or
its only one, for a short clip) is padded with the clip's last frame and marked by `valid`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from elgar_phys.synth.manifest import DatasetError, load_manifest

WINDOW_KEYS = ("motion", "features", "f0", "voiced", "contact_string", "contact_fraction")


def load_stats(root: str | Path) -> dict[str, np.ndarray]:
    """motion_mean, motion_std (309,), feature_mean, feature_std (F,) of the train split."""
    path = Path(root) / "stats.npz"
    if not path.exists():
        raise DatasetError(f"{path}: missing (the build writes it at the end)")
    with np.load(path, allow_pickle=False) as data:
        return {k: data[k] for k in data.files}


def window_starts(frames: int, window: int, hop: int) -> np.ndarray:
    """First frame of every window over a clip: every `hop` frames, and one more (padded) when
    the last full window stops short of the clip's end."""
    starts = np.arange(0, max(frames - window, 0) + 1, hop)
    if starts[-1] + window < frames:
        starts = np.append(starts, starts[-1] + hop)
    return starts


@dataclass
class ClipArrays:
    """One clip's per-frame arrays (T rows each), as `WindowDataset` items hold them."""

    motion: np.ndarray  # (T, 309) float32
    features: np.ndarray  # (T, F) float32
    f0: np.ndarray  # (T,) float32 Hz, 0 unvoiced
    contact_string: np.ndarray  # (T,) int64, -1 none
    contact_fraction: np.ndarray  # (T,) float32, 1 open
    # The features of the same frames sounded by other voices (the manifest's "variants").
    variant_features: tuple[np.ndarray, ...] = ()

    def features_of(self, voice: int) -> np.ndarray:
        """Voice 0 is the clip's own features, 1.. its variants."""
        return self.features if voice == 0 else self.variant_features[voice - 1]

    @property
    def voiced(self) -> np.ndarray:
        return self.f0 > 0

    @property
    def num_frames(self) -> int:
        return len(self.motion)


def cut_window(clip: ClipArrays, start: int, window: int, voice: int = 0
               ) -> dict[str, torch.Tensor]:
    """The item of `window` frames from `start`, padded with the last frame past the end, with
    the features of voice `voice` (ClipArrays.features_of)."""
    idx = np.minimum(np.arange(start, start + window), clip.num_frames - 1)
    valid = np.arange(start, start + window) < clip.num_frames
    return {
        "motion": torch.from_numpy(clip.motion[idx]),
        "features": torch.from_numpy(clip.features_of(voice)[idx]),
        "f0": torch.from_numpy(clip.f0[idx]),
        "voiced": torch.from_numpy(clip.voiced[idx]),
        "contact_string": torch.from_numpy(clip.contact_string[idx]),
        "contact_fraction": torch.from_numpy(clip.contact_fraction[idx]),
        "valid": torch.from_numpy(valid),
    }


def load_feature_rows(path: Path, frames: int) -> np.ndarray:
    """A (frames, F) feature array of a dataset folder, as float32."""
    if not path.exists():
        raise DatasetError(f"{path}: missing")
    features = np.load(path, allow_pickle=False).astype(np.float32)
    if features.ndim != 2 or len(features) != frames:
        raise DatasetError(f"{path}: {features.shape} feature rows for {frames} motion frames")
    return features


def load_clip(root: Path, name: str, variants: list[dict] | None = None) -> ClipArrays:
    """Motion (as model vectors) and features of one clip of a dataset folder, with the
    features of `variants` (manifest entries {voice, features, ...}) when given."""
    from elgar_phys.motion.file import load_motion, to_model_vector

    motion = load_motion(root / "clips" / f"{name}.npz")
    T = motion.num_frames
    features = load_feature_rows(root / "features" / f"{name}.npy", T)
    alt = tuple(load_feature_rows(root / v["features"], T) for v in variants or ())
    if any(a.shape[1] != features.shape[1] for a in alt):
        raise DatasetError(f"{root}: a voice variant of {name} has another feature width")

    def per_frame(a: np.ndarray | None, fill: float, dtype) -> np.ndarray:
        return np.full(T, fill, dtype) if a is None else np.asarray(a).astype(dtype)

    return ClipArrays(
        motion=to_model_vector(motion).numpy().astype(np.float32),
        features=features,
        f0=per_frame(motion.f0, 0.0, np.float32),
        contact_string=per_frame(motion.contact_string, -1, np.int64),
        contact_fraction=per_frame(motion.contact_fraction, 1.0, np.float32),
        variant_features=alt,
    )


class WindowDataset(torch.utils.data.Dataset):
    """Windows of one split of a dataset folder; see the module docstring. With `variants`,
    each window appears once per variant voice of its clip and `own_repeats` times with its
    own features."""

    def __init__(self, root: str | Path, split: str = "train", window: int = 150, hop: int = 30,
                 variants: bool = False, own_repeats: int = 1):
        if split not in ("train", "val", "test"):
            raise DatasetError(f"split must be train, val or test, not {split!r}")
        if window < 1 or hop < 1 or own_repeats < 1:
            raise DatasetError("window, hop and own_repeats must be >= 1")
        self.root, self.split, self.window, self.hop = Path(root), split, window, hop
        self.manifest = load_manifest(self.root)
        entries = [c for c in self.manifest["clips"] if c["split"] == split]
        self.names = [c["name"] for c in entries]
        self.clips = [load_clip(self.root, c["name"], c.get("variants") if variants else None)
                      for c in entries]
        self.index = [(c, int(s), v) for c, clip in enumerate(self.clips)
                      for v in self._voices(len(clip.variant_features), own_repeats)
                      for s in window_starts(clip.num_frames, window, hop)]

    @staticmethod
    def _voices(variants: int, own_repeats: int) -> list[int]:
        """The voice of each copy of a window: its own (0) `own_repeats` times beside its
        variants (1..), or once for a clip that has none."""
        return [0] * (own_repeats if variants else 1) + list(range(1, 1 + variants))

    @property
    def feature_dim(self) -> int:
        return int(self.clips[0].features.shape[1]) if self.clips else 0

    def __len__(self) -> int:
        return len(self.index)

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        c, start, voice = self.index[i]
        return cut_window(self.clips[c], start, self.window, voice)
