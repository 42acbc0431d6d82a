"""Bowing plan and the per-frame performance plan: directions, distribution, sounding point,
rests, shifts and the pitch of every frame."""

from __future__ import annotations

import numpy as np
import pytest

from elgar_phys.geometry.bow import BowGeometry
from elgar_phys.geometry.cello import cents, default_cello
from elgar_phys.synth.bowing import DOWN, UP, BowingConfig
from elgar_phys.synth.fingering import midi_to_hz
from elgar_phys.synth.performer import hand_place
from elgar_phys.synth.plan import PlanConfig, PlannedPerformance, plan_performance
from elgar_phys.synth.score import DYNAMICS, Score, ScoreConfig, ScoreNote, generate_score

FPS = 30.0


@pytest.fixture(scope="module")
def plans() -> list[PlannedPerformance]:
    return [plan_performance(generate_score(np.random.default_rng(s), ScoreConfig(duration_s=30)),
                             FPS) for s in range(8)]


def _notes(*specs, tempo=60.0) -> Score:
    """specs: (pitch | None, beats, dynamic mark, slur id); notes follow each other."""
    out, t = [], 0.0
    for p, beats, mark, slur in specs:
        out.append(ScoreNote(p, t, beats, 0.0 if p is None else DYNAMICS[mark], None, slur))
        t += beats
    return Score(tuple(out), tempo)


def test_every_sounding_frame_plays_the_score_pitch(plans):
    geom = default_cello()
    for pp in plans:
        _, _, f0 = pp.targets.sounding(geom)
        damped = pp.controls.damped
        bowed = (pp.targets.bow_string >= 0) & ~damped
        assert np.array_equal(bowed, pp.controls.f0_hz > 0)
        check = bowed & ~pp.shift
        want = midi_to_hz([pp.notes[i].pitch for i in pp.note_index[check]])
        assert np.abs(cents(f0[check], want)).max() < 1.0
        np.testing.assert_allclose(pp.controls.f0_hz, np.where(damped, 0.0, f0))
        assert np.array_equal(pp.controls.string, np.where(bowed, pp.targets.bow_string, -1))
        assert pp.shift.sum() < 0.2 * len(pp.shift)


def test_the_hand_travels_through_a_rest_instead_of_jumping(plans):
    """Between two stopped notes across a rest the hand's place (the index finger's semitone,
    as the performer places the hand) moves a few semitones a frame at most: the scores' rests
    follow high A-string notes and precede first-position ones, 15-20 semitones apart."""
    longest = 0.0
    for pp in plans:
        t = pp.targets
        place = hand_place(t.stop_fraction, t.finger)
        stopped = t.stop_string >= 0
        both = stopped[1:] & stopped[:-1]
        in_rest = (pp.note_index[1:] < 0) | (pp.note_index[:-1] < 0)
        steps = np.abs(np.diff(place))[both & in_rest]
        assert steps.max(initial=0.0) <= 3.0
        # Where the rest leaves the time, the travel ends on the next note's place before the
        # note starts.
        travel = int(round(PlanConfig().rest_travel_s * FPS))
        for k in range(1, len(pp.notes)):
            a, b = pp.notes[k - 1], pp.notes[k]
            free = int((~pp.controls.damped[a.end_frame:b.start_frame]).sum())
            if free > travel and a.finger > 0 and b.finger > 0:
                longest = max(longest, abs(place[b.start_frame] - place[a.end_frame - 1]))
                assert place[b.start_frame - 1] == pytest.approx(place[b.start_frame])
    assert longest >= 8.0  # the scores do ask for long moves across rests


def test_shifts_slide_two_or_three_frames_between_the_notes(plans):
    for pp in plans:
        runs = np.flatnonzero(np.diff(np.r_[0, pp.shift.astype(int), 0]))
        for a, b in zip(runs[::2], runs[1::2], strict=True):
            assert 1 <= b - a <= 3
            k = pp.note_index[a]
            assert np.all(pp.note_index[a:b] == k) and pp.note_index[b] == k + 1
            old, new = pp.notes[k], pp.notes[k + 1]
            frac = pp.targets.stop_fraction[a - 1:b]
            assert frac[0] == pytest.approx(old.stop_fraction)
            assert np.all(pp.targets.stop_string[a:b] == old.string)
            step = np.diff(frac)
            a_, b_ = old, new
            if (a_.string, a_.finger) == (b_.string, b_.finger):  # the finger slides to the note
                moving_up = b_.semitones > a_.semitones
            else:  # it slides as far as the hand moves
                moving_up = b_.position + 2 * b_.thumb > a_.position + 2 * a_.thumb
            assert np.all(step < 0) if moving_up else np.all(step > 0)


