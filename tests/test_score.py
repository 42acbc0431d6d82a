"""Generated scores and MIDI import/export."""

from __future__ import annotations

import warnings

import mido
import numpy as np
import pytest

from elgar_phys.errors import UsageError
from elgar_phys.synth.score import (
    DYNAMICS,
    HIGHEST_PITCH,
    LOWEST_PITCH,
    Score,
    ScoreConfig,
    ScoreNote,
    generate_score,
    score_from_midi,
    velocity_to_loudness,
    write_midi,
)

SEEDS = range(12)


@pytest.fixture(scope="module")
def scores() -> list[Score]:
    return [generate_score(np.random.default_rng(s), ScoreConfig(duration_s=30.0))
            for s in SEEDS]


def test_generation_is_deterministic_per_rng():
    a = generate_score(np.random.default_rng(5))
    b = generate_score(np.random.default_rng(5))
    c = generate_score(np.random.default_rng(6))
    assert a == b
    assert a != c


def test_length_tempo_and_register(scores):
    for s in scores:
        assert s.duration_s == pytest.approx(30.0, abs=1e-9)
        assert 50 <= s.tempo_bpm <= 160
        p = np.array(s.pitches)
        assert p.min() >= LOWEST_PITCH and p.max() <= HIGHEST_PITCH
        beat = s.seconds_per_beat
        assert min(n.duration * beat for n in s.notes) >= 0.15 - 1e-9
        assert not s.notes[0].is_rest
    highest = max(max(s.pitches) for s in scores)
    lowest = min(min(s.pitches) for s in scores)
    assert highest >= 69 and lowest <= 43  # the thumb register and the C string both occur


def test_music_has_steps_leaps_slurs_rests_and_dynamics(scores):
    steps = leaps = 0
    for s in scores:
        iv = np.abs(np.diff(s.pitches))
        steps += int(np.sum((iv >= 1) & (iv <= 2)))
        leaps += int(np.sum(iv >= 5))
    assert steps > 3 * leaps > 0  # mostly stepwise, with leaps
    assert sum(any(n.is_rest for n in s.notes) for s in scores) >= len(scores) // 2
    slurred = [n for s in scores for n in s.notes if n.slur >= 0]
    assert len(slurred) > 50
    marks = {round(n.dynamic, 3) for s in scores for n in s.notes if not n.is_rest}
    assert {DYNAMICS["pp"], DYNAMICS["ff"]} <= marks
    hairpins = [n for s in scores for n in s.notes if n.dynamic_end is not None]
    assert any(n.dynamic_end > n.dynamic for n in hairpins)
    assert any(n.dynamic_end < n.dynamic for n in hairpins)


def test_slurs_are_contiguous_and_short_enough(scores):
    for s in scores:
        groups: dict[int, list[int]] = {}
        for i, n in enumerate(s.notes):
            if n.slur >= 0:
                groups.setdefault(n.slur, []).append(i)
        for idx in groups.values():
            assert len(idx) >= 2 and idx == list(range(idx[0], idx[-1] + 1))
            dur = sum(s.notes[i].duration for i in idx) * s.seconds_per_beat
            assert dur <= 3.5 + 1e-9


def _slur_partition(score: Score) -> list[tuple[int, ...]]:
    groups: dict[int, list[int]] = {}
    pitched = [n for n in score.notes if not n.is_rest]
    for i, n in enumerate(pitched):
        if n.slur >= 0:
            groups.setdefault(n.slur, []).append(i)
    return sorted(tuple(v) for v in groups.values())


def test_midi_round_trip(tmp_path, scores):
    for s in scores[:4]:
        path = write_midi(s, tmp_path / "s.mid")
        back = score_from_midi(path)
        assert back.tempo_bpm == pytest.approx(s.tempo_bpm, rel=1e-4)
        a = [n for n in s.notes if not n.is_rest]
        b = [n for n in back.notes if not n.is_rest]
        assert [n.pitch for n in a] == [n.pitch for n in b]
        np.testing.assert_allclose([n.start for n in b], [n.start for n in a], atol=2e-3)
        np.testing.assert_allclose([n.duration for n in b], [n.duration for n in a], atol=2e-3)
        np.testing.assert_allclose([n.dynamic for n in b], [n.dynamic for n in a], atol=0.01)
        assert _slur_partition(back) == _slur_partition(s)
        assert sum(n.is_rest for n in back.notes) == sum(n.is_rest for n in s.notes)


def _midi(path, notes, tempo_bpm=100.0, tpb=480):
    """notes: (pitch, start_beats, end_beats, velocity)."""
    events = []
    for p, a, b, v in notes:
        events.append((round(a * tpb), 1, mido.Message("note_on", note=p, velocity=v)))
        events.append((round(b * tpb), 0, mido.Message("note_off", note=p, velocity=0)))
    track = mido.MidiTrack([mido.MetaMessage("set_tempo", tempo=mido.bpm2tempo(tempo_bpm))])
    now = 0
    for t, _, m in sorted(events, key=lambda e: (e[0], e[1])):
        track.append(m.copy(time=t - now))
        now = t
    f = mido.MidiFile(ticks_per_beat=tpb)
    f.tracks.append(track)
    f.save(str(path))
    return path


