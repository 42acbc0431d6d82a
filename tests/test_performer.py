"""The IK performer plays a D-major scale: contact, pitch, bow, penetration and floor in numbers."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from elgar_phys.check import metrics
from elgar_phys.core.pitch import cents
from elgar_phys.geometry import distance, skeleton
from elgar_phys.geometry.bow import BowGeometry, bow_plane
from elgar_phys.geometry.cello import default_cello
from elgar_phys.geometry.cello_mesh import cello_meshes
from elgar_phys.geometry.kinematics import BodyModel
from elgar_phys.motion.file import Motion
from elgar_phys.scene.kernels import MeshSDF
from elgar_phys.synth.performer import (
    FINGER_NAMES,
    Note,
    PerformerConfig,
    PerformerTargets,
    passage_targets,
    perform,
    perform_batch,
    perform_detailed,
)
from elgar_phys.synth.seated_pose import seated_rest_pose

D, A = 2, 3
# D major over the D and A strings in first position, 4 frames a note, open strings included.
SCALE = [Note(D, 0, 0, 4), Note(D, 2, 1, 4), Note(D, 4, 3, 4), Note(D, 5, 4, 4),
         Note(A, 0, 0, 4), Note(A, 2, 1, 4), Note(A, 4, 3, 4), Note(A, 5, 4, 4),
         Note(A, 0, 0, 4)]
LEFT_TIPS = [skeleton.FINGERTIP_NAMES.index(f"left_{f}_tip") for f in FINGER_NAMES]


@pytest.fixture(scope="module", params=["warp", "grid"])
def played(request):
    """The scale played with exact (warp) and with grid cello distances."""
    targets = passage_targets(SCALE)
    result = perform_detailed(targets, PerformerConfig(sdf=request.param))
    m = result.motion
    body = BodyModel.from_betas(m.betas, dtype=torch.float64)
    fk = body(torch.as_tensor(m.axis_angles()), torch.as_tensor(m.trans),
              torch.as_tensor(m.bow_dir))
    return targets, result, fk


def test_motion_fields(played):
    targets, result, _ = played
    m = result.motion
    assert isinstance(m, Motion) and m.num_frames == targets.num_frames == 36
    assert m.fps == 30.0
    np.testing.assert_allclose(np.linalg.norm(m.bow_dir, axis=-1), 1.0, atol=1e-9)
    np.testing.assert_array_equal(m.contact_string, targets.bow_string)
    stopped = targets.stopped
    np.testing.assert_allclose(m.contact_fraction[stopped], targets.stop_fraction[stopped])
    np.testing.assert_allclose(m.contact_fraction[~stopped], 1.0)
    # Legs, pelvis and root keep the seated rest pose.
    rest = seated_rest_pose()
    legs = [skeleton.JOINT_INDEX[n] for n in skeleton.JOINT_NAMES
            if n.endswith(("hip", "knee", "ankle", "foot")) or n == "pelvis"]
    np.testing.assert_allclose(m.axis_angles()[:, legs], np.broadcast_to(
        rest.pose[legs], (m.num_frames, len(legs), 3)), atol=1e-5)
    np.testing.assert_allclose(m.trans, np.broadcast_to(rest.trans, m.trans.shape))


def test_playing_fingertip_on_the_stop_point(played):
    targets, _, fk = played
    g = default_cello()
    stopped = targets.stopped
    point = g.stop_point(np.maximum(targets.stop_string, 0), targets.stop_fraction)
    res = metrics.fcd(fk.fingertips[:, :5].numpy(), point[:, None], stopped[:, None])
    assert res.mean_mm < 3.0
    tips = fk.fingertips[:, LEFT_TIPS].numpy()
    playing = tips[np.arange(len(stopped)), np.maximum(targets.finger - 1, 0)]
    err = np.linalg.norm(playing - point, axis=-1)[stopped]
    assert err.max() < 0.003, err


def test_implied_pitch_matches_every_stopped_frame(played):
    targets, _, fk = played
    g = default_cello()
    pitch, string = metrics.implied_pitch(fk.fingertips[:, :5].numpy(), g.nut, g.bridge,
                                          g.open_pitch_hz)
    stopped = targets.stopped
    want = g.open_pitch_hz[targets.stop_string[stopped]] / targets.stop_fraction[stopped]
    assert np.all(np.abs(cents(pitch[stopped], want)) <= 50.0)
    np.testing.assert_array_equal(string[stopped], targets.stop_string[stopped])
    played_hz = metrics.played_pitch(fk.fingertips[:, :5].numpy(), targets.bow_string, g.nut,
                                     g.bridge, g.open_pitch_hz)
    f0 = g.open_pitch_hz[targets.bow_string] / np.where(stopped, targets.stop_fraction, 1.0)
    assert np.all(np.abs(cents(played_hz, f0)) <= 50.0)


def test_higher_fingers_hover_well_clear_of_the_touch_band(played):
    """The fingers on the bridge side of the playing one keep their hover over every string:
    a margin over the check's 8-mm touch band that a model of this data can miss by without
    sounding a semitone sharp."""
    targets, _, fk = played
    g, cfg = default_cello(), PerformerConfig()
    tips = fk.fingertips[:, LEFT_TIPS].numpy()
    dist = distance.point_segment_distance(tips[:, :, None], g.nut, g.bridge)  # (T, 4, 4)
    higher = np.arange(4)[None, :] >= targets.finger[:, None]  # finger k + 1 above the playing
    higher &= targets.stopped[:, None]
    assert higher.sum() >= 30
    clearance = dist.min(axis=2)[higher]
    assert clearance.min() > cfg.hover_min_m - 0.0015, clearance.min()
    assert np.median(clearance) > cfg.hover_m - 0.0015, np.median(clearance)


def test_bow_on_the_string_clear_of_its_neighbours(played):
    targets, result, fk = played
    g = default_cello()
    string, dist = metrics.bow_string(fk.frog.numpy(), fk.tip.numpy(), g.nut, g.bridge,
                                      threshold_m=0.002)
    rows = np.arange(targets.num_frames)
    np.testing.assert_array_equal(string, targets.bow_string)
    assert dist[rows, targets.bow_string].max() < 0.002
    others = dist.copy()
    others[rows, targets.bow_string] = np.inf
    # 3.5 mm asked (bow_clearance_m); the low-passed frames of a string crossing keep 2.5 mm.
    assert others.min() >= 0.0025
    # Across the string, and touching it at the asked place along the hair.
    b = result.motion.bow_dir
    across = np.abs((b * g.string_direction[targets.bow_string]).sum(-1))
    assert np.degrees(np.arcsin(across)).max() < 5.0
    sounding = (g.bridge[targets.bow_string]
                + targets.sounding_point_m[:, None] * g.string_direction[targets.bow_string])
    along = ((sounding - fk.frog.numpy()) * b).sum(-1) / BowGeometry().length
    assert np.abs(along - targets.bow_position).max() < 0.01


def test_nothing_inside_the_cello(played):
    _, _, fk = played
    sdf = MeshSDF.from_trimesh(*cello_meshes().values())
    caps, _ = skeleton.collision_shapes(BodyModel.from_betas().joints_rest_np)
    j = np.array([c.body for c in caps])
    P, R = fk.joints.numpy()[:, j], fk.rotations.numpy()[:, j]
    a = P + np.einsum("tnab,nb->tna", R, np.array([c.start for c in caps]))
    b = P + np.einsum("tnab,nb->tna", R, np.array([c.end for c in caps]))
    radius = np.tile([c.radius for c in caps], len(P))
    res = sdf.capsule_signed_distance(a.reshape(-1, 3), b.reshape(-1, 3), radius, samples=9)
    assert np.asarray(res.distance).min() > -0.002
    tips = sdf.signed_distance(fk.fingertips.numpy().reshape(-1, 3))
    assert np.asarray(tips.sdf).min() > -0.002
    # The bow hair, frog to tip, stays out of the wooden parts.
    u = np.linspace(0.0, 1.0, 40)[None, :, None]
    hair = fk.frog.numpy()[:, None] + u * (fk.tip.numpy() - fk.frog.numpy())[:, None]
    assert np.asarray(sdf.signed_distance(hair.reshape(-1, 3)).sdf).min() > 0.0


def test_feet_on_the_floor(played):
    _, _, fk = played
    caps, _ = skeleton.collision_shapes(BodyModel.from_betas().joints_rest_np)
    low = []
    for c in (c for c in caps if c.group == "foot"):
        P, R = fk.joints.numpy()[:, c.body], fk.rotations.numpy()[:, c.body]
        for end in (c.start, c.end):
            low.append((P + R @ np.asarray(end))[:, 2] - c.radius)
    low = np.min(low, axis=0)
    assert np.all(np.abs(low) <= 0.005) and low.min() >= -0.002


def test_bow_plane_tilts_away_from_the_neighbours():
    g = default_cello()
    for s in range(4):
        contact, direction, normal = bow_plane(g, s, 0.05)
        assert abs(direction @ g.string_direction[s]) < 1e-9
        assert abs(direction @ normal) < 1e-9
        d = distance.point_segment_distance(contact, g.bridge[s], g.nut[s])
        assert d == pytest.approx(g.string_radius[s], abs=1e-6)
    # The G string lies below the D-G line through the arch: bowing it tilts the other way
    # from bowing D.
    _, d_g, _ = bow_plane(g, 1, 0.05)
    _, d_d, _ = bow_plane(g, 2, 0.05)
    assert np.sign(d_g @ g.axis_front) != np.sign(d_d @ g.axis_front)


def test_targets_are_validated():
    with pytest.raises(ValueError, match="finger"):
        PerformerTargets([0], [0.9], [5], [0], [0.5], [0.05])
    with pytest.raises(ValueError, match="stop_string"):
        PerformerTargets([4], [0.9], [1], [0], [0.5], [0.05])
    with pytest.raises(ValueError, match="bow_position"):
        PerformerTargets([0], [0.9], [1], [0], [1.5], [0.05])


def test_passage_bowing():
    t = passage_targets([Note(D, 2, 1, 6), Note(D, 4, 3, 6, slur=True), Note(A, 0, 0, 6),
                         Note(-1, 0, 0, 3)])
    pos = t.bow_position
    assert np.all(np.diff(pos[:12]) > 0)  # one down bow over the slur
    assert np.all(np.diff(pos[12:18]) < 0)  # then an up bow
    assert np.all(t.bow_string[18:] == -1) and np.all(pos[18:] == pos[18])


def test_deterministic_and_silent_frames():
    notes = [Note(D, 2, 1, 3), Note(-1, 0, 0, 2)]
    cfg = PerformerConfig(iterations=15)
    a, b = perform(passage_targets(notes), cfg), perform(passage_targets(notes), cfg)
    np.testing.assert_array_equal(a.poses, b.poses)
    np.testing.assert_array_equal(a.contact_string, [2, 2, 2, -1, -1])
    np.testing.assert_array_equal(a.f0[3:], 0.0)


# ---- the grid SDF and the batched solve ------------------------------------------------------


@pytest.fixture(scope="module")
def grid_and_exact():
    from elgar_phys.physics.grid_sdf import GridSDF

    meshes = list(cello_meshes().values())
    return GridSDF.cached(), MeshSDF.from_trimesh(*meshes, max_dist=0.15), meshes


def test_grid_sdf_matches_the_exact_sdf_near_the_surface(grid_and_exact):
    grid, exact, meshes = grid_and_exact
    rng = np.random.default_rng(0)
    verts = np.concatenate([m.vertices for m in meshes])
    p = verts[rng.integers(0, len(verts), 30000)] + rng.normal(size=(30000, 3)) * 0.006
    want = np.asarray(exact.signed_distance(p).sdf)
    got = grid(torch.as_tensor(p, dtype=torch.float32)).numpy()
    err_mm = np.abs(got - want) * 1000.0
    near = (want >= 0.0) & (want < 0.003)  # where fingertips, bow and hands touch
    assert near.sum() > 3000
    # Measured: mean 0.011 mm, p99 0.33 mm, max 0.93 mm (at convex mesh edges).
    assert err_mm[near].mean() < 0.05
    assert np.percentile(err_mm[near], 99) < 0.5
    assert err_mm[near].max() < 1.5
    inside = (want < 0) & (want > -0.005)
    assert np.percentile(err_mm[inside], 99) < 0.8
    # Signs agree wherever the surface is more than a grid error away.
    clear = np.abs(want) > 0.0015
    np.testing.assert_array_equal(np.sign(got[clear]), np.sign(want[clear]))


def test_grid_sdf_gradient_is_the_surface_normal(grid_and_exact):
    grid, exact, meshes = grid_and_exact
    rng = np.random.default_rng(1)
    verts = np.concatenate([m.vertices for m in meshes])
    p = verts[rng.integers(0, len(verts), 5000)] + rng.normal(size=(5000, 3)) * 0.004
    res = exact.signed_distance(p)
    x = torch.as_tensor(p, dtype=torch.float64).requires_grad_(True)
    grid.to(dtype=torch.float64)(x).sum().backward()
    g = x.grad.numpy()
    normal = np.asarray(res.normal)
    sel = np.abs(np.asarray(res.sdf)) > 0.001
    cos = (g[sel] * normal[sel]).sum(-1) / np.linalg.norm(g[sel], axis=-1)
    assert np.median(cos) > 0.99 and np.mean(cos > 0.9) > 0.95
    # Far outside the grid the distance saturates.
    far = grid(torch.tensor([[5.0, 5.0, 5.0]]))
    assert float(far) == pytest.approx(grid.clip)


def test_batched_solve_equals_clips_solved_alone():
    """Clips solved together play as they do alone. Not bit for bit: float rounding differs
    with the batch size (vectorised tails), and Adam's normalised steps turn near-zero
    gradients of that size into steps of up to the learning rate early on; the decaying
    learning rate pulls them together again (measured: 6 mm apart after 40 of 40 iterations,
    0.5 mm after 100 of 100, 0.4 mm after 300 of 300)."""
    cfg = PerformerConfig(iterations=100)
    a = passage_targets([Note(D, 2, 1, 5), Note(A, 0, 0, 4)])
    b = passage_targets([Note(A, 4, 3, 6), Note(-1, 0, 0, 3), Note(D, 0, 0, 3)])
    together = perform_batch([a, b], cfg)
    body = BodyModel.from_betas(together[0].betas, dtype=torch.float64)

    def fk(m: Motion):
        return body(torch.as_tensor(m.axis_angles()), torch.as_tensor(m.trans),
                    torch.as_tensor(m.bow_dir))

    for clip, m in zip((a, b), together, strict=True):
        alone = perform(clip, cfg)
        assert m.num_frames == clip.num_frames
        np.testing.assert_array_equal(m.contact_string, alone.contact_string)
        np.testing.assert_array_equal(m.f0, alone.f0)
        x, y = fk(m), fk(alone)
        assert (x.fingertips - y.fingertips).norm(dim=-1).max() < 0.001
        assert (x.tip - y.tip).norm(dim=-1).max() < 0.001


def test_auto_sdf_is_the_grid_on_every_device():
    """A set's motions must not depend on where it was built: "auto" is the grid the shipped
    model's GPU-built sets used, on the CPU too, even where warp is installed."""
    from elgar_phys.synth.performer import resolve_sdf

    assert resolve_sdf(PerformerConfig()) == "grid"
    assert resolve_sdf(PerformerConfig(device="cuda")) == "grid"
    assert resolve_sdf(PerformerConfig(sdf="warp")) == "warp"
    with pytest.raises(ValueError, match="sdf must be"):
        resolve_sdf(PerformerConfig(sdf="exact"))