def test_bow_stays_on_the_hair_at_sane_speeds(plans):
    cfg = BowingConfig()
    for pp in plans:
        pos = pp.targets.bow_position
        assert pos.min() >= cfg.margin - 1e-9 and pos.max() <= 1 - cfg.margin + 1e-9
        speed = np.abs(pp.controls.bow_speed[pp.controls.f0_hz > 0])
        assert speed.min() > 0.01 and speed.max() < cfg.max_speed
        sp = pp.targets.sounding_point_m
        assert sp.min() >= 0.02 - 1e-9 and sp.max() <= 0.06 + 1e-9


def test_bow_changes_exactly_at_stroke_starts(plans):
    for pp in plans:
        sounding = pp.controls.f0_hz > 0
        sign = np.sign(pp.controls.bow_speed)
        assert np.all(sign[sounding] != 0)
        idx = np.flatnonzero(sounding)
        changes = idx[1:][sign[idx[1:]] != sign[idx[:-1]]]
        starts = {pp.notes[i].start_frame for s in pp.strokes for i in s.notes[:1]}
        assert set(changes.tolist()) <= starts
        for s in pp.strokes:
            frames = np.flatnonzero(pp.stroke_index == pp.notes[s.notes[0]].bowing.stroke)
            assert np.all(sign[frames] == s.direction)  # one direction through a slur
            first = pp.notes[s.notes[0]].start_frame
            assert pp.controls.note_on[first]
        # Consecutive strokes without a lift alternate, so every such boundary is a bow change.
        for a, b in zip(pp.strokes[:-1], pp.strokes[1:], strict=True):
            if not b.retake_before:
                assert b.direction == -a.direction
                assert b.start_position == pytest.approx(a.end_position)


def test_phrases_start_down_bow_on_the_bar_and_up_bow_as_pickups():
    score = _notes((50, 4, "mf", -1), (52, 1, "mf", -1), (53, 2, "mf", -1), (None, 1, "", -1),
                   (55, 1, "mf", -1), (57, 4, "mf", -1), (None, 2, "", -1), (57, 1, "mf", -1),
                   (59, 1, "mf", -1))
    pp = plan_performance(score, FPS)
    dirs = [s.direction for s in pp.strokes]
    # bar 1: down, up, down; after the rest on the bar line: down, up; the pickup on beat 4
    # after the next rest: up, then down on the bar line.
    assert dirs == [DOWN, UP, DOWN, DOWN, UP, UP, DOWN]


def test_slurred_notes_share_one_stroke():
    score = _notes((50, 1, "mf", 0), (52, 1, "mf", 0), (53, 1, "mf", 0), (55, 1, "mf", -1),
                   (57, 1, "mf", 1), (55, 1, "mf", 1))
    pp = plan_performance(score, FPS)
    assert [s.notes for s in pp.strokes] == [(0, 1, 2), (3,), (4, 5)]
    assert [s.direction for s in pp.strokes] == [DOWN, UP, DOWN]
    assert int(pp.controls.note_on.sum()) == 6  # slurred notes still start as notes


def _travel(pp, k):
    b = pp.notes[k].bowing
    return abs(b.end_position - b.start_position)


def test_long_and_loud_notes_take_more_bow():
    # Rests between the notes set the bow free, so each stroke gets the bow it asks for.
    rest = (None, 1, "", -1)
    # On the D string: the A string's hair is narrowed (BowingConfig.string_range).
    score = _notes((50, 1, "mf", -1), rest, (50, 2, "mf", -1), rest, (50, 1, "pp", -1), rest,
                   (50, 1, "ff", -1))
    pp = plan_performance(score, FPS)
    assert _travel(pp, 1) == pytest.approx(2.0 * _travel(pp, 0), rel=0.1)
    assert _travel(pp, 3) > 4.0 * _travel(pp, 2)
    # ff near the frog, pp toward the tip
    mid = [0.5 * (n.bowing.start_position + n.bowing.end_position) for n in pp.notes]
    assert mid[3] < mid[0] < mid[2]
    sp = [n.bowing.sounding_point_m for n in pp.notes]
    assert sp[3] < sp[0] < sp[2]  # ff nearer the bridge than mf, mf nearer than pp


