"""experiments/pitch_misses.py: each kind of implied-pitch miss is told apart on planted frames."""

from __future__ import annotations

import numpy as np
from project_scripts import load_script

from elgar_phys.check import metrics
from elgar_phys.geometry.cello import default_cello

G = default_cello()
D, A = 2, 3
TOUCH_M = 0.008


def _script():
    return load_script("pitch_misses")


def _tip(string: int, semitones: float, height_m: float) -> np.ndarray:
    """A fingertip `height_m` over `string` where it stops `semitones` above the open string."""
    return G.stop_point(string, 2.0 ** (-semitones / 12.0)) - height_m * G.axis_front


def _hand(string: int, semitones: list[float], heights_m: list[float]) -> np.ndarray:
    return np.array([_tip(string, s, h) for s, h in zip(semitones, heights_m, strict=True)])


def test_each_miss_gets_its_cause():
    n, up, down = 3, 0.02, 0.001  # every frame should sound D + n semitones
    frames = [
        _hand(D, [n, n + 1, n + 2, n + 3], [down, up, up, up]),  # right: the index on its stop
        # the middle finger sinks onto the string a semitone higher: sharp
        _hand(D, [n, n + 1, n + 2, n + 3], [down, 0.004, up, up]),
        # the ring finger is the note's but lifted, while the index rests two semitones lower
        _hand(D, [n - 2, n - 1, n, n + 1], [down, up, 0.012, up]),
        _hand(A, [n, n + 1, n + 2, n + 3], [down, up, up, up]),  # the hand on the A string
        # a finger down five semitones off, none near the note's stop
        _hand(D, [n + 5, n + 6, n + 7, n + 8], [down, up, up, up]),
    ]
    tips = np.array(frames)
    f0 = np.full(len(frames), G.open_pitch_hz[D] * 2.0 ** (n / 12.0))
    implied, stop_string = metrics.implied_pitch(tips, G.nut, G.bridge, G.open_pitch_hz, TOUCH_M)
    series = {"f0_hz": f0, "stop_string": stop_string, "implied_pitch_hz": implied,
              "target_string": np.full(len(frames), D)}
    cause, right_dist = _script().miss_causes(tips, series, np.ones(len(frames), dtype=bool), G,
                                              TOUCH_M)
    np.testing.assert_array_equal(cause, [-1, 2, 3, 1, 4])
    # the lifted ring finger is 12 mm over its stop; the last frame has no finger at the stop
    np.testing.assert_allclose(right_dist[2], 0.012, atol=1e-6)
    assert np.isinf(right_dist[4])


def test_note_changes_and_moved_motion():
    script = _script()
    f0 = np.array([0, 0, 220, 220, 220, 220, 247, 247, 247, 247, 247, 247, 247, 247], float)
    near = script.frames_to_note_change(f0)
    # changes at frame 2 (voicing starts) and frame 6 (a whole tone up)
    np.testing.assert_array_equal(near[:8], [2, 1, 0, 1, 2, 1, 0, 1])
    assert near[-1] == min(7, script.NEAR_CHANGE)
    # a motion one frame late: moving it one frame earlier (lag +1) puts every note right
    implied = np.concatenate([[0.0], f0[:-1]])
    moved = dict(zip(script.LAGS, script.right_when_moved(implied, f0, f0 > 0), strict=True))
    right, voiced = moved[1]
    assert right == voiced == 11
    assert moved[0][0] < moved[0][1]


def test_bridge_side_heights_are_those_of_the_fingers_beyond_the_playing_one():
    ref = _hand(D, [3, 4, 5, 6], [0.001, 0.013, 0.015, 0.02])[None]
    sample = ref.copy()
    sample[0, 1] = _tip(D, 4, 0.005)
    heights = _script().bridge_side_heights(sample, ref, G, TOUCH_M)
    np.testing.assert_allclose(heights, [0.005], atol=1e-6)
