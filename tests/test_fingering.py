"""The fingering plan against fingerings cellists use, and its physical limits."""

from __future__ import annotations

import numpy as np
import pytest

from elgar_phys.geometry.cello import cents, default_cello
from elgar_phys.synth.fingering import (
    FingeredNote,
    midi_to_hz,
    open_string_pitches,
    plan_fingering,
)
from elgar_phys.synth.score import Score, ScoreConfig, ScoreNote, generate_score

C, G, D, A = range(4)
MAJOR = (0, 2, 4, 5, 7, 9, 11, 12)


def _line(pitches, beats=1.0, tempo=80.0, slur=False) -> Score:
    return Score(tuple(ScoreNote(p, i * beats, beats, slur=0 if slur else -1)
                       for i, p in enumerate(pitches)), tempo)


def _fingers(plan: list[FingeredNote]) -> tuple[list[int], list[int]]:
    return [f.string for f in plan], [f.finger for f in plan]


def test_open_strings_come_from_the_cello():
    assert open_string_pitches().tolist() == [36, 43, 50, 57]


def test_c_major_from_c2_in_first_position():
    plan = plan_fingering(_line([36 + m for m in MAJOR]))
    assert _fingers(plan) == ([C, C, C, C, G, G, G, G], [0, 1, 3, 4, 0, 1, 3, 4])
    assert {f.position_name for f in plan if f.finger} == {"1st"}


def test_c_major_from_c3_in_first_position():
    plan = plan_fingering(_line([48 + m for m in MAJOR]))
    assert _fingers(plan) == ([G, D, D, D, D, A, A, A], [4, 0, 1, 2, 4, 0, 1, 2])
    assert {f.position_name for f in plan if f.finger} == {"1st"}


def test_d_major_descending_mirrors_ascending():
    up = plan_fingering(_line([50 + m for m in MAJOR]))
    down = plan_fingering(_line([50 + m for m in MAJOR][::-1]))
    assert _fingers(up) == ([D] * 4 + [A] * 4, [0, 1, 3, 4, 0, 1, 3, 4])
    assert _fingers(down) == tuple(x[::-1] for x in _fingers(up))


def test_a_major_from_a2_takes_the_extension():
    # A2 B2 C#3 on the G string: 1, extended 2, 4 (a whole tone between 1 and 2).
    plan = plan_fingering(_line([45, 47, 49, 50]))
    assert _fingers(plan) == ([G, G, G, D], [1, 2, 4, 0])
    assert plan[0].extended and plan[1].position == plan[2].position


def test_three_octave_c_major_shifts_on_the_a_string_into_thumb_position():
    pitches = [36 + m for m in MAJOR[:-1]] + [48 + m for m in MAJOR[:-1]] + \
        [60 + m for m in MAJOR]
    plan = plan_fingering(_line(pitches, beats=0.5))
    strings, fingers = _fingers(plan)
    assert strings[:15] == [C] * 4 + [G] * 4 + [D] * 4 + [A] * 3  # first position to B3 ...
    assert strings[15:] == [A] * 7  # ... then up the A string
    shifts = sum((a.position, a.thumb) != (b.position, b.thumb)
                 for a, b in zip(plan[:-1], plan[1:], strict=True) if a.finger and b.finger)
    assert shifts <= 3
    assert all(f.thumb for f in plan if f.pitch > 69)  # above A4: thumb position
    assert all(not f.thumb for f in plan if f.pitch < 64)


def test_stop_fraction_sounds_the_note():
    geom = default_cello()
    plan = plan_fingering(generate_score(np.random.default_rng(3), ScoreConfig(duration_s=30)))
    f = np.array([geom.open_pitch_hz[p.string] / p.stop_fraction for p in plan])
    err = np.abs(cents(f, midi_to_hz([p.pitch for p in plan])))
    assert err.max() < 1.0
    assert all(p.stop_fraction == 1.0 for p in plan if p.finger == 0)
    assert all(p.stop_fraction >= geom.fingerboard_end_fraction[p.string] for p in plan)


def _offset(f: FingeredNote) -> int:
    return f.semitones - f.position


@pytest.mark.parametrize("seed", range(6))
def test_no_impossible_stretches(seed):
    score = generate_score(np.random.default_rng(100 + seed), ScoreConfig(duration_s=40))
    plan = plan_fingering(score)
    for f in plan:
        if f.finger == 0:
            continue
        o = _offset(f)
        if f.thumb:
            assert f.finger <= 3 and 1 <= o <= 5 and o >= f.finger
        else:
            assert o == f.finger - 1 or (f.finger == 1 and f.extended and o == -1)
    for a, b in zip(plan[:-1], plan[1:], strict=True):
        same_frame = (a.position, a.thumb) == (b.position, b.thumb) and a.finger and b.finger
        if not same_frame or a.finger == b.finger:
            continue
        df, do = b.finger - a.finger, _offset(b) - _offset(a)
        assert df * do > 0  # fingers keep their order
        limit = 2 * abs(df) if a.thumb else abs(df) + 1  # neck: one extension at most
        assert abs(do) <= limit
        if not a.thumb and {a.finger, b.finger} == {1, 4}:
            assert abs(do) <= 4  # 1-4: a minor third, a major third extended


def test_shifts_are_rarer_than_notes():
    score = generate_score(np.random.default_rng(7), ScoreConfig(duration_s=40))
    plan = plan_fingering(score)
    stopped = [(a, b) for a, b in zip(plan[:-1], plan[1:], strict=True) if a.finger and b.finger]
    shifts = sum((a.position, a.thumb) != (b.position, b.thumb) for a, b in stopped)
    assert shifts < 0.35 * len(stopped)


def test_unplayable_pitch_is_rejected():
    with pytest.raises(ValueError, match="outside"):
        plan_fingering(_line([30]))
