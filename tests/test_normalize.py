"""normalize: a capture of the project's own body comes back as that body's motion; the
string-relative transfer keeps stops; bad input is a one-line usage error."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch

from elgar_phys.audio.targets import targets_for_motion
from elgar_phys.capture.normalize import (
    NormalizeConfig,
    hand_correspondence,
    load_capture,
    normalize_capture,
    string_relative_transfer,
)
from elgar_phys.check import metrics
from elgar_phys.check.measure import position_metrics
from elgar_phys.cli import main
from elgar_phys.core.pitch import cents
from elgar_phys.errors import UsageError
from elgar_phys.geometry import distance, skeleton
from elgar_phys.geometry.cello import default_cello
from elgar_phys.motion.file import demo_motion_path, load_motion
from elgar_phys.motion.positions import motion_positions

GEOM = default_cello()
COCO_BODY = {"left_shoulder": 5, "right_shoulder": 6, "left_elbow": 7, "right_elbow": 8,
             "left_wrist": 9, "right_wrist": 10, "left_knee": 13, "right_knee": 14,
             "left_ankle": 15, "right_ankle": 16}


def _rotation(seed: int) -> np.ndarray:
    q, _ = np.linalg.qr(np.random.default_rng(seed).normal(size=(3, 3)))
    return q * np.sign(np.linalg.det(q))


def synthetic_capture(motion, seed: int = 0) -> np.ndarray:
    """SPD-layout keypoints (mm) of a motion's own FK, cello and bow, in a rotated frame."""
    pos, fk = motion_positions(motion)
    pts = torch.cat([fk.joints, fk.fingertips], -2).numpy()
    T = motion.num_frames
    kp = np.full((T, 155, 3), np.nan)
    for name, k in COCO_BODY.items():
        kp[:, k] = pts[:, skeleton.JOINT_INDEX[name]]
    kp[:, [3, 4]] = pts[:, [skeleton.JOINT_INDEX["head"]] * 2]
    for side in ("left", "right"):
        for point, k in hand_correspondence(side):
            kp[:, k] = pts[:, point]
    kp[:, 133:140] = GEOM.keypoints[:7]
    kp[:, 140], kp[:, 141] = pos.frog, pos.tip
    kp[:, 142:150] = np.stack([GEOM.nut, GEOM.bridge], 1).reshape(8, 3)
    R, t = _rotation(seed), np.array([0.3, -1.2, 2.0])
    return (kp @ R.T + t) * 1000.0


@pytest.fixture(scope="module")
def demo():
    return load_motion(demo_motion_path())


@pytest.fixture(scope="module")
def recovered(demo):
    torch.set_num_threads(1)
    cfg = NormalizeConfig(stage1_iterations=150, stage2_iterations=200, collisions=False)
    return normalize_capture(synthetic_capture(demo), cfg)


def test_own_body_capture_recovers_fingertips_and_pitch(demo, recovered):
    got, _ = motion_positions(recovered.motion)
    want, _ = motion_positions(demo)
    err = np.linalg.norm(got.left_fingertips - want.left_fingertips, axis=-1) * 1e3
    assert np.median(err) < 0.5 and err.max() < 2.0
    targets = targets_for_motion(demo)
    ours, _ = position_metrics(got, targets)
    theirs, _ = position_metrics(want, targets)
    assert ours["implied_pitch_accuracy"] >= theirs["implied_pitch_accuracy"] - 0.03
    assert abs(ours["fcd_mm"] - theirs["fcd_mm"]) < 1.5
    assert recovered.residual_mm["left fingertips"] < 0.5


def test_own_body_capture_recovers_the_bow(demo, recovered):
    cos = np.sum(recovered.motion.bow_dir * demo.bow_dir, axis=-1)
    assert np.degrees(np.arccos(np.clip(cos, -1, 1))).max() < 1.0
    got, _ = motion_positions(recovered.motion)
    want, _ = motion_positions(demo)
    assert np.linalg.norm(got.frog - want.frog, axis=-1).max() < 0.002


