"""Penetration terms of the training loss: near zero on a clean performance, large where the
bow or a hand is planted through the cello, with gradients that push it back out."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from elgar_phys.model.losses import PENETRATION_TERMS, LossWeights, MotionLosses
from elgar_phys.model.normalizer import Normalizer
from elgar_phys.motion.file import load_motion, to_model_vector

torch.set_num_threads(1)
DEMO = Path(__file__).resolve().parents[1] / "elgar_phys/data/demo_scale.npz"


@pytest.fixture(scope="module")
def setup():
    motion = load_motion(DEMO).slice(0, 40)
    x = to_model_vector(motion).float()
    norm = Normalizer(x.mean(0).numpy(), x.std(0).numpy() + 0.05)
    T = x.shape[0]
    batch = {
        "valid": torch.ones(1, T, dtype=torch.bool),
        "voiced": torch.as_tensor(motion.f0 > 0)[None],
        "contact_string": torch.as_tensor(motion.contact_string)[None],
        "contact_fraction": torch.as_tensor(motion.contact_fraction).float()[None],
    }
    weights = replace(LossWeights(), **{n: 1.0 for n in PENETRATION_TERMS})
    return x, norm, batch, MotionLosses(norm, weights)


def test_off_by_default() -> None:
    x = torch.zeros(2, 309)
    assert MotionLosses(Normalizer(x.mean(0).numpy(), np.ones(309))).penetration is None


def test_a_clean_performance_costs_almost_nothing(setup) -> None:
    x, norm, batch, losses = setup
    out = losses(norm.normalize(x)[None], norm.normalize(x)[None], batch)
    for name in PENETRATION_TERMS:
        assert torch.isfinite(out[name]) and out[name].item() < 1e-3, (name, out[name].item())


def test_a_bow_through_the_body_is_costed_and_pushed_out(setup) -> None:
    x, norm, batch, losses = setup
    bad = x.clone()
    # The bow turned from across the strings through the middle of the body.
    bad[:, -3:] = torch.tensor([0.70, 0.59, -0.40])
    x_hat = norm.normalize(bad)[None].requires_grad_(True)
    out = losses(x_hat, norm.normalize(x)[None], batch)
    clean = losses(norm.normalize(x)[None], norm.normalize(x)[None], batch)
    assert out["pen_bow_cello"].item() > 100 * max(clean["pen_bow_cello"].item(), 1e-6)
    (grad,) = torch.autograd.grad(out["pen_bow_cello"], x_hat)
    assert torch.isfinite(grad).all() and grad[..., -3:].abs().sum() > 0
    # A small step against the gradient lowers the cost.
    step = (x_hat - 1e-3 * grad / grad.norm()).detach()
    assert losses(step, norm.normalize(x)[None], batch)["pen_bow_cello"] < out["pen_bow_cello"]
    assert out["total"] > clean["total"]
