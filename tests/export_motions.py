"""Motions the export round trips share: a random one far from the demo, the real sample with
its bow, and the project's FK they are compared with."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from elgar_phys.geometry.kinematics import BodyModel, FKResult
from elgar_phys.motion.file import Motion, load_motion

REAL_SAMPLE_FRAMES = [0, 200, 400, 658]


def random_motion(t: int = 40, fps: float = 60.0, seed: int = 7) -> Motion:
    """Large joint angles, an odd body shape, a bow; the left hip at 90° about x in the middle
    frame (gimbal lock of ZXY Euler angles)."""
    rng = np.random.default_rng(seed)
    poses = rng.normal(0.0, 0.8, (t, 165))
    poses[t // 2, 3:6] = [np.pi / 2, 0.0, 0.0]
    return Motion(poses=poses, trans=rng.normal(0.0, 0.3, (t, 3)), betas=rng.normal(0, 1.5, 10),
                  fps=fps, gender="female", bow_dir=rng.normal(size=(t, 3)))


def real_sample(spd_dir: Path) -> Motion:
    """SPD-GEN's cello01 with the captured bow."""
    return load_motion(spd_dir / "cello01_smplx.npz",
                       bow=spd_dir / "cello01_bow_contact_instrument_frame.npz")


def project_fk(motion: Motion) -> FKResult:
    body = BodyModel.from_betas(motion.betas, dtype=torch.float64)
    with torch.no_grad():
        return body(motion.rotation_matrices(torch.float64),
                    torch.as_tensor(motion.trans, dtype=torch.float64),
                    None if motion.bow_dir is None else torch.as_tensor(motion.bow_dir))


_GENERATED: dict[str, Motion] = {}


def generated_motion() -> Motion:
    """The shipped model's motion for the demo recording (a few DDIM steps: the exporters care
    about what a generated file holds, not how well it plays); made once per test process."""
    if "demo" not in _GENERATED:
        from elgar_phys.model.checkpoint import load_checkpoint
        from elgar_phys.pipeline.generate import (
            demo_audio_path,
            generate,
            input_features,
            resolve_checkpoint,
        )

        model = load_checkpoint(resolve_checkpoint(), "cpu")
        features = input_features(model.feature_spec, audio=demo_audio_path())
        _GENERATED["demo"] = generate(features=features, checkpoint=model, seed=0, steps=4,
                                      device="cpu", warn=lambda msg: None)
    return _GENERATED["demo"]
