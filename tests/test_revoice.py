"""Notes from a pitch track, and a recording played again in the project's own voice."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from elgar_phys.audio.transcribe import TranscribeConfig, frame_level_db, transcribe
from elgar_phys.pipeline.revoice import score_of

FPS = 30.0


def _hz(midi: float) -> float:
    return 440.0 * 2.0 ** ((midi - 69) / 12)


def _track(segments: list[tuple[int, float | None]], vibrato_cents: float = 30.0):
    """f0, voicing and level of consecutive (frames, MIDI or None for a rest) segments; each
    note's level dips 12 dB in its first frame (an articulated onset), vibrato at 5.5 Hz."""
    f0, level = [], []
    for frames, midi in segments:
        t = np.arange(frames)
        if midi is None:
            f0 += [0.0] * frames
            level += [-80.0] * frames
            continue
        cents = vibrato_cents * np.sin(2 * np.pi * 5.5 * t / FPS)
        f0 += list(_hz(midi) * 2.0 ** (cents / 1200))
        level += [-32.0] + [-20.0] * (frames - 1)
    f0 = np.array(f0)
    return f0, f0 > 0, np.array(level)


def test_notes_pitches_and_starts() -> None:
    segments = [(10, None), (15, 50), (12, 52), (6, None), (20, 57), (9, 57)]
    f0, voiced, level = _track(segments)
    notes = transcribe(f0, voiced, level, FPS)
    assert [n.pitch for n in notes] == [50, 52, 57, 57]
    assert [n.start for n in notes] == [10, 25, 43, 63]
    assert [n.stop for n in notes] == [25, 37, 63, 72]
    assert all(n.new_bow for n in notes)  # every one articulated, or after a rest


def test_legato_change_is_slurred_and_glitches_are_ignored() -> None:
    f0, voiced, _ = _track([(20, 55), (20, 59)], vibrato_cents=20.0)
    level = np.full(len(f0), -20.0)  # no dip: one bow
    f0[8] *= 2.0  # a one-frame octave slip of the tracker
    voiced[30] = False  # and a dropped frame
    notes = transcribe(f0, voiced, level, FPS, TranscribeConfig(slur_pitch_changes=True))
    assert [(n.pitch, n.start, n.stop, n.new_bow) for n in notes] == [
        (55, 0, 20, True), (59, 20, 40, False)]
    assert [n.new_bow for n in transcribe(f0, voiced, level, FPS)] == [True, True]


def test_out_of_range_is_folded_and_silence_has_no_notes() -> None:
    f0, voiced, level = _track([(12, 88), (12, 30)])
    assert [n.pitch for n in transcribe(f0, voiced, level, FPS)] == [76, 42]
    assert transcribe(np.zeros(40), np.zeros(40, bool), np.full(40, -90.0), FPS) == []


def test_a_long_slur_is_broken_into_strokes() -> None:
    f0, voiced, _ = _track([(60, 50), (60, 52), (60, 53)], vibrato_cents=0.0)
    notes = transcribe(f0, voiced, np.full(len(f0), -20.0), FPS,
                       TranscribeConfig(max_stroke_s=3.0, slur_pitch_changes=True))
    assert [n.new_bow for n in notes] == [True, False, True]