def test_high_notes_play_nearer_the_bridge():
    pp = plan_performance(_notes((45, 1, "mf", -1), (69, 1, "mf", -1), (79, 1, "mf", -1)), FPS)
    sp = [n.bowing.sounding_point_m for n in pp.notes]
    assert sp[0] > sp[1] > sp[2]


def test_a_bow_that_would_run_out_is_saved_or_retaken():
    # Three long forte down-bow-worthy notes in a row, each wanting more than the whole bow.
    score = _notes((50, 4, "f", -1), (50, 4, "f", -1), (50, 4, "f", -1), tempo=60)
    pp = plan_performance(score, FPS)
    cfg = BowingConfig()
    for n in pp.notes:
        assert cfg.margin - 1e-9 <= min(n.bowing.start_position, n.bowing.end_position)
        assert max(n.bowing.start_position, n.bowing.end_position) <= 1 - cfg.margin + 1e-9
        assert abs(n.bowing.end_position - n.bowing.start_position) > 0.7  # nearly whole bows
    # A slow bow plays nearer the bridge than the same note at its preferred speed.
    quick = plan_performance(_notes((50, 1, "f", -1)), FPS)
    assert pp.notes[0].bowing.sounding_point_m < quick.notes[0].bowing.sounding_point_m


def test_retake_lifts_the_bow_before_the_next_stroke():
    # Long ff down-bow, a very short up-bow, then another long ff stroke: without a retake the
    # third would have no bow left.
    score = _notes((57, 3, "ff", -1), (57, 0.25, "mf", -1), (57, 3, "ff", -1), tempo=60)
    cfg = BowingConfig(retake=0.5)
    from elgar_phys.synth.plan import PlanConfig

    pp = plan_performance(score, FPS, PlanConfig(bowing=cfg))
    lifted = [s.retake_before for s in pp.strokes]
    assert lifted[0] and any(lifted[1:])
    for n in pp.notes:
        if n.bowing.lift_after:
            frames = slice(n.end_frame - 3, n.end_frame)
            assert np.all(pp.targets.bow_string[frames] == -1)
            assert np.all(pp.controls.f0_hz[frames] == 0)


def test_rests_lift_the_bow_and_prepare_the_next_finger():
    score = _notes((57, 1, "mf", -1), (None, 1, "", -1), (59, 1, "mf", -1))
    pp = plan_performance(score, FPS)
    damp = int(round(PlanConfig().damp_s * FPS))  # the bow first damps the string
    assert np.all(pp.controls.damped[int(FPS):int(FPS) + damp])
    rest = slice(int(FPS) + damp, int(2 * FPS))
    assert np.all(pp.targets.bow_string[rest] == -1)
    assert np.all(pp.controls.f0_hz[rest] == 0) and np.all(pp.controls.bow_speed[rest] == 0)
    assert np.all(pp.controls.loudness[rest] == 0)
    # The hand reaches the next note's place once it has travelled there, and waits.
    placed = slice(rest.start + int(round(PlanConfig().rest_travel_s * FPS)), rest.stop)
    assert np.all(pp.targets.stop_string[placed] == pp.notes[1].string)
    assert np.all(pp.targets.stop_fraction[placed] == pp.notes[1].stop_fraction)
    assert np.all(pp.targets.finger[rest] == pp.notes[1].finger)
    # The lifted bow travels from the end of one stroke to the start of the next.
    pos = pp.targets.bow_position
    assert pos[rest.start - 1] == pytest.approx(pp.notes[0].bowing.end_position, abs=0.02)
    assert pos[rest.stop] == pytest.approx(pp.notes[1].bowing.start_position)


def test_string_changes_at_the_note_boundary():
    pp = plan_performance(_notes((50, 1, "mf", -1), (57, 1, "mf", 0), (52, 1, "mf", 0)), FPS)
    bs = pp.targets.bow_string
    assert bs[29] == 2 and bs[30] == 3 and bs[59] == 3 and bs[60] == 2


def test_hairpin_loudness_ramps_across_a_note():
    score = Score((ScoreNote(50, 0, 2, DYNAMICS["p"], DYNAMICS["f"]),), 60)
    loud = plan_performance(score, FPS).controls.loudness
    assert loud[0] == pytest.approx(DYNAMICS["p"])
    assert np.all(np.diff(loud) > 0) and loud[-1] > 0.7


