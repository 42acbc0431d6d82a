"""Refinement repairs planted faults: the check fails (or names the fault) before and passes
after, with the body away from the hands nearly where it was. The clean motion is the built-in
demo performance; each fault is planted in the motion itself."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from planted_faults import copy_motion, plant_bow_on_the_g_string, pose_motion

from elgar_phys.audio.targets import targets_for_motion, targets_from_f0
from elgar_phys.check.measure import CheckConfig, CheckReport, Thresholds, check_motion
from elgar_phys.geometry import skeleton
from elgar_phys.geometry.bow import bow_frame
from elgar_phys.geometry.cello import default_cello
from elgar_phys.geometry.rotations import axis_angle_to_matrix, matrix_to_axis_angle
from elgar_phys.motion.file import Motion, MotionError, to_model_vector
from elgar_phys.physics.guidance import guidance_fn, guidance_weight
from elgar_phys.physics.refine import (
    RefineConfig,
    RepairConfig,
    blend_runs,
    deep_runs,
    joint_deviation_mm,
    motion_from_vector,
    refine_in_blocks,
    refine_motion,
)
from elgar_phys.scene.queries import cello_sdfs

GEOM = default_cello()
D = 2
NO_MUJOCO = CheckConfig(with_mujoco=False)


@pytest.fixture(scope="module")
def clean() -> Motion:
    from elgar_phys.motion.file import demo_motion_path, load_motion

    return load_motion(demo_motion_path())


def _bisect(depth_of, target: float, lo: float, hi: float) -> float:
    """Angle in [lo, hi] where depth_of(angle) reaches target (depth grows from lo to hi)."""
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        if depth_of(mid) < target:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def _turn(aa: np.ndarray, axis_angle: np.ndarray) -> np.ndarray:
    """Axis-angle `aa` followed (in its own frame) by `axis_angle`."""
    r = axis_angle_to_matrix(torch.as_tensor(aa)) @ axis_angle_to_matrix(
        torch.as_tensor(axis_angle, dtype=torch.float64))
    return matrix_to_axis_angle(r).numpy()


def test_clean_motion_stays_put(clean):
    targets = targets_for_motion(clean)
    out, info = refine_motion(clean, targets, RefineConfig(min_steps=0))
    assert info.passed and info.steps == 0  # already within the thresholds: nothing to do
    np.testing.assert_allclose(out.poses, clean.poses, atol=1e-6)
    out, info = refine_motion(clean, targets, RefineConfig(steps=10, stop_when_passing=False))
    assert info.steps == 10
    dev = joint_deviation_mm(clean, out)
    # Forced on, the acceleration term smooths the performer's quickest moves (bow changes,
    # shifts): the hands most, ~4 mm in 10 steps; the body under a millimetre.
    assert dev["body_mm"] < 1.0 and dev["hands_mm"] < 5.0, dev


def test_passing_waits_for_the_jerk_limit(clean):
    """The clean demo meets the thresholds as it is: returned at once, unless the jerk must
    fall by more than any refinement can make it (then the budget runs out, not passed)."""
    targets = targets_for_motion(clean)
    quick = dict(steps=4, check_every=2, min_steps=0)
    _, info = refine_motion(clean, targets, RefineConfig(**quick))
    assert info.passed and info.steps == 0
    _, info = refine_motion(clean, targets, RefineConfig(**quick, max_jerk_growth=-0.99))
    assert not info.passed and info.steps == 4


def test_last_round_queries_the_meshes_exactly(clean, monkeypatch):
    """In linear mode the budget's last round (and only it) runs on exact SDF queries."""
    from elgar_phys.physics.objective import ObjectiveConfig, PhysicsObjective

    switched: list[str] = []
    original = PhysicsObjective.set_sdf_mode

    def record(self, mode):
        switched.append(mode)
        original(self, mode)

    monkeypatch.setattr(PhysicsObjective, "set_sdf_mode", record)
    targets = targets_from_f0(targets_for_motion(clean).f0_hz * 2.0 ** (1.0 / 12.0))
    config = RefineConfig(steps=6, check_every=2, min_steps=6, stop_when_passing=False,
                          objective=ObjectiveConfig(sdf_mode="linear"))
    _, info = refine_motion(clean, targets, config)
    assert info.steps == 6 and switched == ["tape"]
    switched.clear()
    refine_motion(clean, targets, RefineConfig(**{**config.__dict__, "exact_rounds": 0}))
    assert switched == []


