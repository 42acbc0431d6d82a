"""Training losses: zero at the ground truth, positive with gradients off it, masks, and
hand-built HICL / BICL cases with known values."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from elgar_phys.geometry import skeleton
from elgar_phys.geometry.distance import point_segment_distance, segment_segment_distance
from elgar_phys.model.losses import (
    TERMS,
    LossWeights,
    MotionLosses,
    bow_contact_loss,
    hand_contact_loss,
    point_segment_sq_distance,
    segment_segment_sq_distance,
)
from elgar_phys.model.normalizer import Normalizer
from elgar_phys.motion.file import load_motion, to_model_vector

torch.set_num_threads(1)
DEMO = "elgar_phys/data/demo_scale.npz"
LEG_JOINTS = [skeleton.JOINT_INDEX[f"{s}_{j}"] for s in ("left", "right")
              for j in ("hip", "knee", "ankle", "foot")]


@pytest.fixture(scope="module")
def demo():
    """Two copies of the demo performance (legs held still) as a batch, and its losses."""
    from pathlib import Path

    motion = load_motion(Path(__file__).resolve().parents[1] / DEMO)
    x = to_model_vector(motion).float()
    # Legs still: GT feet in contact everywhere, so the foot term of the GT itself is zero.
    for j in LEG_JOINTS:
        k = skeleton.MODEL_JOINTS.index(j)
        x[:, 6 * k:6 * k + 6] = x[:1, 6 * k:6 * k + 6]
    norm = Normalizer(x.mean(0).numpy(), x.std(0).numpy() + 0.05)
    T = x.shape[0]
    batch = {
        "valid": torch.ones(2, T, dtype=torch.bool),
        "voiced": torch.as_tensor(motion.f0 > 0)[None].repeat(2, 1),
        "contact_string": torch.as_tensor(motion.contact_string)[None].repeat(2, 1),
        "contact_fraction": torch.as_tensor(motion.contact_fraction).float()[None].repeat(2, 1),
    }
    return norm.normalize(x)[None].repeat(2, 1, 1), batch, MotionLosses(norm)


def test_zero_at_the_ground_truth(demo) -> None:
    x0, batch, losses = demo
    out = losses(x0.clone(), x0, batch)
    for name in ("simple", "position", "foot", "rot_vel", "pos_vel"):
        assert out[name].item() == 0.0, name
    # The contact terms keep only the ground truth's own contact error: small for the demo.
    assert 0 <= out["hand"].item() < 1e-3 and 0 <= out["bow"].item() < 1e-3
    assert torch.isfinite(out["total"])


def test_positive_and_carrying_gradients_off_the_ground_truth(demo) -> None:
    x0, batch, losses = demo
    g = torch.Generator().manual_seed(0)
    x_hat = (x0 + 0.3 * torch.randn(x0.shape, generator=g)).requires_grad_(True)
    out = losses(x_hat, x0, batch)
    at_gt = losses(x0.clone(), x0, batch)
    for name in TERMS:
        assert out[name].item() > at_gt[name].item(), name
        (grad,) = torch.autograd.grad(out[name], x_hat, retain_graph=True)
        assert torch.isfinite(grad).all() and grad.abs().sum() > 0, name
    weights = LossWeights()
    total = sum(getattr(weights, n) * out[n] for n in TERMS)
    torch.testing.assert_close(out["total"], total)


def test_invalid_frames_do_not_count(demo) -> None:
    x0, batch, losses = demo
    batch = dict(batch, valid=batch["valid"].clone())
    batch["valid"][:, 20:] = False
    x_hat = x0.clone()
    x_hat[:, 20:] += 5.0  # garbage on padding only; velocity pairs that touch it do not count
    out = losses(x_hat, x0, batch)
    for name in ("simple", "position", "rot_vel", "pos_vel", "foot"):
        assert out[name].item() == 0.0, name


def test_torch_distances_match_the_metrics() -> None:
    rng = np.random.default_rng(0)
    p = rng.normal(size=(4, 500, 3))
    got = segment_segment_sq_distance(*map(torch.as_tensor, p)).sqrt().numpy()
    np.testing.assert_allclose(got, segment_segment_distance(*p), atol=1e-12)
    got = point_segment_sq_distance(*map(torch.as_tensor, p[:3])).sqrt().numpy()
    np.testing.assert_allclose(got, point_segment_distance(*p[:3]), atol=1e-12)


def _tips_around(point: torch.Tensor) -> torch.Tensor:
    """(1, 1, 5, 3) fingertips: finger 2 is 4 mm from the point, the others 20-50 mm."""
    offsets = torch.tensor([[0.02, 0, 0], [0, 0.03, 0], [0, 0, 0.004], [0.05, 0, 0],
                            [0, -0.04, 0]], dtype=torch.float64)
    return (point + offsets)[None, None]


def test_hicl_zero_with_the_playing_finger_on_the_point() -> None:
    point = torch.tensor([[[0.1, 0.2, 0.9]]], dtype=torch.float64)
    tips = _tips_around(point[0, 0])
    on = tips.clone()
    on[..., 2, :] = point  # the note-playing finger (nearest in the GT) presses the point
    active, closed = torch.ones(1, 1, dtype=torch.bool), torch.zeros(1, 1, dtype=torch.bool)
    assert hand_contact_loss(on, tips, point, active, closed).item() == pytest.approx(0, abs=1e-9)
    # Pressing 3 mm beside the point: the note term is (3 mm)^2.
    off = on.clone()
    off[..., 2, 1] += 0.003
    assert hand_contact_loss(off, tips, point, active, closed).item() == pytest.approx(9e-6)
    # Another finger 10 mm nearer the point than in the GT: its relation term is (10 mm)^2.
    other = on.clone()
    other[..., 3, 0] -= 0.010
    assert hand_contact_loss(other, tips, point, active, closed).item() == pytest.approx(1e-4)
    # Ground truth itself: only the note finger's 4 mm remain.
    assert hand_contact_loss(tips, tips, point, active, closed).item() == pytest.approx(1.6e-5)
    # Open string: no note finger, so the GT's fingers are already right.
    assert hand_contact_loss(tips, tips, point, active, ~closed).item() == pytest.approx(0,
                                                                                           abs=1e-9)
    # Unvoiced frame: nothing.
    assert hand_contact_loss(off, tips, point, ~active, closed).item() == 0.0


def test_bicl_hand_built_value() -> None:
    f64 = dict(dtype=torch.float64)
    bridge = torch.tensor([[[0.0, 0.0, 0.0]]], **f64)
    nut = torch.tensor([[[0.0, 0.0, 0.7]]], **f64)
    frog = torch.tensor([[[-0.3, 0.0, 0.35]]], **f64)  # the GT bow crosses the string
    tip = torch.tensor([[[0.45, 0.0, 0.35]]], **f64)
    lift = torch.tensor([0.0, 0.01, 0.0], **f64)  # the predicted bow 10 mm off the string
    active = torch.ones(1, 1, dtype=torch.bool)
    got = bow_contact_loss(frog + lift, tip + lift, frog, tip, nut, bridge, active).item()
    want = 0.01**2 + (np.hypot(0.3, 0.01) - 0.3) ** 2 + (np.hypot(0.45, 0.01) - 0.45) ** 2
    assert got == pytest.approx(want, rel=1e-6)
    assert bow_contact_loss(frog, tip, frog, tip, nut, bridge, active).item() == pytest.approx(
        0, abs=1e-12)
    # Sliding the bow along its own line keeps it on the string but moves the endpoints.
    slide = torch.tensor([0.05, 0.0, 0.0], **f64)
    got = bow_contact_loss(frog + slide, tip + slide, frog, tip, nut, bridge, active).item()
    assert got == pytest.approx(0.05**2 + 0.05**2, rel=1e-6)


def test_losses_in_float64_and_length_scale(demo) -> None:
    x0, batch, _ = demo
    norm = Normalizer(np.zeros(309), np.ones(309))
    x = norm.normalize(x0.double())
    g = torch.Generator().manual_seed(1)
    x_hat = x + 0.1 * torch.randn(x.shape, generator=g, dtype=torch.float64)
    one = MotionLosses(norm, LossWeights(length_scale=1.0))(x_hat, x, batch)
    ten = MotionLosses(norm, LossWeights(length_scale=10.0))(x_hat, x, batch)
    assert one["position"].dtype == torch.float64
    assert ten["position"].item() == pytest.approx(100 * one["position"].item(), rel=1e-9)
    assert ten["simple"].item() == pytest.approx(one["simple"].item(), rel=1e-12)
