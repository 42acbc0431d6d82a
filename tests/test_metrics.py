"""Metrics against hand-built cases with known answers."""

from __future__ import annotations

import numpy as np
import pytest

from elgar_phys.check import metrics as m
from elgar_phys.core import pitch
from elgar_phys.geometry import distance

# A toy fingerboard: four parallel strings along z, 15 mm apart in x, lying in the plane y = 0.
STRING_X = np.array([-0.0225, -0.0075, 0.0075, 0.0225])
NUT = np.stack([STRING_X, np.zeros(4), np.full(4, 1.0)], axis=1)
BRIDGE = np.stack([STRING_X, np.zeros(4), np.full(4, 0.3)], axis=1)
OPEN_HZ = np.array([65.41, 98.0, 146.83, 220.0])
SEMITONE = 2.0 ** (-1.0 / 12.0)


def stop_point(string: int, fraction: float, offset_y: float = 0.0) -> np.ndarray:
    """Point at the given stop fraction of a string, lifted offset_y off the string plane."""
    p = BRIDGE[string] + fraction * (NUT[string] - BRIDGE[string])
    return p + np.array([0.0, offset_y, 0.0])


def frog_at_distance(d: np.ndarray, bridge_a: np.ndarray) -> np.ndarray:
    """Frog positions (T, 3) at distances d from bridge_a along a fixed direction."""
    u = np.array([1.0, 2.0, -0.5]) / np.linalg.norm([1.0, 2.0, -0.5])
    return bridge_a + d[:, None] * u


def sinusoid_changes(shift: int, T: int = 100, period: int = 20) -> m.BowChanges:
    t = np.arange(T)
    d = 0.35 + 0.1 * np.sin(2 * np.pi * (t - shift) / period)
    return m.bow_changes(frog_at_distance(d, BRIDGE[3]), BRIDGE[3])


# ------------------------------------------------------------------------------ geometry

def test_point_segment_distance_known_and_degenerate():
    a, b = np.zeros(3), np.array([1.0, 0.0, 0.0])
    p = np.array([[0.5, 0.3, 0.4], [-1.0, 0.0, 0.0], [2.0, 0.0, 1.0]])
    np.testing.assert_allclose(distance.point_segment_distance(p, a, b), [0.5, 1.0, np.sqrt(2.0)])
    np.testing.assert_allclose(distance.point_segment_distance(p[0], a, a), np.linalg.norm(p[0]))


def test_segment_segment_distance_special_cases():
    x0, x1 = np.array([-1.0, 0.0, 0.0]), np.array([1.0, 0.0, 0.0])
    # Crossing 3 mm apart.
    d = distance.segment_segment_distance(x0, x1, np.array([0.2, -1.0, 0.003]),
                                   np.array([0.2, 1.0, 0.003]))
    assert d == pytest.approx(0.003)
    # Parallel and overlapping, parallel and collinear with a gap.
    off = np.array([0.0, 0.0, 0.02])
    d = distance.segment_segment_distance(x0, x1, x0 + off + 0.5, x1 + off)
    assert d == pytest.approx(0.02)
    assert distance.segment_segment_distance(x0, x1, x1 + [0.5, 0, 0], x1 + [2.0, 0, 0]) == \
        pytest.approx(0.5)
    # Closest points beyond an end: T shape whose stem stops short of the bar.
    assert distance.segment_segment_distance(x0, x1, np.array([0.0, 0.1, 0.0]),
                                      np.array([0.0, 1.0, 0.0])) == pytest.approx(0.1)
    # Point against segment, point against point.
    p = np.array([0.3, 0.4, 0.0])
    assert distance.segment_segment_distance(p, p, x0, x1) == pytest.approx(0.4)
    assert distance.segment_segment_distance(x0, x1, p, p) == pytest.approx(0.4)
    assert distance.segment_segment_distance(p, p, x1, x1) == pytest.approx(np.linalg.norm(p - x1))


