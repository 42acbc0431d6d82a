"""The harmonic salience decoder: split beliefs are read as one note, subharmonics gain nothing."""

import numpy as np
import pytest

from elgar_phys.audio.f0 import (
    CREPE_BINS,
    CREPE_CENTS_OFFSET,
    CREPE_CENTS_PER_BIN,
    PitchConfig,
    track_from_activations,
)
from elgar_phys.audio.salience import harmonic_salience
from elgar_phys.core.pitch import cents

BIN_HZ = 10.0 * 2.0 ** ((CREPE_CENTS_OFFSET + CREPE_CENTS_PER_BIN * np.arange(CREPE_BINS)) / 1200)
FRAMES = 30


def bin_of(hz: float) -> int:
    return int(np.argmin(np.abs(np.log2(BIN_HZ / hz))))


def activations(peaks: dict[float, float]) -> np.ndarray:
    """(FRAMES, 360) activations with a peak of the given height at each frequency."""
    acts = np.full((FRAMES, CREPE_BINS), 1e-3, np.float32)
    for hz, height in peaks.items():
        b = bin_of(hz)
        acts[:, b] = height
        acts[:, b - 1] = acts[:, b + 1] = 0.5 * height
    return acts


def track(acts: np.ndarray, decoder: str):
    sr, fps = 16000, 30.0
    t = np.arange(int(FRAMES / fps * sr)) / sr
    loud = (0.3 * np.sin(2 * np.pi * 220.0 * t)).astype(np.float32)  # passes the silence gate
    config = PitchConfig(fps=fps, decoder=decoder, subharmonic_check=False)
    return track_from_activations(acts, loud, config)


def test_a_low_note_split_with_its_fifth_partial_is_tracked_and_voiced():
    c2, e4 = 65.41, 5 * 65.41
    acts = activations({c2: 0.3, e4: 0.45})
    plain = track(acts, "viterbi")
    assert not np.any(plain.voiced & (np.abs(cents(plain.f0_hz, c2)) < 50))
    heard = track(acts, "harmonic")
    assert heard.voiced.all()
    assert np.all(np.abs(cents(heard.f0_hz, c2)) < 50)


def test_a_reading_below_the_lowest_string_moves_up_an_octave():
    g2 = 98.0
    heard = track(activations({g2 / 2: 0.8}), "harmonic")
    assert heard.voiced.all()
    assert np.all(np.abs(cents(heard.f0_hz, g2)) < 50)
    assert not track(activations({g2 / 2: 0.8}), "viterbi").voiced.any()


@pytest.mark.parametrize("note", [196.0, 440.0, 880.0])
def test_a_clear_note_keeps_its_pitch(note):
    heard = track(activations({note: 0.9}), "harmonic")
    assert heard.voiced.all()
    assert np.all(np.abs(cents(heard.f0_hz, note)) < 20)


def test_salience_is_a_belief():
    rng = np.random.default_rng(0)
    acts = rng.uniform(0, 1, (50, CREPE_BINS)).astype(np.float32)
    s = harmonic_salience(acts, BIN_HZ)
    assert s.shape == acts.shape
    assert s.min() >= 0.0 and s.max() <= 1.0
    assert np.all(s[:, BIN_HZ < 60.0] == 0.0)
