"""`check` finds planted faults: the right pair class, frame range and depth; a clean motion
passes. The clean motion is the built-in demo, the IK performer's D-major scale
(`scripts/make_demo_motion.py`); each fault is planted in the motion itself and its depth
measured independently with trimesh."""

from __future__ import annotations

import numpy as np
import pytest
import torch
import trimesh
from planted_faults import copy_motion, plant_bow_on_the_g_string, pose_motion

from elgar_phys.audio.targets import targets_for_motion, targets_from_f0
from elgar_phys.check.measure import check_motion
from elgar_phys.geometry import skeleton
from elgar_phys.geometry.cello import default_cello
from elgar_phys.geometry.cello_mesh import cello_meshes
from elgar_phys.geometry.rotations import axis_angle_to_matrix, matrix_to_axis_angle
from elgar_phys.motion.file import Motion
from elgar_phys.scene.queries import CAPSULE_SAMPLES, NECK_PARTS

D, A = 2, 3
GEOM = default_cello()
MESHES = cello_meshes(GEOM)
NECK = trimesh.util.concatenate([MESHES[k] for k in NECK_PARTS])
ALL = trimesh.util.concatenate(list(MESHES.values()))


@pytest.fixture(scope="module")
def clean() -> Motion:
    from elgar_phys.motion.file import demo_motion_path, load_motion

    return load_motion(demo_motion_path())


def _trimesh_capsule_depth(mesh, a, b, r) -> float:
    """Independent depth of one capsule: r − min SDF over its axis sampled every 2 mm at
    most (trimesh), the true depth within a fraction of a millimetre."""
    n = max(CAPSULE_SAMPLES, int(np.ceil(np.linalg.norm(b - a) / 0.002)) + 1)
    pts = a + np.linspace(0, 1, n)[:, None] * (b - a)
    return float(r + trimesh.proximity.signed_distance(mesh, pts).max())


def _class(report, name):
    return report.classes[name]


def test_clean_motion_passes(clean):
    report = check_motion(clean, targets_for_motion(clean))
    assert report.passed, report.failures


def test_threads_do_not_change_the_report(clean):
    """Split queries and the replay beside them give the very report of one thread."""
    from elgar_phys.check.measure import CheckConfig

    # sinks: feet, chair, legs in the cello
    m = copy_motion(clean, trans=clean.trans - [0.0, 0.0, 0.05])
    targets = targets_for_motion(m)
    one = check_motion(m, targets, config=CheckConfig(threads=1)).to_json()
    three = check_motion(m, targets, config=CheckConfig(threads=3)).to_json()
    assert one == three
    assert one["classes"]["feet-floor"]["max_mm"] > 10.0


def test_blocks_do_not_change_the_report(clean):
    """A long recording is checked block by block; the blocks' seams leave no trace."""
    from elgar_phys.check.measure import CheckConfig

    m = copy_motion(clean, trans=clean.trans - [0.0, 0.0, 0.05])
    targets = targets_for_motion(m)
    assert m.num_frames > 2 * 10
    whole = check_motion(m, targets, reference=clean,
                         config=CheckConfig(chunk_frames=m.num_frames)).to_json()
    blocks = check_motion(m, targets, reference=clean,
                          config=CheckConfig(chunk_frames=10)).to_json()
    assert blocks == whole
    assert whole["summary"]["bcs"] is not None