def _plant_finger_in_fingerboard(m: Motion, frames: range, depth: float) -> Motion:
    """The left index fingertip's cap `depth` into the fingerboard (its joints turned by IK)."""
    body, _, layout, posed = pose_motion(m)
    cap = layout.capsule_names.index("left_index3")
    joints = [skeleton.finger_joint("left", "index", k) for k in (1, 2, 3)]
    neck = cello_sdfs(GEOM)["neck"]
    r = layout.capsule_radius[cap]
    poses = m.poses.copy()
    for f in frames:
        aa = torch.as_tensor(poses[f].reshape(55, 3))
        res = neck.signed_distance(posed.capsule_b[f, cap].numpy()[None])
        target = torch.as_tensor(res.closest[0] + res.normal[0] * (r - depth))
        delta = torch.zeros(3, 3, dtype=torch.float64, requires_grad=True)
        opt = torch.optim.Adam([delta], lr=0.02)
        for _ in range(150):
            a2 = aa.clone()
            a2[joints] = aa[joints] + delta
            out = body(axis_angle_to_matrix(a2)[None], torch.as_tensor(m.trans[f:f + 1]))
            end = out.joints[0, joints[2]] + out.rotations[0, joints[2]] @ torch.as_tensor(
                layout.capsule_end[cap])
            loss = ((end - target) ** 2).sum()
            opt.zero_grad()
            loss.backward()
            opt.step()
        a2 = aa.clone()
        a2[joints] = aa[joints] + delta.detach()
        poses[f] = a2.reshape(-1).numpy()
    return copy_motion(m, poses=poses)


def _plant_bow_through_the_cello(m: Motion, frames: range, depth: float) -> Motion:
    """The bow tilted about the frog until it is `depth` deep in the cello."""
    _, fk, layout, _ = pose_motion(m)
    allparts = cello_sdfs(GEOM)["all"]
    bow_dir = m.bow_dir.copy()

    def depth_of(d, frog) -> float:
        R = bow_frame(d, GEOM.bow_stick_side)
        a = frog + layout.bow_start @ R.T
        b = frog + layout.bow_end @ R.T
        return float(-allparts.capsule_clearance(a, b, layout.bow_radius).min())

    for f in frames:
        frog, d0 = fk.frog[f].numpy(), bow_dir[f]
        axis = np.cross(d0, GEOM.axis_front)
        axis /= np.linalg.norm(axis)

        def tilted(angle, d0=d0, axis=axis):
            return axis_angle_to_matrix(torch.as_tensor(axis * angle)).numpy() @ d0

        sign = 1.0 if depth_of(tilted(0.3), frog) > depth_of(tilted(-0.3), frog) else -1.0
        angle = _bisect(lambda a, frog=frog, tilted=tilted, sign=sign:
                        depth_of(tilted(sign * a), frog), depth, 0.0, 0.5)
        bow_dir[f] = tilted(sign * angle)
    return copy_motion(m, bow_dir=bow_dir)


def _plant_foot_under_the_floor(m: Motion, frames: range, depth: float) -> Motion:
    """Plantar flexion of the left ankle dips the toes `depth` under the floor."""
    body, _, layout, _ = pose_motion(m)
    cap = layout.capsule_names.index("left_foot")
    ankle = skeleton.JOINT_INDEX["left_ankle"]
    r = layout.capsule_radius[cap]
    poses = m.poses.copy()

    def flexed(angle: float, f: int) -> np.ndarray:
        aa = poses[f].reshape(55, 3).copy()
        aa[ankle] = _turn(aa[ankle], np.array([angle, 0.0, 0.0]))
        return aa

    def sunk(angle: float, f: int) -> float:
        out = body(torch.as_tensor(flexed(angle, f))[None], torch.as_tensor(m.trans[f:f + 1]))
        R, p = out.rotations[0, ankle].numpy(), out.joints[0, ankle].numpy()
        low = min((p + R @ layout.capsule_start[cap])[2], (p + R @ layout.capsule_end[cap])[2])
        return r - low

    for f in frames:
        poses[f] = flexed(_bisect(lambda a, f=f: sunk(a, f), depth, 0.0, 0.8), f).reshape(-1)
    return copy_motion(m, poses=poses)