def test_motion_keeps_the_configured_body(recovered):
    body = skeleton.BodyConfig()
    m = recovered.motion
    assert np.allclose(m.trans, body.trans) and np.allclose(m.poses[:, :3], body.root_orient)
    assert np.allclose(m.betas, body.betas)


def test_string_relative_transfer_keeps_fraction_and_offset():
    rng = np.random.default_rng(1)
    captured = np.stack([GEOM.nut, GEOM.bridge], 1).copy()  # (4, 2, 3)
    captured[:, 1] += np.array([0.0, 0.0, -0.006])  # a flatter, lower bridge
    captured[:, 0] += np.array([0.002, 0.0, 0.0])
    s, u = 2, 0.62
    on_captured = captured[s, 1] + u * (captured[s, 0] - captured[s, 1])
    offset = -0.004 * GEOM.axis_front
    point = (on_captured + offset)[None, None]
    out = string_relative_transfer(point, captured[None], GEOM)[0, 0]
    want = GEOM.stop_point(s, u) + offset
    assert np.linalg.norm(out - want) < 2e-4
    pitch = GEOM.implied_pitch(s, out)
    assert abs(cents(pitch, GEOM.open_pitch_hz[s] / u)) < 3.0
    # Identical strings: nothing moves.
    same = np.stack([GEOM.nut, GEOM.bridge], 1)[None]
    pts = rng.normal(scale=0.05, size=(1, 7, 3)) + GEOM.string_origin
    assert np.allclose(string_relative_transfer(pts, same, GEOM), pts, atol=1e-12)


def test_bad_captures_are_usage_errors(tmp_path, demo):
    good = synthetic_capture(demo.slice(0, 3))
    cases = {"shape.npy": good[:, :150], "nan.npy": np.full_like(good, np.nan),
             "metres.npy": good / 1000.0}
    for name, arr in cases.items():
        np.save(tmp_path / name, arr)
        with pytest.raises(UsageError):
            load_capture(tmp_path / name)
    (tmp_path / "text.npz").write_text("not an array")
    (tmp_path / "text.npy").write_text("not an array")
    for name in ("text.npz", "text.npy", "missing.npy"):
        with pytest.raises(UsageError):
            load_capture(tmp_path / name)