def test_segment_segment_distance_matches_brute_force():
    rng = np.random.default_rng(0)
    pts = rng.normal(size=(120, 4, 3))
    pts[:20, 1] = pts[:20, 0] + 1e-9  # nearly degenerate first segments
    pts[20:40, 3] = pts[20:40, 2] + 2.0 * (pts[20:40, 1] - pts[20:40, 0])  # parallel pairs
    exact = distance.segment_segment_distance(pts[:, 0], pts[:, 1], pts[:, 2], pts[:, 3])
    s = np.linspace(0.0, 1.0, 161)
    a = pts[:, None, 0] + s[None, :, None] * (pts[:, None, 1] - pts[:, None, 0])
    b = pts[:, None, 2] + s[None, :, None] * (pts[:, None, 3] - pts[:, None, 2])
    brute = np.linalg.norm(a[:, :, None] - b[:, None, :], axis=-1).min(axis=(1, 2))
    assert np.all(exact <= brute + 1e-8)  # 1e-8: the near-degenerate segments' length
    np.testing.assert_allclose(exact, brute, atol=1e-2)


# ------------------------------------------------------------------------------ FCD, BSD

def test_fcd_nearest_fingertip_to_nearest_candidate():
    T = 3
    cand = np.stack([stop_point(s, 0.8) for s in range(4)])[None].repeat(T, axis=0)
    mask = np.array([[False, True, True, False], [False, False, False, False], [True] * 4])
    tips = np.zeros((T, 2, 3))
    tips[:, 0] = stop_point(2, 0.8, offset_y=0.005)  # 5 mm from the D candidate
    tips[:, 1] = stop_point(1, 0.8, offset_y=0.020)  # 20 mm from the G candidate
    res = m.fcd(tips, cand, mask)
    np.testing.assert_allclose(res.per_frame_mm, [5.0, np.nan, 5.0], atol=1e-9)
    assert res.mean_mm == pytest.approx(5.0)
    np.testing.assert_array_equal(res.chosen_string, [2, -1, 2])
    np.testing.assert_allclose(res.chosen_point[0], cand[0, 2])
    assert np.isnan(res.chosen_point[1]).all()


def test_fcd_without_candidates_is_nan():
    res = m.fcd(np.zeros((2, 5, 3)), np.zeros((2, 4, 3)), np.zeros((2, 4), bool))
    assert np.isnan(res.mean_mm)
    np.testing.assert_array_equal(res.chosen_string, [-1, -1])
    lost = m.fcd(np.full((2, 5, 3), np.nan), np.zeros((2, 4, 3)), np.ones((2, 4), bool))
    assert np.isnan(lost.per_frame_mm).all() and np.isnan(lost.mean_mm)


def test_bsd_bow_crossing_string_at_3mm():
    # Bow across the strings (along x) at z = 0.35, 3 mm above the string plane.
    frog = np.array([[-0.3, 0.003, 0.35], [-0.3, 0.003, 0.35]])
    tip = np.array([[0.4, 0.003, 0.35], [0.4, 0.003, 0.35]])
    res = m.bsd(frog, tip, NUT, BRIDGE, np.array([3, -1]))
    assert res.per_frame_mm[0] == pytest.approx(3.0)
    assert np.isnan(res.per_frame_mm[1])
    assert res.mean_mm == pytest.approx(3.0)


def test_bsd_bow_beside_string_measures_to_segment_end():
    # Bow below the bridge end of the string: distance to the bridge point, not the line.
    frog, tip = np.array([[-0.3, 0.0, 0.2]]), np.array([[0.4, 0.0, 0.2]])
    assert m.bsd(frog, tip, NUT, BRIDGE, np.array([0])).mean_mm == pytest.approx(100.0)


# ------------------------------------------------------------------------------ BF1, BCS

