"""Realism statistics on hand-built signals and motions whose answers are known."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from project_scripts import load_script

from elgar_phys.check.realism import (
    ClipSignals,
    band_shares,
    bow_changes,
    bow_position,
    bow_speed,
    clip_signals,
    joint_angle,
    motion_statistics,
    ratio_flags,
    stop_distance_from_nut,
    sway_amplitude,
    velocity_power,
)
from elgar_phys.geometry.cello import default_cello
from elgar_phys.motion.file import demo_motion_path, load_motion, save_motion

GEOM = default_cello()


def test_bow_speed_of_a_steady_stroke():
    t = np.arange(40) / 30.0
    b = np.tile(GEOM.axis_side, (40, 1))
    frog = GEOM.string_origin - 0.3 * GEOM.axis_side + (0.45 * t)[:, None] * GEOM.axis_side
    pos = bow_position(frog, b, GEOM.string_origin)
    assert np.allclose(pos, 0.3 - 0.45 * t)
    assert np.allclose(bow_speed(pos, 30.0), 0.45)


def test_bow_changes_at_the_turns_despite_jitter():
    # Strokes of 0.2 m, turning at frames 20, 40, 60, 80; jitter of ±5 mm on top.
    frames = np.arange(101)
    tri = 0.2 * np.abs(((frames + 20) % 40) - 20) / 20.0
    jitter = 0.005 * np.sin(frames * 2.1)
    got = bow_changes(tri + jitter, min_travel_m=0.02)
    assert np.array_equal(np.abs(got - np.array([20, 40, 60, 80])) <= 1, [True] * 4)
    assert len(bow_changes(jitter, min_travel_m=0.02)) == 0
    # A first stroke too short to count, then a real one: no change at its small peak.
    p = np.concatenate([np.linspace(0, 0.01, 5), np.linspace(0.01, -0.2, 20)])
    assert len(bow_changes(p, 0.02)) == 0


def test_stop_distance_from_nut():
    s, frac = 2, 2.0 ** (-5 / 12)  # a fourth up the D string
    on = GEOM.stop_point(s, frac) - 0.003 * GEOM.axis_front
    far = GEOM.string_origin - 0.05 * GEOM.axis_front
    tips = np.stack([np.stack([on, far]), np.stack([far, far])])  # (2 frames, 2 tips, 3)
    d = stop_distance_from_nut(tips, GEOM.nut, GEOM.bridge, GEOM.open_pitch_hz)
    # (within 0.1 mm: the offset along the plane normal is not quite square to the D string)
    assert d[0] == pytest.approx((1 - frac) * GEOM.string_length[s], abs=1e-4)
    assert np.isnan(d[1])


def test_joint_angle_and_sway():
    b = np.zeros((2, 3))
    a = np.array([[1.0, 0, 0], [1.0, 0, 0]])
    c = np.array([[0, 2.0, 0], [-3.0, 0, 0]])
    assert np.allclose(joint_angle(a, b, c), [90.0, 180.0])
    phi = np.linspace(0, 2 * np.pi, 200, endpoint=False)
    circle = np.stack([0.02 * np.cos(phi), 0.02 * np.sin(phi), np.ones_like(phi)], -1)
    assert sway_amplitude(circle + 5.0) == pytest.approx(0.02)


def test_band_shares_of_two_tones():
    fps, n = 30.0, 151  # 150 velocity samples: 0.2 Hz bins, 2 and 8 Hz fall on bins
    t = np.arange(n) / fps
    a2, a8 = 0.03, 0.004
    x = a2 * np.sin(2 * np.pi * 2 * t) + a8 * np.sin(2 * np.pi * 8 * t)
    pos = np.zeros((n, 2, 3))
    pos[:, 0, 0] = x
    pos[:, 1, 2] = x  # a second joint on another axis doubles the power, not the shares
    shares = band_shares(*velocity_power(pos, fps), ((0, 1), (1, 3), (3, 6), (6, 15)))
    # The finite difference of a tone of amplitude A at f has amplitude 2 A sin(pi f / fps) fps.
    p2 = (2 * a2 * np.sin(np.pi * 2 / fps)) ** 2
    p8 = (2 * a8 * np.sin(np.pi * 8 / fps)) ** 2
    assert np.allclose(shares, [0, p2 / (p2 + p8), 0, p8 / (p2 + p8)], atol=1e-9)
    assert np.all(np.isnan(band_shares(*velocity_power(np.zeros((10, 1, 3)), fps))))


def test_pooled_statistics_and_flags():
    angles = {k: np.full(30, 90.0) for k in ("left elbow", "right elbow", "left wrist",
                                               "right wrist")}
    power = {"body joints": (np.array([0.5, 2.0]), np.array([1.0, 3.0]))}
    a = ClipSignals(30.0, np.full(30, 0.2), 2, np.array([0.1, 0.2]), angles, 0.01, power, 1.0)
    b = ClipSignals(30.0, np.full(60, 0.4), 4, np.array([0.3]), angles, 0.04, power, 2.0)
    st = motion_statistics([a, b])
    assert st["bow changes per second"] == pytest.approx(6 / 3.0)
    assert st["bow speed p90 (m/s)"] == pytest.approx(0.4)
    assert st["stop from the nut max (mm)"] == pytest.approx(300.0)
    assert st["stops: share of frames"] == pytest.approx(3 / 90)
    assert st["torso sway, neck RMS (mm)"] == pytest.approx((10 + 2 * 40) / 3)
    assert st["body joints velocity 1-3 Hz share"] == pytest.approx(0.75)
    flags = ratio_flags({"x": 3.0, "y": 1.2, "z": 1.0}, {"x": 1.0, "y": 1.0, "z": 0.0})
    assert flags["x"] == (3.0, True) and flags["y"] == (1.2, False)
    assert np.isnan(flags["z"][0]) and not flags["z"][1]


def test_a_motion_played_at_half_speed():
    """The same poses declared at half the frame rate: speeds and bow changes per second
    halve, angles and stops stay."""
    demo = load_motion(demo_motion_path())
    slow = replace(demo, fps=demo.fps / 2)
    fast_st = motion_statistics([clip_signals(demo)])
    slow_st = motion_statistics([clip_signals(slow)])
    assert slow_st["bow speed p50 (m/s)"] == pytest.approx(fast_st["bow speed p50 (m/s)"] / 2)
    assert slow_st["bow changes per second"] == pytest.approx(
        fast_st["bow changes per second"] / 2)
    assert fast_st["bow changes per second"] > 0
    for key in ("left elbow angle p5 (deg)", "stop from the nut max (mm)"):
        assert slow_st[key] == pytest.approx(fast_st[key])
    flags = ratio_flags(slow_st, fast_st)
    assert flags["bow speed p50 (m/s)"][1] and not flags["left elbow angle p5 (deg)"][1]


def test_script_compares_motion_files(tmp_path, capsys):
    script = load_script("realism")
    demo = load_motion(demo_motion_path())
    save_motion(demo, tmp_path / "a.npz")
    save_motion(replace(demo, fps=demo.fps / 2), tmp_path / "slow.npz")
    assert script.main([str(tmp_path / "slow.npz"), "--real", str(tmp_path / "a.npz")]) == 0
    rows = [r for r in capsys.readouterr().out.splitlines() if r.startswith("| bow speed p50")]
    assert len(rows) == 1 and "0.500" in rows[0] and "**!**" in rows[0]
    assert script.main([str(tmp_path / "missing.npz")]) == 2