def test_performer_runs_without_warp_and_trimesh(grid_and_exact):
    """A fresh interpreter where warp and trimesh cannot be imported plays a note on the grid
    SDF, seated pose and neck profile from the cache (filled here first)."""
    import subprocess
    import sys

    from elgar_phys.synth.seated_pose import neck_back_profile

    seated_rest_pose()
    neck_back_profile()

    code = (
        "import sys\n"
        "sys.modules['warp'] = None; sys.modules['trimesh'] = None\n"
        "import torch; torch.set_num_threads(1)\n"
        "from elgar_phys.synth.performer import (Note, PerformerConfig, passage_targets,\n"
        "    perform, resolve_sdf)\n"
        "cfg = PerformerConfig(iterations=3)\n"
        "assert resolve_sdf(cfg) == 'grid'\n"
        "m = perform(passage_targets([Note(2, 2, 1, 4)]), cfg)\n"
        "assert 'warp' not in {k for k, v in sys.modules.items() if v is not None}\n"
        "print(m.num_frames)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip() == "4"


def test_rest_frames_of_the_coarse_pass_start_from_their_bowed_neighbours():
    """Lifted-bow coarse frames become the linear blend of the bowed frames around them (held
    before the first and after the last); bowed frames are kept; clips stay apart."""
    from elgar_phys.synth.performer import PerformerTargets, _bridge_rests, _coarse_frames

    def clip(bow: list[int]) -> PerformerTargets:
        n = len(bow)
        return PerformerTargets(np.full(n, -1), np.ones(n), np.zeros(n, dtype=int), np.array(bow),
                              np.full(n, 0.5), np.full(n, 0.05))

    stride = 2
    # Coarse frames 0, 2, 4, 6, 8, 9: lifted at 0 (start), 4 and 6 (a rest), 9 (end).
    a = clip([-1, -1, 1, 1, -1, -1, -1, -1, 2, -1])
    b = clip([3, 3, 3, 3, 3])  # all bowed: untouched
    n_a, n_b = len(_coarse_frames(10, stride)), len(_coarse_frames(5, stride))
    x = torch.arange(n_a + n_b, dtype=torch.float64)[:, None] * 10 + torch.tensor([[0.0, 1.0]])
    out = _bridge_rests(x, [a, b], stride)
    xa = x[:n_a]
    torch.testing.assert_close(out[0], xa[1])  # before the first bowed frame: held
    torch.testing.assert_close(out[1], xa[1])
    torch.testing.assert_close(out[2], xa[1] + (xa[4] - xa[1]) / 3)
    torch.testing.assert_close(out[3], xa[1] + 2 * (xa[4] - xa[1]) / 3)
    torch.testing.assert_close(out[4], xa[4])
    torch.testing.assert_close(out[5], xa[4])  # after the last: held
    torch.testing.assert_close(out[n_a:], x[n_a:])