def test_frame_level_follows_the_signal() -> None:
    sr = 16000
    x = np.concatenate([np.zeros(sr // 2), 0.5 * np.sin(np.arange(sr) * 0.1)])
    db = frame_level_db(x, sr, 45, FPS)
    assert db[:10].max() < -100 and abs(db[25:].mean() - 20 * np.log10(0.5 / np.sqrt(2))) < 0.5


def test_score_keeps_the_recording_frames() -> None:
    from elgar_phys.synth.plan import plan_performance

    f0, voiced, level = _track([(7, None), (15, 50), (12, 52), (6, None), (20, 57)])
    level[22:] = -20.0  # the second note slurred to the first
    notes = transcribe(f0, voiced, level, FPS, TranscribeConfig(slur_pitch_changes=True))
    score = score_of(notes, 80, FPS)
    plan = plan_performance(score, fps=FPS)
    assert plan.num_frames == 80
    sounding = plan.controls.f0_hz
    for n in notes:
        want = _hz(n.pitch)
        assert np.allclose(sounding[n.start + 2:n.stop - 3], want, rtol=0.03), n
    assert sounding[:7].max() == 0 and sounding[60:].max() == 0
    assert [s.slur for s in score.notes if s.pitch is not None][:2] == [0, 0]


def test_revoiced_recording_sounds_the_same_notes(tmp_path: Path) -> None:
    from elgar_phys.audio.f0 import PitchConfig, pitch_track, resolve_method

    if resolve_method(PitchConfig()) != "crepe":
        pytest.skip("torchcrepe is not installed")
    from elgar_phys.pipeline.revoice import RevoiceConfig, revoiced_samples
    from elgar_phys.synth.sound import write_wav

    sr = 16000
    t = np.arange(int(2.5 * sr)) / sr
    pitch = np.where(t < 1.2, _hz(48), _hz(55))  # C3 then G3, a plucked-free sine pair
    tone = 0.3 * np.sin(2 * np.pi * np.cumsum(pitch) / sr) * (t > 0.2)
    path = write_wav(tmp_path / "two.wav", tone.astype(np.float32), sr)
    config = RevoiceConfig(pitch=PitchConfig(model="tiny"), voice="helmholtz")
    again, notes = revoiced_samples(path, FPS, sr, config)
    assert again.size == tone.size
    assert [n.pitch for n in notes] == [48, 55]
    out = write_wav(tmp_path / "again.wav", again, sr)
    track = pitch_track(out, PitchConfig(model="tiny"), use_cache=False)
    for n in notes:
        hz = track.f0_hz[n.start + 4:n.stop - 4]
        hz = hz[hz > 0]
        assert hz.size > 10 and np.median(np.abs(1200 * np.log2(hz / _hz(n.pitch)))) < 30




def test_generate_revoice_writes_a_motion_as_long_as_the_recording(tmp_path: Path) -> None:
    from elgar_phys.audio.f0 import PitchConfig, resolve_method
    from elgar_phys.cli import main
    from elgar_phys.motion.file import load_motion
    from elgar_phys.synth.sound import write_wav

    if resolve_method(PitchConfig()) != "crepe":
        pytest.skip("torchcrepe is not installed")
    sr = 16000
    t = np.arange(int(2.4 * sr)) / sr
    tone = 0.3 * np.sin(2 * np.pi * _hz(50) * t) * (t > 0.3)
    path = write_wav(tmp_path / "one.wav", tone.astype(np.float32), sr)
    out = tmp_path / "one.npz"
    assert main(["generate", str(path), "-o", str(out), "--revoice", "--steps", "2",
                 "--no-check", "-q"]) == 0
    motion = load_motion(out)
    assert motion.num_frames == 72
    # The motion's f0 is the revoiced notes': D3 throughout the played part.
    f0 = motion.f0[15:65]
    assert np.median(np.abs(1200 * np.log2(f0[f0 > 0] / _hz(50)))) < 30


def test_polarity_alone_equals_the_features_columns() -> None:
    from elgar_phys.audio.features import FeatureSpec, compute_features, polarity_features

    spec = FeatureSpec()
    sr = 16000
    t = np.arange(int(1.5 * sr)) / sr
    saw = 0.4 * (2 * ((110.0 * t) % 1.0) - 1) * np.sign(np.sin(2 * np.pi * 1.3 * t))
    feats = compute_features(saw.astype(np.float32), sr, spec)
    np.testing.assert_array_equal(polarity_features(saw, sr, spec, len(feats)),
                                  feats[:, spec.slices()["polarity"]])


def test_strokes_follow_the_bow_cue_where_given() -> None:
    f0, voiced, _ = _track([(20, 55), (20, 59), (30, 57)], vibrato_cents=0.0)
    level = np.full(len(f0), -20.0)  # no onsets: only the cue tells the strokes apart
    sign = np.concatenate([np.ones(40), -np.ones(15), np.ones(15)])  # a turn inside the G
    notes = transcribe(f0, voiced, level, FPS, bow_sign=sign)
    assert [(n.pitch, n.start, n.new_bow) for n in notes] == [
        (55, 0, True), (59, 20, False), (57, 40, True), (57, 55, True)]


@pytest.mark.parametrize("voice", ["bowed", "helmholtz"])
def test_the_down_bow_cue_is_the_voices_polarity(voice: str) -> None:
    """The sign revoicing reads as a down-bow is the one the project's voices give it."""
    from elgar_phys.audio.features import FeatureSpec, polarity_features
    from elgar_phys.pipeline.revoice import DOWN_BOW_CUE
    from elgar_phys.synth.etudes import etude_score
    from elgar_phys.synth.plan import plan_performance
    from elgar_phys.synth.sound import render_audio

    plan = plan_performance(etude_score("slow_legato"), FPS)
    audio = render_audio(plan.controls, sr=16000, voice=voice, seed=0)
    n = len(plan.controls.f0_hz)
    cue = polarity_features(audio, 16000, FeatureSpec(fps=FPS), n)[:, 0]
    bow = np.sign(plan.controls.bow_speed[:n])
    clear = (np.abs(cue) > 0.1) & (bow != 0)
    assert clear.sum() > n // 2
    assert np.mean(np.sign(cue[clear]) == DOWN_BOW_CUE * bow[clear]) > 0.95


def test_revoiced_strokes_turn_with_the_cue() -> None:
    from elgar_phys.audio.transcribe import TranscribedNote
    from elgar_phys.pipeline.revoice import DOWN_BOW_CUE
    from elgar_phys.synth.bowing import DOWN, UP
    from elgar_phys.synth.plan import plan_performance

    notes = [TranscribedNote(0, 30, 50, 0.6, True, -DOWN_BOW_CUE),
             TranscribedNote(30, 60, 52, 0.6, True, DOWN_BOW_CUE),
             TranscribedNote(60, 90, 53, 0.6, False, DOWN_BOW_CUE),
             TranscribedNote(90, 120, 55, 0.6, True, -DOWN_BOW_CUE)]
    score = score_of(notes, 130, FPS, directions=True)
    assert [s.direction for s in plan_performance(score, FPS).strokes] == [UP, DOWN, UP]
    planned = plan_performance(score_of(notes, 130, FPS), FPS).strokes
    assert len(planned) == 3 and planned[0].direction == DOWN  # the planner's own choice


@pytest.mark.parametrize("voice", ["bowed", "helmholtz"])
def test_the_loudness_curve_is_the_voices(voice: str) -> None:
    """Revoiced notes keep the recorded level contour: the transcriber's dB per decade of
    loudness is the one the project's voices sound."""
    from elgar_phys.synth.sound import SoundControls, render_audio

    levels = []
    for loudness in (0.2, 1.0):
        n = 60
        controls = SoundControls(fps=FPS, f0_hz=np.full(n, 147.0), string=np.full(n, 2),
                                 loudness=np.full(n, loudness), bow_speed=np.full(n, 0.3),
                                 note_on=np.r_[True, np.zeros(n - 1, dtype=bool)])
        audio = render_audio(controls, sr=16000, voice=voice, seed=0)
        levels.append(10 * np.log10(np.mean(audio[8000:24000] ** 2)))
    per_decade = (levels[1] - levels[0]) / np.log10(1.0 / 0.2)
    assert per_decade == pytest.approx(TranscribeConfig().db_per_decade, abs=3.0)


def test_loudness_follows_the_level_around_the_median() -> None:
    f0, voiced, level = _track([(30, 55), (30, 57), (30, 59)], vibrato_cents=0.0)
    level = level + np.repeat([-10.0, 0.0, -5.0], 30)  # each note's onset dip kept
    notes = transcribe(f0, voiced, level, FPS)
    assert [n.pitch for n in notes] == [55, 57, 59]
    loud = [n.loudness for n in notes]
    # The median frame is in the last note; each note's dipped first frame counts too.
    assert loud[2] == pytest.approx(0.55 * (29 + 10 ** (-12 / 30.6)) / 30)
    assert loud[1] == pytest.approx(loud[2] * 10 ** (5 / 30.6))
    assert loud[0] == pytest.approx(loud[2] * 10 ** (-5 / 30.6))
    peak = transcribe(f0, voiced, level, FPS, TranscribeConfig(loudness_from="peak"))
    assert peak[0].loudness < peak[2].loudness < peak[1].loudness < 1.0