def test_cli_normalize_writes_a_motion_and_rejects_bad_input(tmp_path, demo, capsys):
    cap = tmp_path / "cap.npy"
    np.save(cap, synthetic_capture(demo.slice(0, 8)))
    out = tmp_path / "m.npz"
    assert main(["normalize", str(cap), "-o", str(out), "--iterations", "20", "20"]) == 0
    m = load_motion(out)
    assert m.num_frames == 8 and m.bow_dir is not None
    # With a recording (a 220 Hz tone, the open A), its f0 and hash go into the motion.
    import soundfile

    sr = 16000
    tone = 0.3 * np.sin(2 * np.pi * 220.0 * np.arange(sr) / sr)
    soundfile.write(tmp_path / "a.wav", tone, sr)
    assert main(["normalize", str(cap), "--audio", str(tmp_path / "a.wav"), "-o", str(out),
                 "--iterations", "5", "5"]) == 0
    m = load_motion(out)
    assert m.audio_sha256 is not None and len(m.f0) == 8
    assert abs(cents(np.median(m.f0[m.f0 > 0]), 220.0)) < 20
    capsys.readouterr()
    np.save(tmp_path / "bad.npy", np.zeros((4, 155, 2)))
    assert main(["normalize", str(tmp_path / "bad.npy"), "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "shape" in err[0]


def test_real_capture_keeps_its_stops(spd_dir):
    """On the shared capture the normalised left fingertips imply the same notes as the
    capture's own (string-relative) fingertips."""
    from elgar_phys.capture.normalize import capture_targets

    kp = np.load(spd_dir / "cello01_kp3d_mm.npy", allow_pickle=False)[200:260]
    cfg = replace(NormalizeConfig(), stage1_iterations=150, stage2_iterations=200)
    torch.set_num_threads(1)
    result = normalize_capture(kp, cfg)
    tips = motion_positions(result.motion)[0].left_fingertips
    raw = capture_targets(kp).keypoints[:, 91:112][:, [4, 8, 12, 16, 20]]
    args = (GEOM.nut, GEOM.bridge, GEOM.open_pitch_hz)
    ours, _ = metrics.implied_pitch(tips, *args)
    theirs, _ = metrics.implied_pitch(raw, *args)
    same = (np.isnan(ours) & np.isnan(theirs)) | (np.abs(cents(ours, theirs)) <= 50)
    assert same.mean() >= 0.9
    assert result.residual_mm["left fingertips"] < 2.0


def _hand_depth_mm(motion) -> float:
    """Deepest reach (mm) of the left-hand capsules into the cello, by exact SDF queries."""
    from elgar_phys.physics.ik import BodySamples, cello_sdf

    _, fk = motion_positions(motion)
    samples = BodySamples.of(skeleton.rest_joints(motion.betas),
                             lambda n, g: g == "hand" and n.startswith("left"))
    pts = samples.world(fk).numpy().reshape(-1, 3)
    sdf = np.asarray(cello_sdf(GEOM, 0.1).signed_distance(pts).sdf).reshape(motion.num_frames, -1)
    return float(np.max(samples.radius - sdf)) * 1e3


def test_collisions_keep_a_sunken_hand_out_of_the_neck(demo):
    """Left-hand keypoints captured 15 mm deep into the fingerboard: the fit stays out."""
    kp = synthetic_capture(demo.slice(10, 16), seed=3)
    R = _rotation(3)
    shift = 15.0 * (R @ GEOM.axis_front)  # toward the board, in the capture's frame (mm)
    kp[:, 91:112] += shift
    cfg = NormalizeConfig(stage1_iterations=60, stage2_iterations=120)
    torch.set_num_threads(1)
    free = normalize_capture(kp, replace(cfg, collisions=False)).motion
    held = normalize_capture(kp, cfg).motion
    assert _hand_depth_mm(free) > 10.0
    # The pull of the sunken keypoints balances the collision cost at 3.0 ± 0.06 mm (pads may
    # sink 1.5 mm by design; 120-240 iterations, either order of FK's float sums).
    assert _hand_depth_mm(held) < 3.5


def test_bow_aims_through_the_captured_crossing_or_at_the_tip():
    from elgar_phys.capture.normalize import _bow_direction
    from elgar_phys.geometry.bow import BowGeometry

    cfg, bow = NormalizeConfig(), BowGeometry()
    s = 2
    crossing = GEOM.bridge[s] + 0.05 * GEOM.string_direction[s]
    across = np.cross(GEOM.string_direction[s], GEOM.axis_front)
    cap_frog = crossing - 0.35 * across - 0.008 * GEOM.axis_front  # stick marker above the hair
    cap_tip = cap_frog + 0.67 * across
    frog = cap_frog + np.array([0.0, 0.0, -0.02])  # the fitted hand's frog, 2 cm lower
    on = _bow_direction(frog[None], cap_frog[None], cap_tip[None], GEOM, bow, cfg)[0]
    hair = (frog, frog + bow.length * on)
    d = distance.segment_segment_distance(*hair, GEOM.nut[s], GEOM.bridge[s])
    # on the string, not through it nor 8 mm above it like the stick marker
    assert d == pytest.approx(GEOM.string_radius[s] + bow.hair_thickness / 2, abs=5e-4)
    lift = 0.06 * GEOM.axis_front  # the captured bow 6 cm off the strings: aim at its tip
    off = _bow_direction(frog[None] - lift, (cap_frog - lift)[None], (cap_tip - lift)[None],
                         GEOM, bow, cfg)[0]
    want = cap_tip - frog
    assert np.allclose(off, want / np.linalg.norm(want), atol=1e-9)
