"""An untrained tiny denoiser saved as a checkpoint, for tests of the generation pipeline."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from elgar_phys.audio.features import FeatureSpec
from elgar_phys.model.checkpoint import save_checkpoint
from elgar_phys.model.denoiser import Denoiser, DenoiserConfig
from elgar_phys.model.diffusion import DiffusionConfig
from elgar_phys.model.normalizer import Normalizer
from elgar_phys.motion.file import load_motion, to_model_vector
from elgar_phys.pipeline import generate as gen


def save_tiny_checkpoint(path: Path, spec: FeatureSpec, window: int, motion_std: float) -> Path:
    """Motion statistics at the demo performance (mean) with `motion_std` per component, so
    samples are plausible poses with a bow; the pipeline is under test, not the model."""
    torch.manual_seed(0)
    model = Denoiser(DenoiserConfig.named("tiny", audio_dim=spec.dim, window=window))
    with torch.no_grad():  # adaLN-Zero starts as a constant map: give the sample a say
        for p in model.parameters():
            if not p.any():
                p.normal_(0.0, 0.05)
    demo = to_model_vector(load_motion(gen.package_data("demo_scale.npz"))).numpy()
    norms = {"motion": Normalizer(demo.mean(0), np.full(demo.shape[1], motion_std)),
             "features": Normalizer(np.zeros(spec.dim), np.ones(spec.dim))}
    configs = {"denoiser": model.config.to_dict(), "diffusion": DiffusionConfig().to_dict()}
    return save_checkpoint(path, model, configs, spec, norms, {"step": 0},
                           ema_state=model.state_dict())