FINGERBOARD, WRONG_STRING, BOW_THROUGH = range(5, 8), range(4, 12), range(12, 16)
FOOT, SEMITONE = range(20, 26), range(20, 24)


@pytest.fixture(scope="module")
def repaired(clean):
    """Three faults planted in one motion (disjoint frames or body parts), refined once."""
    faulty = _plant_finger_in_fingerboard(clean, FINGERBOARD, 0.005)
    faulty = _plant_foot_under_the_floor(faulty, FOOT, 0.008)
    # A, index finger, B: the audio says C instead.
    f0 = targets_for_motion(clean).f0_hz.copy()
    f0[SEMITONE.start:SEMITONE.stop] *= 2.0 ** (1.0 / 12.0)
    targets = targets_from_f0(f0)
    before = check_motion(faulty, targets, config=NO_MUJOCO)
    # Four wrong frames of 36 would pass the default thresholds: ask for every frame.
    config = RefineConfig(thresholds=Thresholds(implied_pitch_accuracy=1.0))
    out, info = refine_motion(faulty, targets, config)
    after = check_motion(out, targets, config=NO_MUJOCO)
    dev = joint_deviation_mm(faulty, out)
    print(f"\n  planted faults: {len(before.failures)} failures -> {len(after.failures)}; FCD "
          f"{before.summary['fcd_mm']:.2f} -> {after.summary['fcd_mm']:.2f} mm, BSD "
          f"{before.summary['bsd_mm']:.2f} -> {after.summary['bsd_mm']:.2f} mm, jerk "
          f"{before.summary['jerk_m_s3']:.0f} -> {after.summary['jerk_m_s3']:.0f} m/s³, "
          f"joints {dev['body_mm']:.2f} mm away from the hands (max {dev['body_max_mm']:.1f}), "
          f"{info.steps} steps, {info.seconds:.1f} s")
    for cls in ("hand-fingerboard", "feet-floor"):
        print(f"  {cls}: {before.classes[cls]['max_mm']:.1f} -> "
              f"{after.classes[cls]['max_mm']:.1f} mm")
    return faulty, before, after, out, info


def test_refinement_passes_and_keeps_the_body(repaired):
    faulty, before, after, out, info = repaired
    assert not before.passed and after.passed, after.failures
    assert info.passed and info.report.passed
    dev = joint_deviation_mm(faulty, out)
    assert dev["body_mm"] < 2.0, dev
    assert after.summary["fcd_mm"] < 2.0 and after.summary["bsd_mm"] < 2.0
    assert after.summary["jerk_m_s3"] <= 1.1 * before.summary["jerk_m_s3"]
    for s in after.classes.values():
        assert s["max_mm"] <= 0.5, s


def test_finger_pushed_into_the_fingerboard(repaired):
    _, before, after, _, _ = repaired
    s = before.classes["hand-fingerboard"]
    assert s["ranges"] == [(FINGERBOARD.start, FINGERBOARD.stop)] and s["max_mm"] > 4.0
    assert after.classes["hand-fingerboard"]["frame_ratio"] == 0.0


def test_bow_through_the_cello_body(clean):
    faulty = _plant_bow_through_the_cello(clean, BOW_THROUGH, 0.010)
    targets = targets_for_motion(faulty)
    before = check_motion(faulty, targets, config=NO_MUJOCO)
    out, info = refine_motion(faulty, targets)
    after = check_motion(out, targets, config=NO_MUJOCO)
    s = before.classes["bow-cello"]
    assert s["ranges"] == [(BOW_THROUGH.start, BOW_THROUGH.stop)] and s["max_mm"] > 9.0
    assert after.passed, after.failures
    assert after.classes["bow-cello"]["frame_ratio"] == 0.0
    assert after.summary["bsd_mm"] < 2.0 and joint_deviation_mm(faulty, out)["body_mm"] < 2.0
    print(f"\n  bow through the cello: {s['max_mm']:.1f} -> "
          f"{after.classes['bow-cello']['max_mm']:.1f} mm, BSD {before.summary['bsd_mm']:.2f} "
          f"-> {after.summary['bsd_mm']:.2f} mm, {info.steps} steps")


def test_foot_under_the_floor(repaired):
    _, before, after, _, _ = repaired
    s = before.classes["feet-floor"]
    assert s["ranges"] == [(FOOT.start, FOOT.stop)] and abs(s["max_mm"] - 8.0) < 0.5
    assert after.classes["feet-floor"]["frame_ratio"] == 0.0