def test_bow_changes_of_sinusoid_exact():
    ch = sinusoid_changes(shift=0)
    # d peaks at 5, 25, ... (turns toward the bridge: −1), troughs at 15, 35, ... (+1).
    np.testing.assert_array_equal(ch.indices, np.arange(5, 100, 10))
    np.testing.assert_array_equal(ch.directions, np.tile([-1, 1], 5))


def test_bow_changes_plateau_and_rest():
    d = np.array([0.30, 0.31, 0.32, 0.32, 0.32, 0.31, 0.30, 0.30, 0.31])
    ch = m.bow_changes(frog_at_distance(d, BRIDGE[3]), BRIDGE[3])
    np.testing.assert_array_equal(ch.indices, [4, 7])
    np.testing.assert_array_equal(ch.directions, [-1, 1])
    rest = m.bow_changes(frog_at_distance(np.full(10, 0.3), BRIDGE[3]), BRIDGE[3])
    assert rest.indices.size == 0


def test_bow_changes_smoothing_removes_jitter():
    t = np.arange(100)
    d = 0.35 + 0.1 * np.sin(2 * np.pi * t / 40) + 0.01 * (-1.0) ** t
    frog = frog_at_distance(d, BRIDGE[3])
    assert len(m.bow_changes(frog, BRIDGE[3]).indices) > 20
    smooth = m.bow_changes(frog, BRIDGE[3], smooth=4)
    np.testing.assert_array_equal(smooth.directions, [-1, 1, -1, 1, -1])
    assert np.all(np.abs(smooth.indices - [10, 30, 50, 70, 90]) <= 1)


def test_bf1_shift_tolerance():
    ref = sinusoid_changes(0)
    assert m.bf1(ref, ref) == (1.0, 1.0, 1.0, 10)
    assert m.bf1(sinusoid_changes(2), ref).f1 == pytest.approx(1.0)
    assert m.bf1(sinusoid_changes(-3), ref).f1 == pytest.approx(1.0)
    assert m.bf1(sinusoid_changes(5), ref).f1 == 0.0


def test_bf1_direction_and_one_to_one():
    ref = (np.array([10]), np.array([1]))
    assert m.bf1((np.array([10]), np.array([-1])), ref).tp == 0
    two = m.bf1((np.array([9, 11]), np.array([1, 1])), ref)
    assert (two.tp, two.precision, two.recall) == (1, 0.5, 1.0)
    # Greedy by distance: the close pair 12↔13 is kept, 10 then pairs with nothing.
    res = m.bf1((np.array([10, 12]), np.array([1, 1])), (np.array([13, 16]), np.array([1, 1])))
    assert res.tp == 1
    assert m.bf1((np.zeros(0, int), np.zeros(0, int)), (np.zeros(0, int), np.zeros(0, int))).f1 \
        == 1.0
    assert m.bf1((np.zeros(0, int), np.zeros(0, int)), ref).f1 == 0.0


def test_bf1_pooled_sums_counts():
    ref, far = sinusoid_changes(0), sinusoid_changes(5)
    assert (len(ref.indices), len(far.indices)) == (10, 9)
    empty = (np.zeros(0, int), np.zeros(0, int))
    res = m.bf1_pooled([(ref, ref), (empty, ref), (far, ref)])
    # TP 10, FP 9 (the shifted clip), FN 20.
    precision, recall = 10 / 19, 10 / 30
    assert res.tp == 10
    assert res.precision == pytest.approx(precision)
    assert res.recall == pytest.approx(recall)
    assert res.f1 == pytest.approx(2 * precision * recall / (precision + recall))


def test_bcs_self_negation_and_zero():
    L = 0.75
    d = 0.375 + 0.2 * np.sin(np.linspace(0, 6, 90))
    frog = frog_at_distance(d, BRIDGE[3])
    assert m.bcs(frog, frog, BRIDGE[3], L) == pytest.approx(1.0)
    mirrored = frog_at_distance(L - d, BRIDGE[3])  # r(t) → −r(t)
    assert m.bcs(mirrored, frog, BRIDGE[3], L) == pytest.approx(-1.0)
    middle = frog_at_distance(np.full(90, L / 2), BRIDGE[3])
    assert m.bcs(middle, frog, BRIDGE[3], L) == 0.0
    np.testing.assert_allclose(m.bow_relative_position(frog, BRIDGE[3], L), d - L / 2,
                               atol=1e-12)