def test_finger_pushed_into_the_fingerboard(clean):
    frames = range(5, 8)  # the index finger stops the D string here
    target_depth = 0.005
    body, fk, layout, posed = pose_motion(clean)
    cap = layout.capsule_names.index("left_index3")
    joints = [skeleton.finger_joint("left", "index", k) for k in (1, 2, 3)]
    poses = clean.poses.copy()
    from elgar_phys.scene.queries import cello_sdfs

    neck = cello_sdfs(GEOM)["neck"]
    r = layout.capsule_radius[cap]
    for f in frames:
        aa = torch.as_tensor(poses[f].reshape(55, 3)).clone()
        tip = posed.capsule_b[f, cap].numpy()
        for _ in range(3):  # aim the fingertip's cap centre so the cap is 5 mm deep
            res = neck.signed_distance(tip[None])
            target = res.closest[0] + res.normal[0] * (r - target_depth)
            delta = torch.zeros(3, 3, dtype=torch.float64, requires_grad=True)
            opt = torch.optim.Adam([delta], lr=0.02)
            for _step in range(150):
                a2 = aa.clone()
                a2[joints] = aa[joints] + delta
                out = body(axis_angle_to_matrix(a2)[None], torch.as_tensor(clean.trans[f:f + 1]))
                R, p = out.rotations[0, joints[2]], out.joints[0, joints[2]]
                end = p + R @ torch.as_tensor(layout.capsule_end[cap])
                loss = ((end - torch.as_tensor(target)) ** 2).sum()
                opt.zero_grad()
                loss.backward()
                opt.step()
            aa[joints] = (aa[joints] + delta).detach()
            tip = end.detach().numpy()
        poses[f] = aa.reshape(-1).numpy()
    faulty = copy_motion(clean, poses=poses)
    _, _, _, fposed = pose_motion(faulty)
    ref = [_trimesh_capsule_depth(NECK, fposed.capsule_a[f, cap].numpy(),
                                  fposed.capsule_b[f, cap].numpy(), r) for f in frames]
    np.testing.assert_allclose(ref, target_depth, atol=0.5e-3)  # planted as intended

    report = check_motion(faulty, targets_for_motion(faulty))
    s = _class(report, "hand-fingerboard")
    assert s["ranges"] == [(frames.start, frames.stop)]
    assert abs(s["max_mm"] - 1e3 * max(ref)) <= 0.5
    assert s["worst_part"] == "left_index3"
    assert not report.passed


def test_bow_through_the_cello_body(clean):
    frames = range(12, 16)
    target_depth = 0.010
    _, fk, layout, _ = pose_motion(clean)
    bow_dir = clean.bow_dir.copy()
    segs = [(layout.bow_start[i], layout.bow_end[i], layout.bow_radius[i])
            for i in range(len(layout.bow_names))]
    from elgar_phys.geometry.bow import bow_frame

    def depth(d, frog) -> float:
        R = bow_frame(d, GEOM.bow_stick_side)
        return max(_trimesh_capsule_depth(ALL, frog + R @ s0, frog + R @ s1, r)
                   for s0, s1, r in segs)

    for f in frames:
        frog = fk.frog[f].numpy()
        d0 = bow_dir[f]
        axis = np.cross(d0, GEOM.axis_front)  # tilt the tip toward the body (+front)
        axis /= np.linalg.norm(axis)

        def tilted(angle, d0=d0, axis=axis):
            rot = axis_angle_to_matrix(torch.as_tensor(axis * angle)).numpy()
            return rot @ d0

        lo, hi = 0.0, 0.5
        if depth(tilted(hi), frog) < target_depth:
            hi = -0.5
        for _ in range(30):  # bisection on the tilt angle
            mid = 0.5 * (lo + hi)
            if depth(tilted(mid), frog) < target_depth:
                lo = mid
            else:
                hi = mid
        bow_dir[f] = tilted(0.5 * (lo + hi))
    faulty = copy_motion(clean, bow_dir=bow_dir)
    report = check_motion(faulty, targets_for_motion(faulty))
    s = _class(report, "bow-cello")
    assert s["ranges"] == [(frames.start, frames.stop)]
    assert abs(s["max_mm"] - 10.0) <= 0.5
    assert not report.passed