def test_bow_on_the_wrong_string(clean):
    faulty = plant_bow_on_the_g_string(clean, WRONG_STRING)
    targets = targets_for_motion(faulty)
    before = check_motion(faulty, targets, config=NO_MUJOCO)
    config = RefineConfig(thresholds=Thresholds(string_agreement=1.0,
                                                implied_pitch_accuracy=1.0))
    out, info = refine_motion(faulty, targets, config)
    after = check_motion(out, targets, config=NO_MUJOCO)
    assert before.events["string_mismatch"] == [(WRONG_STRING.start, WRONG_STRING.stop)]
    assert after.passed and after.events["string_mismatch"] == []
    # The acceleration term lets the hair lag the D-to-A crossing after the fault by a frame.
    assert sum(b - a for a, b in after.events["bow_off_string"]) <= 1, after.events
    bowed = np.asarray(after.series["bow_string"])
    np.testing.assert_array_equal(bowed, np.asarray(after.series["target_string"]))
    assert after.summary["bsd_mm"] < 2.0 and joint_deviation_mm(faulty, out)["body_mm"] < 2.0
    print(f"\n  bow on the G string: BSD {before.summary['bsd_mm']:.2f} -> "
          f"{after.summary['bsd_mm']:.2f} mm, {info.steps} steps")


def test_finger_a_semitone_off(repaired):
    _, before, after, _, _ = repaired
    assert (SEMITONE.start, SEMITONE.stop) in before.events["pitch_error"]
    assert after.events["pitch_error"] == [] and after.summary["implied_pitch_accuracy"] == 1.0


def test_motion_without_a_bow_is_refused(clean):
    with pytest.raises(MotionError, match="bow"):
        refine_motion(copy_motion(clean, bow_dir=None))


def test_vector_round_trip_keeps_the_motion(clean):
    back = motion_from_vector(to_model_vector(clean), clean)
    np.testing.assert_allclose(back.rotation_matrices().numpy(),
                               clean.rotation_matrices().numpy(), atol=1e-9)
    np.testing.assert_array_equal(back.contact_string, clean.contact_string)


def test_guidance_gradient_matches_finite_differences(clean):
    from elgar_phys.physics.objective import PhysicsObjective

    class Affine:  # a normaliser with a non-trivial scale
        def __init__(self, mean, std):
            self.mean, self.std = mean, std

        def denormalize(self, x):
            return x * self.std + self.mean

    x = to_model_vector(clean).double()
    norm = Affine(x.mean(0), x.std(0) + 0.1)
    xn = (x - norm.mean) / norm.std
    f0 = targets_for_motion(clean).f0_hz.copy()
    f0[20:24] *= 2.0 ** (1.0 / 12.0)  # a fault for the gradient to act on
    obj = PhysicsObjective.for_motion(clean, dtype=torch.float64)
    targets = obj.frame_targets(targets_from_f0(f0), choose_from=x)
    g = guidance_fn(obj, norm, targets, strength=2.0, schedule="constant")
    grad = g(xn[None], 10)[0]
    assert grad.shape == xn.shape and torch.isfinite(grad).all() and grad.abs().max() > 0
    j = int(grad.abs().argmax())
    row, col = divmod(j, xn.shape[1])
    h = 1e-6

    def cost(v):
        return float(obj(norm.denormalize(v), targets, refresh=True)["total"])

    plus, minus = xn.clone(), xn.clone()
    plus[row, col] += h
    minus[row, col] -= h
    fd = 2.0 * (cost(plus) - cost(minus)) / (2 * h)
    assert float(grad[row, col]) == pytest.approx(fd, rel=1e-3)
    # A step against the gradient lowers the cost.
    assert cost(xn - 1e-3 * grad / grad.abs().max()) < cost(xn)


def test_guidance_schedules():
    t = torch.tensor([0, 500, 999])
    assert guidance_weight(t, "constant").tolist() == [1.0, 1.0, 1.0]
    np.testing.assert_allclose(guidance_weight(t, "linear").numpy(), [1.0, 0.5, 0.001])
    np.testing.assert_allclose(guidance_weight(t, "cosine").numpy(),
                               [1.0, 0.5, np.cos(0.4995 * np.pi) ** 2], atol=1e-12)
    assert guidance_weight(t, "linear", start=0.4).tolist() == [1.0, 0.0, 0.0]
    with pytest.raises(ValueError):
        guidance_weight(t, "exponential")


