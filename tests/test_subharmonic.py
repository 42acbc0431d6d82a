"""Low notes read at a partial are moved down to the note; notes read right stay."""

from __future__ import annotations

import numpy as np
import pytest

from elgar_phys.audio.subharmonic import correct_subharmonics

SR, FPS = 16000, 30.0


def _tone(f0: float, seconds: float = 1.5, weak_partials: tuple[int, ...] = ()) -> np.ndarray:
    """A bowed-string-like tone: every partial at 1/m, those in `weak_partials` 40 dB down,
    with a little noise."""
    t = np.arange(int(seconds * SR)) / SR
    out = np.zeros_like(t)
    for m in range(1, int(4000 / f0)):
        gain = (0.01 if m in weak_partials else 1.0) / m
        out += gain * np.sin(2 * np.pi * m * f0 * t + 0.3 * m)
    rng = np.random.default_rng(0)
    return (0.1 * out / np.abs(out).max() + 1e-4 * rng.standard_normal(t.size)).astype(np.float32)


def _centres(samples: np.ndarray) -> np.ndarray:
    return np.round(np.arange(int(samples.size / SR * FPS)) * SR / FPS).astype(np.int64)


@pytest.mark.parametrize(("note_hz", "divisor"), [(82.41, 2), (65.41, 3), (98.0, 2)])
def test_a_low_note_read_at_a_partial_comes_down(note_hz: float, divisor: int) -> None:
    samples = _tone(note_hz, weak_partials=(1,))  # the fundamental nearly gone
    centres = _centres(samples)
    tracked = np.full(len(centres), divisor * note_hz)
    voiced = np.ones(len(centres), dtype=bool)
    out = correct_subharmonics(samples, SR, centres, tracked, voiced)
    assert np.allclose(out[3:-3], note_hz)


@pytest.mark.parametrize("note_hz", [130.81, 164.81, 196.0, 293.66])
def test_a_note_read_right_stays(note_hz: float) -> None:
    samples = _tone(note_hz)
    centres = _centres(samples)
    tracked = np.full(len(centres), note_hz)
    out = correct_subharmonics(samples, SR, centres, tracked, np.ones(len(centres), dtype=bool))
    assert np.array_equal(out, tracked)


def test_unvoiced_frames_and_high_notes_are_not_looked_at() -> None:
    samples = _tone(82.41, weak_partials=(1,))
    centres = _centres(samples)
    tracked = np.full(len(centres), 2 * 82.41)
    voiced = np.zeros(len(centres), dtype=bool)
    assert np.array_equal(correct_subharmonics(samples, SR, centres, tracked, voiced), tracked)
    high = _tone(440.0, weak_partials=(1,))
    tracked = np.full(len(_centres(high)), 880.0)
    assert np.array_equal(correct_subharmonics(high, SR, _centres(high), tracked,
                                               np.ones(len(tracked), dtype=bool)), tracked)