# ------------------------------------------------------------------------------ physics

def test_penetration_stats_ranges_exact():
    depth = np.zeros(12)
    depth[2:5] = [0.001, 0.003, 0.002]
    depth[9] = 0.004
    depth[11] = 0.0005
    st = m.penetration_stats(depth)
    assert st["ranges"] == [(2, 5), (9, 10), (11, 12)]
    np.testing.assert_array_equal(st["frames"], [2, 3, 4, 9, 11])
    assert st["max_mm"] == pytest.approx(4.0)
    assert st["mean_mm"] == pytest.approx((1 + 3 + 2 + 4 + 0.5) / 5)
    assert st["frame_ratio"] == pytest.approx(5 / 12)
    high = m.penetration_stats(depth, threshold_m=0.0015)
    assert high["ranges"] == [(3, 5), (9, 10)]


def test_penetration_stats_per_point_and_none():
    depth = np.array([[-0.01, 0.002], [0.001, np.nan], [np.nan, np.nan]])
    st = m.penetration_stats(depth)
    assert st["ranges"] == [(0, 2)]
    assert st["mean_mm"] == pytest.approx(1.5)
    clean = m.penetration_stats(-np.ones(5))
    assert (clean["max_mm"], clean["mean_mm"], clean["frame_ratio"], clean["ranges"]) == \
        (0.0, 0.0, 0.0, [])


def test_contact_ratio():
    d = np.array([0.001, 0.004, 0.010, 0.002, 0.5])
    active = np.array([True, True, True, True, False])
    assert m.contact_ratio(d, active, 0.004) == pytest.approx(0.75)
    assert np.isnan(m.contact_ratio(d, np.zeros(5, bool), 0.004))


def test_foot_skate_and_float():
    T = 31
    t = np.arange(T) / 30.0
    feet = np.zeros((T, 2, 3))
    feet[:, 0] = np.stack([0.1 * t, np.zeros(T), np.full(T, 0.02)], axis=1)  # sliding
    feet[:, 1] = np.stack([np.zeros(T), 2.0 * t, np.full(T, 0.3)], axis=1)  # lifted, ignored
    assert m.foot_skate(feet, fps=30) == pytest.approx(0.1)
    assert m.foot_float(feet) == pytest.approx(20.0)
    feet[:, :, 2] = np.array([-0.01, 0.5])
    assert m.foot_float(feet) == 0.0
    assert np.isnan(m.foot_skate(feet + [0, 0, 1.0], fps=30))


def test_jerk_of_cubic():
    fps, c = 30, np.array([0.5, -2.0, 1.0])
    t = np.arange(40) / fps
    pos = (t[:, None] ** 3 * c + 0.3 * t[:, None] ** 2)[:, None, :]
    assert m.jerk(pos, fps) == pytest.approx(6.0 * np.linalg.norm(c), rel=1e-6)
    assert m.jerk(np.zeros((10, 3, 3)), fps) == 0.0
    assert np.isnan(m.jerk(pos[:3], fps))


# ------------------------------------------------------------------------------ pitch

def test_cents():
    np.testing.assert_allclose(pitch.cents(np.array([440.0, 233.08]), np.array([220.0, 220.0])),
                               [1200.0, 1200 * np.log2(233.08 / 220)])
    assert np.isnan(pitch.cents(np.nan, 220.0))
    assert np.isnan(pitch.cents(0.0, 220.0))