def test_open_string_keeps_the_left_hand_off_other_strings_unless_asked():
    from elgar_phys.synth.plan import PlanConfig

    score = _notes((57, 1, "mf", -1), (52, 1, "mf", -1))  # open A, then E3 (D string, 1)
    plain = plan_performance(score, FPS)
    assert np.all(plain.targets.stop_string[:30] == -1)
    prepared = plan_performance(score, FPS, PlanConfig(prepare_on_open_strings=True))
    assert np.all(prepared.targets.stop_string[15:30] == 2)
    assert np.all(prepared.targets.finger[15:30] == 1)
    np.testing.assert_array_equal(prepared.controls.f0_hz, plain.controls.f0_hz)  # still open A


def test_bow_speed_is_the_rate_of_the_bow_position(plans):
    length = BowGeometry().length
    for pp in plans[:3]:
        pos, speed = pp.targets.bow_position, pp.controls.bow_speed
        same = ((pp.controls.f0_hz[:-1] > 0) & (pp.stroke_index[:-1] == pp.stroke_index[1:])
                & (pp.note_index[:-1] == pp.note_index[1:]))
        np.testing.assert_allclose(np.diff(pos)[same] * length * FPS, speed[:-1][same],
                                   atol=1e-9)


def test_a_very_long_slur_is_divided_between_notes():
    score = Score(tuple(ScoreNote(50 + i % 5, i, 1.0, DYNAMICS["mf"], None, 0)
                        for i in range(20)), 60)
    pp = plan_performance(score, FPS)
    lengths = [len(s.notes) for s in pp.strokes]
    assert sum(lengths) == 20 and max(lengths) <= 6 and len(lengths) >= 4
    assert all(b.direction == -a.direction for a, b in zip(pp.strokes[:-1], pp.strokes[1:],
                                                           strict=True))


def test_a_string_strokes_keep_to_its_hair_range():
    rest = (None, 1, "", -1)
    score = _notes((57, 1, "ff", -1), rest, (57, 2, "ff", -1), (59, 4, "pp", -1), rest,
                   (62, 1, "ff", -1))
    lo, hi = BowingConfig().string_range[3]
    pp = plan_performance(score, FPS)
    on_a = [n for n in pp.notes if n.bowing.string == 3]
    assert on_a
    for n in on_a:
        for pos in (n.bowing.start_position, n.bowing.end_position):
            assert lo - 1e-9 <= pos <= hi + 1e-9


def test_a_note_before_a_rest_ends_with_the_bow_damping_it(plans):
    """The bow stays on the string, still, with the finger down, for `damp_s` (at most half the
    rest), then lifts; the controls are silent there and marked damped."""
    cfg = PlanConfig()
    frames = int(round(cfg.damp_s * FPS))
    seen = 0
    for pp in plans:
        t, damped = pp.targets, pp.controls.damped
        assert not np.any(damped & (pp.controls.f0_hz > 0))
        assert np.all(t.bow_string[damped] >= 0) and np.all(pp.note_index[damped] == -1)
        runs = np.flatnonzero(np.diff(np.r_[0, damped.astype(int), 0]))
        for a, b in zip(runs[::2], runs[1::2], strict=True):
            seen += 1
            note = pp.notes[pp.note_index[a - 1]]
            rest = np.flatnonzero(pp.note_index[a:] >= 0)
            rest_len = int(rest[0]) if rest.size else len(damped) - a
            assert b - a == min(frames, rest_len // 2)
            assert np.all(t.bow_string[a:b] == note.string)
            np.testing.assert_allclose(t.bow_position[a:b], t.bow_position[a - 1], atol=0.05)
            if note.finger > 0:
                assert np.all(t.stop_string[a:b] == note.string)
                np.testing.assert_allclose(t.stop_fraction[a:b], note.stop_fraction)
            assert b == len(damped) or t.bow_string[b] < 0 or pp.note_index[b] >= 0
    assert seen > 5


def test_a_stroke_goes_the_way_its_first_note_asks_unless_two_would_go_one_way():
    from dataclasses import replace

    score = _notes((50, 1, "mf", -1), (52, 1, "mf", -1), (53, 1, "mf", -1), (None, 1, "", -1),
                   (55, 1, "mf", -1), (57, 1, "mf", -1))
    asks = {0: UP, 1: DOWN, 2: DOWN, 4: UP}  # note 2 asks the way note 1 went: ignored
    score = Score(tuple(replace(n, bow=asks.get(i, 0)) for i, n in enumerate(score.notes)),
                  tempo_bpm=score.tempo_bpm)
    dirs = [s.direction for s in plan_performance(score, FPS).strokes]
    assert dirs == [UP, DOWN, UP, UP, DOWN]