def test_cli_refines_and_never_overwrites_the_input(clean, tmp_path, capsys):
    from elgar_phys.cli import main
    from elgar_phys.motion.file import load_motion, save_motion

    src = save_motion(clean, tmp_path / "in.npz")
    before = src.read_bytes()
    assert main(["refine", str(src), "-o", str(src), "--no-mujoco"]) == 2
    assert "overwrite" in capsys.readouterr().err
    assert main(["refine", str(src), "-o", str(tmp_path / "nope" / "x.npz")]) == 2
    assert main(["refine", str(tmp_path / "missing.npz"), "-o", str(tmp_path / "o.npz")]) == 2
    out = tmp_path / "out.npz"
    assert main(["refine", str(src), "-o", str(out), "--no-mujoco", "--steps", "5"]) == 0
    text = capsys.readouterr().out
    assert "in.npz (before)" in text and "out.npz (after)" in text and "PASS" in text
    assert "refined in 0 steps" in text  # it passed as it was
    assert src.read_bytes() == before
    refined = load_motion(out)
    assert refined.num_frames == clean.num_frames
    np.testing.assert_allclose(refined.poses, clean.poses, atol=1e-6)
    np.testing.assert_array_equal(refined.contact_string, clean.contact_string)


def test_guidance_on_a_batch_of_windows(clean):
    from elgar_phys.physics.objective import PhysicsObjective

    class Identity:
        def denormalize(self, x):
            return x

    x = to_model_vector(clean).float()[:12]
    f0 = targets_for_motion(clean).f0_hz[:12] * 2.0 ** (1.0 / 12.0)
    obj = PhysicsObjective.for_motion(clean.slice(0, 12))
    targets = targets_from_f0(f0)
    single = guidance_fn(obj, Identity(), targets, schedule="linear")(x, 0)
    batch = guidance_fn(obj, Identity(), targets, schedule="linear")(torch.stack([x, x]), 0)
    assert batch.shape == (2, 12, 309)
    # Each window gets its own per-frame mean cost's gradient, whatever the batch size.
    torch.testing.assert_close(batch[0], single, rtol=1e-4, atol=1e-6)
    torch.testing.assert_close(batch[1], single, rtol=1e-4, atol=1e-6)
    listed = guidance_fn(obj, Identity(), [targets, targets])(torch.stack([x, x]), 0)
    torch.testing.assert_close(listed, batch, rtol=1e-4, atol=1e-6)
    half = guidance_fn(obj, Identity(), targets, schedule="linear")(x, 500)
    torch.testing.assert_close(half, 0.5 * single, rtol=1e-4, atol=1e-6)
    # As ddim_loop calls it: step index 1 of timesteps (750, 500, 250) is timestep 500.
    stepped = guidance_fn(obj, Identity(), targets, schedule="linear",
                          timesteps=[750, 500, 250])(x, 1)
    torch.testing.assert_close(stepped, half, rtol=1e-4, atol=1e-6)


def test_blocks_fix_a_fault_across_their_seam(clean):
    """Blocks of 16 frames overlapping by 4 (seams at 12..16 and 24..28) fix a semitone fault
    on frames 20..24 and a finger in the fingerboard on 5..8, like one batch does."""
    faulty = _plant_finger_in_fingerboard(clean, FINGERBOARD, 0.005)
    f0 = targets_for_motion(clean).f0_hz.copy()
    f0[SEMITONE.start:SEMITONE.stop] *= 2.0 ** (1.0 / 12.0)
    targets = targets_from_f0(f0)
    config = RefineConfig(steps=120, min_steps=120, check_every=120)
    out, info = refine_in_blocks(faulty, targets, config, block_frames=16, overlap_frames=4)
    assert out.num_frames == clean.num_frames and np.isfinite(out.poses).all()
    after = check_motion(out, targets, config=NO_MUJOCO)
    assert after.events["pitch_error"] == [], after.events
    assert after.classes["hand-fingerboard"]["max_mm"] <= 0.5
    whole, _ = refine_motion(faulty, targets, config)
    dev = joint_deviation_mm(whole, out)
    assert dev["body_mm"] < 2.0 and dev["hands_mm"] < 5.0, dev
    # One block: the same as refine_motion.
    one, _ = refine_in_blocks(faulty, targets, config, block_frames=100)
    np.testing.assert_array_equal(one.poses, whole.poses)


