"""The objective: active sets change no cost and no gradient; targets per frame."""

from __future__ import annotations

import numpy as np
import torch

from elgar_phys.physics.ik import hinge_mm
from elgar_phys.physics.objective import NearPairs, segment_distance


def _capsules(n: int, p: int, seed: int) -> tuple[torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    a = torch.rand(n, p, 3, generator=g, dtype=torch.float64) * 0.2
    return a, a + torch.randn(n, p, 3, generator=g, dtype=torch.float64) * 0.03


def _dense(a0, a1, ra, b0, b1, rb) -> torch.Tensor:
    lead = (None,) if b0.dim() == 2 else (slice(None), None)
    d = segment_distance(a0[:, :, None], a1[:, :, None], b0[lead], b1[lead])
    return hinge_mm(d - ra[:, None] - rb).sum()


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
    (g_near,) = torch.autograd.grad(hinge_mm(clear).sum(), a0)
    dense = _dense(a0, a1, ra, b0, b1, rb)
    (g_dense,) = torch.autograd.grad(dense, a0)
    torch.testing.assert_close(hinge_mm(clear).sum(), dense.detach())
    torch.testing.assert_close(g_near, g_dense)


def test_segments_shared_by_every_frame_and_a_new_shape_refreshes():
    a0, a1 = _capsules(30, 4, 2)
    nut = torch.tensor([[0.0, 0.0, 0.0], [0.02, 0.0, 0.0]], dtype=torch.float64)
    bridge = nut + torch.tensor([0.0, 0.2, 0.05], dtype=torch.float64)
    ra = torch.full((4,), 0.008, dtype=torch.float64)
    rs = torch.full((2,), 0.001, dtype=torch.float64)
    near = NearPairs(band=0.012)
    clear, _, _ = near(a0, a1, ra, nut, bridge, rs, refresh=True)
    torch.testing.assert_close(hinge_mm(clear).sum(), _dense(a0, a1, ra, nut, bridge, rs))
    # Fewer frames without asking for a refresh: the stale pairs are not reused.
    clear, frame, _ = near(a0[:10], a1[:10], ra, nut, bridge, rs, refresh=False)
    assert frame.max() < 10
    torch.testing.assert_close(hinge_mm(clear).sum(),
                               _dense(a0[:10], a1[:10], ra, nut, bridge, rs))


def test_an_f0_blip_gets_no_finger_target_and_a_glide_does():
    from elgar_phys.audio.targets import targets_for_motion, targets_from_f0
    from elgar_phys.motion.file import demo_motion_path, load_motion, to_model_vector
    from elgar_phys.physics.objective import PhysicsObjective

    motion = load_motion(demo_motion_path())
    objective = PhysicsObjective.for_motion(motion)
    x = to_model_vector(motion).float()
    f0 = targets_for_motion(motion).f0_hz.copy()
    plain = objective.frame_targets(targets_from_f0(f0), reference=x)
    stopped = plain.stopped.numpy()
    # The demo's notes (a scale in whole tones) last four frames: a minor third up on the
    # third frame of a stopped one, and back.
    note = np.round(12 * np.log2(np.maximum(f0, 1.0) / 440.0))
    a = next(k for k in range(len(f0) - 4) if stopped[k:k + 4].all()
             and (note[k:k + 4] == note[k]).all() and (k == 0 or note[k - 1] != note[k]))
    f0[a + 2] *= 2.0 ** (3.0 / 12.0)
    blip = objective.frame_targets(targets_from_f0(f0), reference=x)
    assert blip.stopped[a:a + 4].tolist() == [True, True, False, True]
    assert (blip.string[a:a + 4] == plain.string[a:a + 4]).all()  # the bow keeps its string
    assert blip.stopped.sum() == plain.stopped.sum() - 1
    # A semitone's flicker (vibrato across the rounding) is followed.
    f0 = targets_for_motion(motion).f0_hz.copy()
    f0[a + 2] *= 2.0 ** (1.0 / 12.0)
    assert objective.frame_targets(targets_from_f0(f0), reference=x).stopped[a:a + 4].all()
    # A glide (two notes in a row, each a frame long, then a third) is followed.
    f0 = targets_for_motion(motion).f0_hz.copy()
    f0[a + 2] *= 2.0 ** (1.0 / 12.0)
    f0[a + 3] *= 2.0 ** (2.0 / 12.0)
    glide = objective.frame_targets(targets_from_f0(f0), reference=x)
    assert glide.stopped[a:a + 4].all()


def test_a_short_visit_to_another_string_goes_back_to_the_first():
    from elgar_phys.physics.objective import _string_excursions

    A, D, G = 3, 2, 1
    chosen = np.array([A] * 5 + [D] * 4 + [A] * 5 + [D] * 12 + [A] * 3 + [G, D] + [A] * 3
                      + [-1] * 2 + [D] * 2 + [A] * 3)
    allowed = np.ones((len(chosen), 4), dtype=bool)
    out = _string_excursions(chosen, allowed, max_frames=8)
    assert (out[:14] == A).all()  # four frames on D and back: A throughout
    assert (out[14:26] == D).all()  # a passage on D longer than the limit stays
    assert out[29:31].tolist() == [G, D]  # A G D A: not one visit, kept
    assert out[36:38].tolist() == [D, D]  # after a rest the hand may start anywhere
    # Frames the home string cannot stop keep their own string.
    allowed[6, A] = False
    assert _string_excursions(chosen, allowed, 8)[5:9].tolist() == [A, D, A, A]
    # A B A B A, each visit short, ends on A.
    flicker = np.array([A] * 3 + [D] * 4 + [A] * 4 + [D] * 4 + [A] * 3)
    assert (_string_excursions(flicker, np.ones((18, 4), bool), 8) == A).all()


def test_a_held_note_keeps_one_string():
    from elgar_phys.physics.objective import _string_per_note

    C, G = 0, 1
    keys = np.array([48] * 10 + [50] * 4 + [-1] * 2)  # a held note, the next, a rest
    chosen = np.array([C] * 4 + [G] * 6 + [C] * 4 + [-1] * 2)
    allowed = np.ones((16, 4), dtype=bool)
    out = _string_per_note(chosen, keys, allowed)
    assert (out[:10] == G).all() and (out[10:14] == C).all() and (out[14:] == -1).all()
    # A string that cannot stop the note on every frame of it gets no vote.
    allowed[2, G] = False
    assert (_string_per_note(chosen, keys, allowed)[:10] == C).all()


def test_requeried_tangent_planes_see_a_second_part():
    """A point that slides off its plane's part onto a taller neighbour (the hair onto the
    bridge) is seen as inside once the planes are re-queried; the stale plane calls it clear."""
    import trimesh

    from elgar_phys.physics.objective import SDFPairs
    from elgar_phys.scene.kernels import MeshSDF

    low = trimesh.creation.box(extents=(0.1, 0.1, 0.02))  # top at z = 0.01
    tall = trimesh.creation.box(extents=(0.02, 0.1, 0.06))
    tall.apply_translation((0.06, 0.0, 0.0))  # beside it, top at z = 0.03
    sdf = MeshSDF.from_trimesh(low, tall, max_dist=0.2)
    start = torch.tensor([[[0.0, 0.0, 0.015]]], dtype=torch.float64)  # 5 mm above `low`
    moved = start + torch.tensor([0.06, 0.0, 0.0], dtype=torch.float64)  # inside `tall`
    clear = {}
    for every in (0, 1):
        pairs = SDFPairs(sdf, np.zeros(1), np.zeros(1), samples=1, band=0.012, mode="linear",
                         requery_every=every)
        first, _ = pairs(start, start, refresh=True)
        torch.testing.assert_close(first, torch.tensor([0.005], dtype=torch.float64))
        clear[every], _ = pairs(moved, moved, refresh=False)
    assert clear[0].item() > 0.004  # the stale plane of `low`
    # 10 mm inside: nearest are its sides at x = 0.05 and 0.07.
    torch.testing.assert_close(clear[1], torch.tensor([-0.010], dtype=torch.float64))