def test_implied_pitch_semitone_on_a_string():
    tips = np.full((1, 5, 3), 5.0)  # far away
    tips[0, 1] = stop_point(3, SEMITONE, offset_y=0.003)
    pitch, string = m.implied_pitch(tips, NUT, BRIDGE, OPEN_HZ)
    assert string[0] == 3
    assert pitch[0] == pytest.approx(233.08, abs=0.01)


def test_implied_pitch_lower_finger_does_not_change_pitch():
    tips = np.full((1, 5, 3), 5.0)
    tips[0, 0] = stop_point(3, 0.95, offset_y=0.001)  # lower finger, nearer the nut and string
    tips[0, 2] = stop_point(3, SEMITONE, offset_y=0.004)
    pitch, string = m.implied_pitch(tips, NUT, BRIDGE, OPEN_HZ)
    assert string[0] == 3
    assert pitch[0] == pytest.approx(220.0 / SEMITONE)


def test_implied_pitch_string_choice_and_no_touch():
    tips = np.full((2, 2, 3), 5.0)
    tips[0, 0] = stop_point(1, 0.5, offset_y=0.002)  # G, an octave up, nearest
    tips[0, 1] = stop_point(2, 0.8, offset_y=0.006)  # D, touching but farther
    pitch, string = m.implied_pitch(tips, NUT, BRIDGE, OPEN_HZ)
    assert string[0] == 1 and pitch[0] == pytest.approx(196.0)
    assert string[1] == -1 and np.isnan(pitch[1])
    tips[0, 0, 1] = 0.02  # lift the G finger beyond the touch threshold
    pitch, string = m.implied_pitch(tips, NUT, BRIDGE, OPEN_HZ)
    assert string[0] == 2 and pitch[0] == pytest.approx(146.83 / 0.8)


def test_played_pitch_follows_the_bow():
    tips = np.full((4, 2, 3), 5.0)
    tips[:, 0] = stop_point(3, SEMITONE, offset_y=0.002)  # finger on A
    tips[:, 1] = stop_point(3, 0.98, offset_y=0.002)  # lower finger on A, nearer the nut
    bow = np.array([3, 2, -1, 3])
    tips[3] = 5.0  # nothing touches: open A
    pitch = m.played_pitch(tips, bow, NUT, BRIDGE, OPEN_HZ)
    np.testing.assert_allclose(pitch, [220.0 / SEMITONE, 146.83, np.nan, 220.0])


def test_pitch_accuracy_and_string_agreement():
    f0 = np.array([220.0, 220.0, 220.0, 220.0, 220.0])
    pitch = np.array([220.0 * 2 ** (40 / 1200), 220.0 * 2 ** (60 / 1200), np.nan, 100.0, 220.0])
    voiced = np.array([True, True, True, False, False])
    assert m.pitch_accuracy(pitch, f0, voiced) == pytest.approx(1 / 3)
    assert m.pitch_accuracy(pitch, f0, voiced, tol_cents=70) == pytest.approx(2 / 3)
    assert np.isnan(m.pitch_accuracy(pitch, f0, np.zeros(5, bool)))
    bow = np.array([3, 2, 3, 1, -1])
    stop = np.array([3, 3, -1, 1, 0])
    assert m.string_agreement(bow, stop, voiced) == pytest.approx(0.5)
    assert m.string_agreement(bow, stop, np.ones(5, bool)) == pytest.approx(0.5)


def test_bow_string_nearest_within_threshold():
    # Bows along y, away from the string plane, starting 2 mm (and 50 mm) above it.
    frog = np.array([[0.0075, 0.002, 0.35], [0.0, 0.002, 0.35], [0.0225, 0.05, 0.35]])
    tip = frog + np.array([0.0, 0.7, 0.0])
    string, dist = m.bow_string(frog, tip, NUT, BRIDGE, threshold_m=0.005)
    np.testing.assert_array_equal(string, [2, -1, -1])
    assert dist.shape == (3, 4)
    assert dist[0, 2] == pytest.approx(0.002)
    assert dist[1, 1] == pytest.approx(np.hypot(0.0075, 0.002))