def test_midi_import_keeps_the_top_line(tmp_path):
    path = _midi(tmp_path / "chords.mid", [
        (48, 0, 1, 64), (52, 0, 1, 64), (55, 0, 1, 64),  # a chord: G3 is kept
        (60, 1, 3, 80),  # a held note ...
        (50, 1.5, 2, 80),  # ... with a lower voice under it: dropped
        (62, 3, 4.1, 96),  # legato into the next (overlap of 0.1 beat): slurred
        (64, 4, 5, 112),
        (65, 6, 7, 33),  # after a rest of one beat
    ], tempo_bpm=100.0)
    with pytest.warns(UserWarning, match=r"3 note\(s\) under the top line .*: E3 at 0.00 s, "
                      r"C3 at 0.00 s, D3 at 0.90 s"):
        s = score_from_midi(path)
    assert s.tempo_bpm == pytest.approx(100.0)
    assert [n.pitch for n in s.notes] == [55, 60, 62, 64, None, 65]
    assert s.notes[2].slur >= 0 and s.notes[2].slur == s.notes[3].slur
    assert s.notes[0].slur == s.notes[1].slur == -1 and s.notes[5].slur == -1
    assert s.notes[4].duration == pytest.approx(1.0, abs=1e-3)
    assert s.notes[2].end == pytest.approx(4.0, abs=1e-3)  # cut where the next one starts
    assert s.notes[3].dynamic == pytest.approx(1.0)
    assert s.notes[5].dynamic == pytest.approx(0.2)


def test_velocity_maps_onto_the_marks():
    np.testing.assert_allclose(velocity_to_loudness([33, 64, 80, 112]),
                               [DYNAMICS["pp"], DYNAMICS["mp"], DYNAMICS["mf"], DYNAMICS["ff"]])


def test_out_of_range_notes_move_by_octaves(tmp_path):
    path = _midi(tmp_path / "wide.mid", [(24, 0, 1, 64), (96, 1, 2, 64), (50, 2, 3, 64)])
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        s = score_from_midi(path)
    assert [n.pitch for n in s.notes] == [36, 72, 50]
    assert any("2 note(s)" in str(w.message) for w in caught)


def test_bad_midi_is_a_usage_error(tmp_path):
    junk = tmp_path / "junk.mid"
    junk.write_bytes(b"MThd\x00\x00\x00\x06garbage")
    with pytest.raises(UsageError):
        score_from_midi(junk)
    text = tmp_path / "text.mid"
    text.write_text("not midi at all")
    with pytest.raises(UsageError):
        score_from_midi(text)
    empty = _midi(tmp_path / "empty.mid", [])
    with pytest.raises(UsageError, match="no notes"):
        score_from_midi(empty)
    with pytest.raises(UsageError, match="no such"):
        score_from_midi(tmp_path / "absent.mid")


def test_score_rejects_overlaps():
    with pytest.raises(ValueError):
        Score((ScoreNote(50, 0, 2), ScoreNote(52, 1, 1)))


def test_tempo_changes_keep_the_note_times(tmp_path):
    tpb = 480
    track = mido.MidiTrack([
        mido.MetaMessage("set_tempo", tempo=mido.bpm2tempo(120)),
        mido.Message("note_on", note=60, velocity=64, time=0),
        mido.Message("note_off", note=60, velocity=0, time=tpb),
        mido.MetaMessage("set_tempo", tempo=mido.bpm2tempo(60)),
        mido.Message("note_on", note=62, velocity=64, time=0),
        mido.Message("note_off", note=62, velocity=0, time=tpb),
    ])
    f = mido.MidiFile(ticks_per_beat=tpb)
    f.tracks.append(track)
    f.save(str(tmp_path / "tempi.mid"))
    s = score_from_midi(tmp_path / "tempi.mid")
    assert s.tempo_bpm == pytest.approx(120.0)
    b = s.seconds_per_beat
    assert [(n.start * b, n.duration * b) for n in s.notes] == [
        pytest.approx((0.0, 0.5)), pytest.approx((0.5, 1.0))]


def test_corrupted_midi_reads_or_fails_cleanly(tmp_path):
    s = generate_score(np.random.default_rng(0), ScoreConfig(duration_s=5))
    data = write_midi(s, tmp_path / "good.mid").read_bytes()
    truncated = tmp_path / "cut.mid"
    truncated.write_bytes(data[: len(data) // 2])
    with pytest.raises(UsageError, match="ends early"):
        score_from_midi(truncated)
    rng = np.random.default_rng(1)
    bad = tmp_path / "bad.mid"
    failed = 0
    for _ in range(150):
        b = bytearray(data)
        for i in rng.integers(0, len(b), 4):
            b[i] = int(rng.integers(256))
        bad.write_bytes(bytes(b))
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                assert isinstance(score_from_midi(bad), Score)
        except UsageError:
            failed += 1
    assert failed > 50
