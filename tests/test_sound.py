"""Sound controls and the synthetic cello voices: pitch, silence, dynamics, timbre, files."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy.signal import welch

from elgar_phys.audio.decode import load_audio
from elgar_phys.audio.f0 import PitchConfig
from elgar_phys.synth import fluid
from elgar_phys.synth.expression import ExpressionConfig, open_string_hz, performance_curves
from elgar_phys.synth.phrases import (
    PhraseNote,
    controls_from_notes,
    f0_recovery,
    random_notes,
    steady_frames,
)
from elgar_phys.synth.sound import VOICES, SoundControls, render_audio, write_wav

SR = 16000
CREPE_TINY = PitchConfig(method="crepe", model="tiny")
OPEN_C, OPEN_G, OPEN_D, OPEN_A = (float(f) for f in open_string_hz())


def semitones(f0: float, n: int) -> float:
    return f0 * 2 ** (n / 12)


# C2..A5: open strings, long vibrato notes, slurs, quick notes, rests, all dynamics.
PHRASE = [
    PhraseNote(OPEN_C, 1.0, 0.8, 1), PhraseNote(semitones(OPEN_C, 4), 0.4, 0.5, -1),
    PhraseNote(OPEN_G, 0.8, 0.6, 1), PhraseNote(semitones(OPEN_G, 3), 1.2, 0.3, -1),
    PhraseNote(0.0, 0.3), PhraseNote(OPEN_D, 0.6, 0.9, 1),
    PhraseNote(semitones(OPEN_D, 2), 0.3, 0.7, 1, slur=True),
    PhraseNote(OPEN_A, 1.0, 0.2, -1), PhraseNote(semitones(OPEN_A, 7), 1.4, 0.55, 1),
    PhraseNote(semitones(OPEN_A, 12), 0.5, 1.0, -1), PhraseNote(semitones(OPEN_A, 15), 0.3, 0.8, 1),
    PhraseNote(semitones(OPEN_A, 24), 1.5, 0.7, -1), PhraseNote(0.0, 0.4),
]


def phrase_controls(loudness: float | None = None, notes=PHRASE) -> SoundControls:
    if loudness is not None:
        notes = [PhraseNote(n.f0_hz, n.seconds, loudness, n.bow, n.slur) for n in notes]
    return controls_from_notes(notes)


# Controls ------------------------------------------------------------------------------------

def test_controls_validate_shapes_and_ranges():
    ok = dict(fps=30.0, f0_hz=np.full(4, 220.0), string=np.full(4, 3), loudness=np.full(4, 0.5),
              bow_speed=np.full(4, 0.3), note_on=np.array([1, 0, 0, 0]))
    controls = SoundControls(**ok)
    assert controls.string.dtype == np.int64 and controls.note_on.dtype == bool
    assert len(controls) == 4 and controls.sounding.all()
    for key, bad in (("loudness", np.full(4, 1.2)), ("string", np.full(4, 4)),
                     ("f0_hz", np.full(4, -1.0)), ("bow_speed", np.full(3, 0.3)),
                     ("string", np.full(4, 1.5)), ("f0_hz", np.full(4, np.nan)),
                     ("fps", 0.0)):
        with pytest.raises(ValueError):
            SoundControls(**{**ok, key: bad})


def test_render_rejects_unknown_voice_and_returns_the_controls_length():
    controls = phrase_controls(notes=PHRASE[:2])
    with pytest.raises(ValueError, match="unknown voice"):
        render_audio(controls, voice="theremin")
    for sr in (16000, 22050):
        y = render_audio(controls, sr=sr)
        assert y.dtype == np.float32 and y.size == round(len(controls) * sr / 30)


# Pitch ---------------------------------------------------------------------------------------

@pytest.mark.parametrize("voice", VOICES)
def test_tracker_recovers_the_controlled_pitch(voice):
    torch.set_num_threads(1)
    phrases = [phrase_controls(), controls_from_notes(random_notes(np.random.default_rng(3), 14))]
    for seed, controls in enumerate(phrases):
        y = render_audio(controls, SR, voice, seed)
        result = f0_recovery(controls, y, SR, CREPE_TINY)
        assert result["steady_frames"] > 150
        assert result["steady"] >= 0.95, result
        assert result["sounding"] >= 0.90, result


def test_vibrato_on_long_stopped_notes_only():
    controls = phrase_controls()
    config = ExpressionConfig(vibrato_probability=1.0)
    curves = performance_curves(controls, SR, np.random.default_rng(0), config)
    rate = SR / curves.decimation
    t = np.arange(curves.f0_hz.size) / rate
    frame = np.minimum(np.round(t * controls.fps).astype(int), len(controls) - 1)
    target = controls.f0_hz[frame]
    dev = 1200 * np.log2(curves.f0_hz / np.where(target > 0, target, 1.0))
    starts = np.cumsum([0.0] + [n.seconds for n in PHRASE])
    late = []  # (deviation range after the vibrato onset, is open, is long)
    for note, t0, t1 in zip(PHRASE, starts[:-1], starts[1:], strict=True):
        if note.f0_hz <= 0:
            continue
        window = (t > t0 + 0.55) & (t < t1 - 0.05)
        if window.sum() < rate * 0.2:
            continue
        late.append((np.ptp(dev[window]), note.f0_hz in (OPEN_C, OPEN_G, OPEN_D, OPEN_A),
                     note.seconds >= 1.0))
    open_spread = [r for r, is_open, _ in late if is_open]
    vibrato_spread = [r for r, is_open, long in late if not is_open and long]
    assert open_spread and vibrato_spread
    assert max(open_spread) < 10  # jitter only
    lo, hi = config.vibrato_depth_cents
    assert all(1.2 * lo < r < 2.6 * hi for r in vibrato_spread), vibrato_spread  # peak-to-peak


# Level ---------------------------------------------------------------------------------------

@pytest.mark.parametrize("voice", VOICES)
def test_silence_where_f0_is_zero(voice):
    notes = [PhraseNote(0.0, 0.5), PhraseNote(semitones(OPEN_D, 5), 0.8, 0.9, 1),
             PhraseNote(0.0, 1.5)]
    controls = controls_from_notes(notes)
    y = render_audio(controls, SR, voice)
    assert np.abs(y[: int(0.45 * SR)]).max() < 1e-6  # before the first note
    sounding = np.sqrt(np.mean(y[int(0.6 * SR): int(1.2 * SR)] ** 2))
    tail = np.sqrt(np.mean(y[int(2.3 * SR):] ** 2))  # 1 s after the bow stops
    assert sounding > 0.02 and tail < 1e-4 * sounding


@pytest.mark.parametrize("voice", VOICES)
def test_loudness_is_monotone_in_rms(voice):
    levels = np.linspace(0.1, 1.0, 7)
    rms = [np.sqrt(np.mean(render_audio(phrase_controls(level), SR, voice) ** 2))
           for level in levels]
    assert np.all(np.diff(rms) > 0), rms
    assert 20 * np.log10(rms[-1] / rms[1]) > 15  # pp (0.25) -> ff: a real dynamic range


@pytest.mark.parametrize("voice", VOICES)
def test_fortissimo_does_not_clip(voice):
    for seed in range(3):
        y = render_audio(phrase_controls(1.0), SR, voice, seed)
        assert np.all(np.isfinite(y))
        assert np.abs(y).max() < 0.9


# Randomness and timbre -----------------------------------------------------------------------

@pytest.mark.parametrize("voice", VOICES)
def test_deterministic_for_a_seed(voice):
    controls = phrase_controls(notes=PHRASE[:4])
    a, b = render_audio(controls, SR, voice, 5), render_audio(controls, SR, voice, 5)
    c = render_audio(controls, SR, voice, 6)
    np.testing.assert_array_equal(a, b)
    assert np.abs(a - c).max() > 1e-3


def _third_octave_db(y: np.ndarray) -> np.ndarray:
    f, p = welch(y, SR, nperseg=2048)
    centres = 80 * 2 ** np.arange(0, np.log2(6000 / 80), 1 / 3)
    bands = [p[(f >= c / 2 ** (1 / 6)) & (f < c * 2 ** (1 / 6))].mean() for c in centres]
    db = 10 * np.log10(np.array(bands) + 1e-20)
    return db - db.mean()


def _centroid(y: np.ndarray) -> float:
    f, p = welch(y, SR, nperseg=2048)
    return float((f * p).sum() / p.sum())


def test_voices_differ_in_timbre_more_than_instruments_of_one_voice():
    controls = controls_from_notes(random_notes(np.random.default_rng(11), 20))
    spectra = {(v, s): _third_octave_db(render_audio(controls, SR, v, s))
               for v in VOICES for s in range(3)}
    dist = lambda a, b: np.mean(np.abs(spectra[a] - spectra[b]))  # noqa: E731
    between = np.mean([dist(("bowed", s), ("helmholtz", s)) for s in range(3)])
    within = np.mean([dist((v, 0), (v, s)) for v in VOICES for s in (1, 2)])
    assert between > 2.5 and between > 1.5 * within, (between, within)
    centroids = {v: _centroid(render_audio(controls, SR, v, 0)) for v in VOICES}
    assert centroids["helmholtz"] > 1.3 * centroids["bowed"], centroids


# Files and the optional voice ----------------------------------------------------------------

def test_write_wav_round_trips_atomically(tmp_path, monkeypatch):
    y = render_audio(phrase_controls(notes=PHRASE[:2]), SR)
    out = write_wav(tmp_path / "sub" / "a.wav", y, SR)
    back, sr = load_audio(out, SR)
    assert sr == SR and back.size == y.size and np.abs(back - y).max() < 2e-4
    # Without soundfile the scipy writer takes over.
    import builtins

    real_import = builtins.__import__

    def no_soundfile(name, *args, **kwargs):
        if name == "soundfile":
            raise ImportError(name)
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_soundfile)
    out2 = write_wav(tmp_path / "b.wav", y, SR)
    monkeypatch.undo()
    back2, _ = load_audio(out2, SR)
    assert np.abs(back2 - y).max() < 2e-4
    assert sorted(p.name for p in tmp_path.rglob("*") if p.is_file()) == ["a.wav", "b.wav"]


def test_fluidsynth_voice_reports_when_it_is_not_installed(monkeypatch):
    monkeypatch.setattr(fluid.shutil, "which", lambda name: None)
    with pytest.raises(fluid.VoiceUnavailable, match="fluidsynth"):
        render_audio(phrase_controls(notes=PHRASE[:2]), SR, "fluidsynth")


def test_midi_file_has_one_note_per_played_note():
    controls = phrase_controls(notes=PHRASE[:6])
    data = fluid.controls_to_midi(controls)
    assert data[:4] == b"MThd" and data[14:18] == b"MTrk"
    assert int.from_bytes(data[18:22], "big") == len(data) - 22
    note_ons = sum(1 for i in range(22, len(data) - 2)
                   if data[i] == 0x90 and data[i + 2] == 96)
    assert note_ons == sum(1 for n in PHRASE[:6] if n.f0_hz > 0)


def test_steady_frames_skip_note_edges():
    controls = controls_from_notes([PhraseNote(220.0, 0.5), PhraseNote(0.0, 0.2),
                                    PhraseNote(330.0, 0.5)])
    steady = steady_frames(controls, margin=1)
    assert steady.sum() == (15 - 4) + (15 - 4)  # two frames at each end of each note
    assert not steady[[0, 14, 15, 20, 21, 35]].any()


def test_midi_slides_bend_within_range_and_restrike_beyond_it():
    def slide(semitones_up: float) -> SoundControls:
        f0 = 220.0 * 2 ** (np.clip(np.arange(20) - 5, 0, 10) / 10 * semitones_up / 12)
        return SoundControls(30.0, f0, np.full(20, 3), np.full(20, 0.5), np.full(20, 0.3),
                             np.arange(20) == 0)

    count = lambda data: sum(1 for i in range(22, len(data) - 2)  # noqa: E731
                             if data[i] == 0x90 and data[i + 2] == 96)
    assert count(fluid.controls_to_midi(slide(1.0))) == 1
    assert count(fluid.controls_to_midi(slide(5.0))) >= 2


def test_all_silent_controls_render_zeros_and_bad_seeds_are_refused():
    silent = controls_from_notes([PhraseNote(0.0, 0.5)])
    for voice in VOICES:
        y = render_audio(silent, SR, voice)
        assert y.size == SR // 2 and np.abs(y).max() < 1e-6
    with pytest.raises(ValueError, match="seed"):
        render_audio(silent, SR, "bowed", seed=-1)


def test_bowed_tables_do_not_depend_on_the_chunking():
    from elgar_phys.synth.voices import BowedConfig, render_bowed

    controls = phrase_controls(notes=PHRASE[:5])
    whole = render_bowed(controls, SR, 3)
    np.testing.assert_array_equal(whole, render_bowed(controls, SR, 3, BowedConfig(chunk_hops=7)))


@pytest.mark.parametrize("voice", VOICES)
def test_a_bow_speed_of_zero_still_sounds_softly(voice):
    moving = phrase_controls(notes=PHRASE[:3])
    still = SoundControls(moving.fps, moving.f0_hz, moving.string, moving.loudness,
                          np.zeros(len(moving)), moving.note_on)
    rms_moving = np.sqrt(np.mean(render_audio(moving, SR, voice) ** 2))
    rms_still = np.sqrt(np.mean(render_audio(still, SR, voice) ** 2))
    assert 0.1 * rms_moving < rms_still < 0.6 * rms_moving


@pytest.mark.parametrize("voice", VOICES)
def test_a_still_bow_on_the_string_damps_it_where_a_lifted_one_lets_it_ring(voice):
    """A stopped note, then silence: 0.15 s after the bow stops, a damped string has fallen far
    below the one left to ring, and it stays silent until the next note."""
    n, end = 45, 15
    f0 = np.where(np.arange(n) < end, 220.0, 0.0)
    base = dict(fps=30.0, f0_hz=f0, string=np.where(f0 > 0, 3, -1),
                loudness=np.where(f0 > 0, 0.8, 0.0), bow_speed=np.where(f0 > 0, 0.3, 0.0),
                note_on=np.arange(n) == 0)
    ringing = render_audio(SoundControls(**base), SR, voice)
    damped = render_audio(SoundControls(**base, damped=(np.arange(n) >= end)
                                        & (np.arange(n) < end + 6)), SR, voice)
    start = int((end / 30.0 + 0.15) * SR)

    def rms(y: np.ndarray, a: int, b: int) -> float:
        return float(np.sqrt(np.mean(y[a:b] ** 2)))

    win = SR // 20
    assert rms(damped, start, start + win) < 0.03 * rms(ringing, start, start + win)
    played = int((end - 0.5) / 30.0 * SR)  # the gate reads the nearest frame
    np.testing.assert_array_equal(damped[:played], ringing[:played])
    assert rms(damped, int(22 / 30 * SR), n * SR // 30) < 1e-4


@pytest.mark.parametrize("voice", VOICES)
def test_the_waveform_polarity_follows_the_bow_direction_in_both_voices(voice):
    from elgar_phys.audio.features import FeatureSpec, frame_centres, polarity_columns

    controls = phrase_controls()
    audio = render_audio(controls, SR, voice)
    columns = polarity_columns(audio, frame_centres(0, len(controls), SR, controls.fps),
                               FeatureSpec().n_fft)
    moving = (np.abs(controls.bow_speed) > 0.03) & (controls.f0_hz > 0)
    down = np.sign(controls.bow_speed[moving])
    # One convention for both voices: the first difference's skew is negative on a down-bow
    # (a rising ramp with a sudden drop), the second's mostly positive (not on A5 in "bowed",
    # whose few harmonics below the body's roll-off leave little corner).
    assert np.mean(np.sign(columns[moving, 0]) == -down) > 0.95
    assert np.mean(np.sign(columns[moving, 1]) == down) > 0.75