def _report_with_depths(**depth_mm) -> CheckReport:
    t = len(next(iter(depth_mm.values())))
    series = {f"depth_mm/{k.replace('_', '-')}": np.asarray(v, float)
              for k, v in depth_mm.items()}
    return CheckReport("m", t, 30.0, {}, {}, series)


def test_deep_short_runs_are_widened_merged_and_long_ones_left():
    config = RepairConfig(depth_mm=4.0, max_run=3, pad=1)
    body = np.zeros(30)
    body[[5, 6]] = 9.0       # a short glitch
    body[[9]] = 5.0          # another, whose widened run touches the first
    body[15:22] = 9.0        # too long: a pose, not a glitch
    body[28:] = 6.0          # at the clip's end
    fingers = np.zeros(30)
    fingers[12] = 20.0       # fingers on a neighbour string: the lift's job
    report = _report_with_depths(body_cello=body, fingers_other_strings=fingers)
    assert deep_runs(report, config) == [(4, 11), (27, 30)]
    assert deep_runs(_report_with_depths(body_cello=np.full(5, 9.0)), config) == []
    # With the previous check: only frames deep in both (stuck, not on their way out).
    earlier = body.copy()
    earlier[[6, 9]] = 1.0
    assert deep_runs(report, config, _report_with_depths(body_cello=earlier)) == [(4, 7), (27, 30)]


def test_blended_runs_join_their_neighbours():
    x = torch.arange(10, dtype=torch.float64)[:, None].repeat(1, 3) ** 2
    y = blend_runs(x, [(2, 5), (8, 10), (0, 1)])
    torch.testing.assert_close(y[2:5, 0], x[1, 0] + (x[5, 0] - x[1, 0]) * torch.tensor(
        [0.25, 0.5, 0.75], dtype=torch.float64))
    assert torch.equal(y[8:], x[7].expand(2, 3)) and torch.equal(y[0], x[1])
    assert torch.equal(y[[1, 5, 6, 7]], x[[1, 5, 6, 7]])


def test_a_stuck_deep_run_is_blended_from_its_neighbours(clean):
    # Adam at lr 0 leaves the bow planted 10 mm in the cello, so the run is still deep at the
    # second check and the repair alone can move it.
    faulty = _plant_bow_through_the_cello(clean, BOW_THROUGH, 0.010)
    targets = targets_for_motion(faulty)
    config = RefineConfig(optimizer="adam", lr=0.0, steps=3, min_steps=0, check_every=1,
                          reach=None, repair=RepairConfig(), max_jerk_growth=None)
    before = check_motion(faulty, targets, config=NO_MUJOCO)
    [(a, b)] = deep_runs(before, config.repair)
    assert BOW_THROUGH.start - 2 <= a and b <= BOW_THROUGH.stop + 2
    out, info = refine_motion(faulty, targets, config)
    assert info.repaired_frames == b - a
    depth = check_motion(out, targets, config=NO_MUJOCO).series["depth_mm/bow-cello"]
    assert before.series["depth_mm/bow-cello"][a:b].max() > 9.0 and depth[a:b].max() < 1.0
    x_in, x_out = to_model_vector(faulty), to_model_vector(out)
    outside = [f for f in range(faulty.num_frames) if not a <= f < b]
    assert torch.allclose(x_in[outside], x_out[outside], atol=1e-6)


def test_a_round_that_steps_into_nan_is_undone():
    """The strong-Wolfe line search can interpolate a NaN step; the round is taken back, the
    curvature history dropped, and the motion stays finite."""
    from elgar_phys.physics.refine import RefineConfig, _optimizer, _solve

    def objective(x, tg, refresh=False):
        return {"total": (x ** 2).sum()}

    x = torch.ones(4, 3, requires_grad=True)
    opt = _optimizer(x, RefineConfig())
    step = opt.step

    def poisoned(closure):
        step(closure)
        with torch.no_grad():
            x[0, 0] = float("nan")

    opt.step = poisoned
    start = x.detach().clone()
    terms = _solve(objective, x, None, opt, 5, RefineConfig())
    assert torch.equal(x.detach(), start)
    assert torch.isfinite(terms["total"])
    assert not opt.state
