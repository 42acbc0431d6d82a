"""position_metrics on hand-built positions with known answers; thresholds files."""

import json

import numpy as np
import pytest

from elgar_phys.audio.targets import targets_from_f0
from elgar_phys.check.measure import CheckConfig, Thresholds, position_metrics
from elgar_phys.geometry.cello import default_cello
from elgar_phys.motion.positions import PerformancePositions

G = default_cello()
D, A = 2, 3


def _positions(stop_points: np.ndarray, bow_string: int, t: int) -> PerformancePositions:
    """Left fingertips: the first at `stop_points`, the rest 40 mm away; the bow crossing
    `bow_string` at 50 mm from the bridge, on its surface."""
    tips = np.repeat(stop_points[:, None], 5, axis=1).copy()
    tips[:, 1:] += 0.04 * G.axis_side
    tips[:, 0] -= G.axis_front * (G.string_radius[D] + 0.001)  # pad on top of the string
    contact = G.bridge[bow_string] + 0.05 * G.string_direction[bow_string]
    contact = contact - G.axis_front * (G.string_radius[bow_string] + 0.001)
    # Tangent to the arched bridge at that string, so the bow clears its neighbours.
    lo, hi = max(bow_string - 1, 0), min(bow_string + 1, 3)
    across = G.bridge[hi] - G.bridge[lo]
    across /= np.linalg.norm(across)
    frog = np.tile(contact - 0.3 * across, (t, 1))
    tip = np.tile(contact + 0.45 * across, (t, 1))
    return PerformancePositions(tips, frog, tip, None, 30.0)


def _dense_distance(p0, p1, q0, q1, n: int = 4001) -> float:
    """Brute-force segment distance (mm) by dense sampling, independent of the metric code."""
    u = np.linspace(0.0, 1.0, n)[:, None]
    a = p0 + u * (p1 - p0)
    b = q0 + u * (q1 - q0)
    best = np.inf
    for chunk in np.array_split(a, 40):
        best = min(best, np.linalg.norm(chunk[:, None] - b[None], axis=-1).min())
    return best * 1e3


def test_stopped_note_played_exactly():
    t = 10
    f0 = np.full(t, G.open_pitch_hz[D] * 2 ** (4 / 12))  # F#3 on the D string
    stop = np.tile(G.stop_point(D, 2 ** (-4 / 12)), (t, 1))
    pos = _positions(stop, D, t)
    summary, series = position_metrics(pos, targets_from_f0(f0))
    assert summary["fcd_mm"] == pytest.approx(G.string_radius[D] * 1e3 + 1.0, abs=1e-6)
    ref = _dense_distance(pos.frog[0], pos.tip[0], G.nut[D], G.bridge[D])
    assert summary["bsd_mm"] == pytest.approx(ref, abs=0.01)
    assert summary["implied_pitch_accuracy"] == 1.0
    assert summary["string_agreement"] == 1.0
    assert summary["fingertip_contact_ratio"] == 1.0
    assert summary["bow_contact_ratio"] == 1.0
    assert np.all(series["target_string"] == D)


def test_open_string_frames_leave_fcd_and_bow_goes_to_that_string():
    t = 10
    f0 = np.concatenate([np.full(5, G.open_pitch_hz[A]),  # open A: no finger needed
                         np.full(5, G.open_pitch_hz[D] * 2 ** (2 / 12))])
    stop = np.tile(G.stop_point(D, 2 ** (-2 / 12)), (t, 1))
    stop[:5] += 0.2 * G.string_direction[D]  # the hand is far from any candidate
    pos = _positions(stop, A, t)
    summary, series = position_metrics(pos, targets_from_f0(f0))
    assert summary["open_string_frames"] == 5
    assert np.isnan(series["fcd_mm"][:5]).all()
    assert summary["fcd_mm"] == pytest.approx(G.string_radius[D] * 1e3 + 1.0, abs=1e-6)
    assert np.all(series["target_string"][:5] == A)
    ref = _dense_distance(pos.frog[0], pos.tip[0], G.nut[A], G.bridge[A])
    assert np.allclose(series["bsd_mm"][:5], ref, atol=0.01)


@pytest.mark.parametrize("cents_off", [-20.0, 3.0, 20.0])
def test_an_open_string_a_little_out_of_tune_is_still_open(cents_off):
    """A bowed open string sounds a few cents sharp at the attack (or flat): it needs no stop
    near the nut; a semitone up is a stopped note again."""
    t = 10
    f0 = np.concatenate([np.full(5, G.open_pitch_hz[A] * 2 ** (cents_off / 1200)),
                         np.full(5, G.open_pitch_hz[A] * 2 ** (1 / 12))])
    stop = np.tile(G.stop_point(A, 2 ** (-1 / 12)), (t, 1))
    summary, series = position_metrics(_positions(stop, A, t), targets_from_f0(f0))
    assert summary["open_string_frames"] == 5
    assert np.isnan(series["fcd_mm"][:5]).all() and np.isfinite(series["fcd_mm"][5:]).all()
    assert np.all(series["target_string"][:5] == A)


def test_touch_threshold_controls_the_implied_pitch():
    t = 4
    f0 = np.full(t, G.open_pitch_hz[D] * 2 ** (2 / 12))
    stop = np.tile(G.stop_point(D, 2 ** (-2 / 12)) - 0.012 * G.axis_front, (t, 1))  # hovering
    near, _ = position_metrics(_positions(stop, D, t), targets_from_f0(f0),
                               config=CheckConfig(touch_threshold_m=0.02))
    far, _ = position_metrics(_positions(stop, D, t), targets_from_f0(f0))
    assert near["implied_pitch_accuracy"] == 1.0
    assert far["implied_pitch_accuracy"] == 0.0  # nothing presses: the open D sounds


def test_thresholds_file(tmp_path):
    good = tmp_path / "t.json"
    good.write_text(json.dumps({"fcd_mm": 5, "penetration_max_mm": 1.0}))
    th = Thresholds.from_json(good)
    assert th.fcd_mm == 5.0 and th.penetration_max_mm == 1.0 and th.bsd_mm == 4.0
    # Over the refinement's thresholds, the fields the file leaves alone are the refinement's.
    refined = Thresholds.from_json(good, base=Thresholds.refined())
    assert refined.bsd_mm == 2.0 and refined.implied_pitch_accuracy == 0.95
    assert refined.fcd_mm == 5.0 and refined.penetration_max_mm == 1.0
    for text, needle in (('{"nope": 1}', "unknown"), ("[1, 2]", "object"),
                         ('{"fcd_mm": "x"}', "numbers"), ("{", "unreadable")):
        bad = tmp_path / "bad.json"
        bad.write_text(text)
        with pytest.raises(ValueError, match=needle):
            Thresholds.from_json(bad)
