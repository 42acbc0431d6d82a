"""The objective's active sets: costing near pairs only changes no cost and no gradient."""

from __future__ import annotations

import torch

from elgar_phys.objective import NearPairs, hinge_sq_mm, segment_distance


def _capsules(n: int, p: int, seed: int) -> tuple[torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    a = torch.rand(n, p, 3, generator=g, dtype=torch.float64) * 0.2
    return a, a + torch.randn(n, p, 3, generator=g, dtype=torch.float64) * 0.03


def _dense(a0, a1, ra, b0, b1, rb) -> torch.Tensor:
    lead = (None,) if b0.dim() == 2 else (slice(None), None)
    d = segment_distance(a0[:, :, None], a1[:, :, None], b0[lead], b1[lead])
    return hinge_sq_mm(d - ra[:, None] - rb).sum()


def test_near_pairs_match_every_pair_when_refreshed():
    a0, a1 = _capsules(40, 6, 0)
    b0, b1 = _capsules(40, 5, 1)
    ra = torch.full((6,), 0.01, dtype=torch.float64)
    rb = torch.full((5,), 0.02, dtype=torch.float64)
    a0.requires_grad_(True)
    near = NearPairs(band=0.012)
    clear, frame, which = near(a0, a1, ra, b0, b1, rb, refresh=True)
    assert 0 < len(clear) < 40 * 6 * 5  # some pairs touch, most do not
    assert frame.max() < 40 and which.max() < 5
    (g_near,) = torch.autograd.grad(hinge_sq_mm(clear).sum(), a0)
    dense = _dense(a0, a1, ra, b0, b1, rb)
    (g_dense,) = torch.autograd.grad(dense, a0)
    torch.testing.assert_close(hinge_sq_mm(clear).sum(), dense.detach())
    torch.testing.assert_close(g_near, g_dense)


def test_segments_shared_by_every_frame_and_a_new_shape_refreshes():
    a0, a1 = _capsules(30, 4, 2)
    nut = torch.tensor([[0.0, 0.0, 0.0], [0.02, 0.0, 0.0]], dtype=torch.float64)
    bridge = nut + torch.tensor([0.0, 0.2, 0.05], dtype=torch.float64)
    ra = torch.full((4,), 0.008, dtype=torch.float64)
    rs = torch.full((2,), 0.001, dtype=torch.float64)
    near = NearPairs(band=0.012)
    clear, _, _ = near(a0, a1, ra, nut, bridge, rs, refresh=True)
    torch.testing.assert_close(hinge_sq_mm(clear).sum(), _dense(a0, a1, ra, nut, bridge, rs))
    # Fewer frames without asking for a refresh: the stale pairs are not reused.
    clear, frame, _ = near(a0[:10], a1[:10], ra, nut, bridge, rs, refresh=False)
    assert frame.max() < 10
    torch.testing.assert_close(hinge_sq_mm(clear).sum(),
                               _dense(a0[:10], a1[:10], ra, nut, bridge, rs))
