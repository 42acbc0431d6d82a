"""The physically modelled bowed string: pitch, silence, dynamics and the bow change it hears."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import butter, sosfilt

from elgar_phys.synth.sound import VOICES, SoundControls, available_voices, render_audio

SR = 16000


def long_note(f0: float = 164.8, string: int = 2, frames: int = 60, change: int | None = 30,
              loudness: float = 0.6) -> SoundControls:
    """One pitch bowed down, then (at `change`) up: a bow change without a new note."""
    k = np.arange(frames)
    direction = np.ones(frames) if change is None else np.where(k < change, 1.0, -1.0)
    note_on = (k == 0) | (k == (change if change is not None else -1))
    return SoundControls(30.0, np.full(frames, f0), np.full(frames, string),
                         np.full(frames, loudness), 0.4 * direction, note_on)


def envelope(y: np.ndarray, hop: int = SR // 100) -> np.ndarray:
    return np.array([np.sqrt(np.mean(y[i:i + hop] ** 2)) for i in range(0, y.size - hop, hop)])


def test_the_waveguide_is_a_voice_apart_from_the_old_two():
    assert VOICES == ("bowed", "helmholtz")
    assert "waveguide" in available_voices()


def test_deterministic_for_a_seed_and_different_across_seeds():
    c = long_note()
    a, b = render_audio(c, SR, "waveguide", 4), render_audio(c, SR, "waveguide", 4)
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, render_audio(c, SR, "waveguide", 5))
    assert a.size == round(len(c) * SR / 30) and np.all(np.abs(a) <= 1)


def test_the_fundamental_sounds_on_a_steady_note():
    y = render_audio(long_note(change=None), SR, "waveguide", 0).astype(np.float64)
    seg = y[int(0.3 * SR): int(1.9 * SR)]
    spectrum = np.abs(np.fft.rfft(seg * np.hanning(seg.size))) ** 2
    freqs = np.fft.rfftfreq(seg.size, 1 / SR)
    partial = [spectrum[np.abs(freqs - k * 164.8) < 5].sum() for k in range(1, 9)]
    between = [spectrum[np.abs(freqs - (k + 0.5) * 164.8) < 5].sum() for k in range(1, 8)]
    assert min(partial[:3]) > 30 * max(between)  # harmonic, not noise


def test_a_bow_change_is_a_dip_and_a_noisy_transient():
    """The bow turns at 1 s: the level falls while it slows through zero, and the share of
    energy above 4 kHz (the scrape before Helmholtz motion is caught again) rises."""
    y = render_audio(long_note(), SR, "waveguide", 0).astype(np.float64)
    env = envelope(y)
    high = envelope(sosfilt(butter(4, 4000 / (SR / 2), "high", output="sos"), y))
    steady = slice(50, 90)  # 0.5-0.9 s, 10-ms blocks
    around = slice(96, 112)
    assert env[around].min() < 0.7 * np.median(env[steady])
    assert (high / env)[around].max() > 2.0 * np.median((high / env)[steady])
    steady_after = slice(130, 170)
    assert np.median(env[steady_after]) > 0.7 * np.median(env[steady])  # it recovers


def test_silent_before_the_first_note_and_louder_when_played_louder():
    c = long_note(change=None)
    f0 = np.concatenate([np.zeros(15), c.f0_hz])
    quiet = SoundControls(30.0, f0, np.where(f0 > 0, 2, -1), np.where(f0 > 0, 0.6, 0.0),
                          np.where(f0 > 0, 0.4, 0.0), np.arange(f0.size) == 15)
    y = render_audio(quiet, SR, "waveguide", 0)
    assert np.abs(y[: int(0.45 * SR)]).max() < 1e-6
    levels = [np.sqrt(np.mean(render_audio(long_note(change=None, loudness=v), SR,
                                           "waveguide", 0) ** 2)) for v in (0.2, 0.5, 0.9)]
    assert levels[0] < levels[1] < levels[2]


@pytest.mark.xfail(reason="the model falls into multiple slipping (the string sounds its 2nd or "
                   "3rd harmonic) on some notes and seeds, so it is not a training voice yet",
                   strict=False)
@pytest.mark.parametrize("seed", (1, 2))
@pytest.mark.parametrize("f0,string", [(98.0, 1), (220.0, 3), (329.6, 3), (523.3, 3)])
def test_the_tracker_hears_the_note_in_the_middle_register(f0, string, seed):
    from elgar_phys.audio.f0 import PitchConfig, estimate_f0

    y = render_audio(long_note(f0, string, change=None), SR, "waveguide", seed)
    track = estimate_f0(y, SR, PitchConfig(method="crepe", model="tiny"))
    steady = track.f0_hz[8:-4]
    cents = 1200 * np.abs(np.log2(np.maximum(steady, 1.0) / f0))
    assert np.mean(cents < 50) > 0.9
