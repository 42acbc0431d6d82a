"""A tiny dataset folder in the on-disk layout of elgar_phys.synth.dataset, from random arrays
(no performer): for training, resume and DDP tests that must run in seconds."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from elgar_phys.audio.features import FeatureSpec
from elgar_phys.geometry import skeleton
from elgar_phys.motion.file import Motion, save_motion, to_model_vector
from elgar_phys.synth.sound import write_wav


def _motion(rng: np.random.Generator, frames: int, rests: bool) -> Motion:
    body = skeleton.BodyConfig()
    # A random walk of small joint rotations, so velocities are smooth-ish and finite.
    poses = np.cumsum(rng.normal(0, 0.02, (frames, skeleton.NUM_JOINTS * 3)), 0)
    poses[:, :3] = np.asarray(body.root_orient)
    bow = np.array([1.0, -0.3, 0.2]) + np.cumsum(rng.normal(0, 0.01, (frames, 3)), 0)
    string = rng.integers(-1 if rests else 0, 4, frames)
    fraction = np.where(string >= 0, rng.uniform(0.5, 1.0, frames), 1.0)
    f0 = np.where(string >= 0, np.array([65.41, 98.0, 146.83, 220.0])[string] / fraction, 0.0)
    return Motion(poses=poses, trans=np.tile(np.asarray(body.trans), (frames, 1)),
                  betas=np.asarray(body.betas), bow_dir=bow, f0=f0, contact_string=string,
                  contact_fraction=fraction)


def make_dataset(root: Path, clips: int = 6, frames: int = 60, seed: int = 0,
                 spec: FeatureSpec | None = None, rests: bool = True) -> Path:
    """`clips` clips of `frames` frames; the last one is the validation split. `rests`: some
    frames are silent (no string played)."""
    spec = spec or FeatureSpec()
    rng = np.random.default_rng(seed)
    (root / "clips").mkdir(parents=True, exist_ok=True)
    (root / "features").mkdir(exist_ok=True)
    entries, motions, features = [], [], []
    for i in range(clips):
        name = f"clip{i:03d}"
        split = "val" if i == clips - 1 else "train"
        motion = _motion(rng, frames, rests)
        save_motion(motion, root / "clips" / f"{name}.npz")
        write_wav(root / "clips" / f"{name}.wav", np.zeros(int(frames / 30 * 16000)), 16000)
        feats = rng.normal(0, 1, (frames, spec.dim)).astype(np.float16)
        np.save(root / "features" / f"{name}.npy", feats)
        entries.append({"name": name, "frames": frames, "split": split, "voice": "bowed",
                        "piece": f"piece{i}"})
        if split == "train":
            motions.append(to_model_vector(motion).numpy())
            features.append(feats.astype(np.float64))
    m, f = np.concatenate(motions), np.concatenate(features)
    np.savez(root / "stats.npz", motion_mean=m.mean(0), motion_std=m.std(0),
             feature_mean=f.mean(0), feature_std=f.std(0))
    manifest = {"format": "elgar-phys-dataset", "version": 1, "seed": seed, "fps": 30,
                "feature_spec": spec.to_dict(), "clips": entries}
    (root / "manifest.json").write_text(json.dumps(manifest, indent=1))
    return root