def test_foot_under_the_floor(clean):
    frames = range(20, 26)
    target_depth = 0.008
    body, _, layout, _ = pose_motion(clean)
    cap = layout.capsule_names.index("left_foot")
    ankle = skeleton.JOINT_INDEX["left_ankle"]
    r = layout.capsule_radius[cap]
    poses = clean.poses.copy()
    rest = clean.poses[frames.start].reshape(55, 3)

    def low(angle) -> float:
        aa = rest.copy()
        extra = axis_angle_to_matrix(torch.tensor([angle, 0.0, 0.0], dtype=torch.float64))
        base = axis_angle_to_matrix(torch.as_tensor(aa[ankle]))
        aa[ankle] = matrix_to_axis_angle(base @ extra).numpy()
        out = body(torch.as_tensor(aa)[None], torch.as_tensor(clean.trans[:1]))
        R, p = out.rotations[0, ankle].numpy(), out.joints[0, ankle].numpy()
        a = p + R @ layout.capsule_start[cap]
        b = p + R @ layout.capsule_end[cap]
        return min(a[2], b[2]) - r, aa

    lo, hi = 0.0, 0.8  # plantar flexion dips the toes
    if low(hi)[0] > -target_depth:
        hi = -0.8
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        if low(mid)[0] > -target_depth:
            lo = mid
        else:
            hi = mid
    z, aa = low(0.5 * (lo + hi))
    assert abs(z + target_depth) < 1e-5
    for f in frames:
        poses[f] = aa.reshape(-1)
    faulty = copy_motion(clean, poses=poses)
    report = check_motion(faulty, targets_for_motion(faulty))
    s = _class(report, "feet-floor")
    assert s["ranges"] == [(frames.start, frames.stop)]
    assert abs(s["max_mm"] - 8.0) <= 0.5 and s["worst_part"] == "left_foot"
    assert not report.passed


def test_bow_on_the_wrong_string(clean):
    frames = range(4, 12)  # D-string notes: put the bow on the G string instead
    faulty = plant_bow_on_the_g_string(clean, frames)
    report = check_motion(faulty, targets_for_motion(faulty))
    assert report.events["string_mismatch"] == [(frames.start, frames.stop)]
    # From the unmoved frog, a hair line through the G string runs on across the arch to the
    # A string, which it passes closest: the check names A, the wrong string either way.
    bowed = np.asarray(report.series["bow_string"])
    assert np.all(bowed[frames.start:frames.stop] != D)
    assert np.all(bowed[:frames.start] == np.asarray(clean.contact_string)[:frames.start])
    assert report.summary["string_agreement"] < 0.85
    assert not report.passed


def test_finger_a_semitone_off(clean):
    frames = range(20, 24)  # A string, index finger, B: the audio says C instead
    targets = targets_for_motion(clean)
    f0 = targets.f0_hz.copy()
    f0[frames.start:frames.stop] *= 2.0 ** (1.0 / 12.0)
    report = check_motion(clean, targets_from_f0(f0))
    assert report.events["pitch_error"] == [(frames.start, frames.stop)]
    clean_report = check_motion(clean, targets)
    drop = clean_report.summary["implied_pitch_accuracy"] - report.summary[
        "implied_pitch_accuracy"]
    assert drop == pytest.approx(len(frames) / targets.voiced.sum(), abs=1e-9)


def test_a_stop_kept_in_a_rest_is_not_a_finger_on_another_string(clean):
    """The bow off the strings and no audio: the fingers still stopping a string press their
    own string, as in the played frames; only the other strings count."""
    played = check_motion(clean, targets_for_motion(clean))
    up = np.broadcast_to(GEOM.axis_front + 2 * GEOM.axis_up, clean.bow_dir.shape)
    rest = copy_motion(clean, bow_dir=np.array(up), f0=None, contact_string=None,
                       contact_fraction=None)
    report = check_motion(rest, None)
    assert np.all(report.series["bow_string"] < 0)
    stopped = report.series["stop_string"] >= 0
    assert stopped.mean() > 0.5
    depth = report.series["depth_mm/fingers-other_strings"]
    want = played.series["depth_mm/fingers-other_strings"]
    same = stopped & (played.series["bow_string"] == report.series["stop_string"])
    assert same.sum() > 0.5 * stopped.sum()
    np.testing.assert_allclose(depth[same], want[same], atol=1e-6)
