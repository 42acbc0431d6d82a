"""The lowest partial: a pitch track's octave and twelfth jumps on the lowest notes, undone.

A tracker met with a timbre it was not trained on may read a low note at its second or third
partial (E2 as E3, C2 as G3), where the fundamental is weak and the upper partials are strong.
A bowed string sounds every partial of its fundamental g, so if the track reads k·g, the
partials of g that are not partials of k·g (g, 3g, 5g, ... for k = 2) stand as peaks above the
spectrum between them; if the track is right, nothing is there. Only fundamentals the cello can
sound below A2 are considered: that is where trackers slip, and above it a candidate an octave
down is a note of its own more often than a missing fundamental.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import median_filter


@dataclass(frozen=True)
class SubharmonicConfig:
    divisors: tuple[int, ...] = (2, 3)  # an octave, a twelfth
    lowest_hz: float = 63.5  # C2, the open C string, less a quarter-tone
    highest_hz: float = 110.0  # A2: fundamentals above are not looked for
    window: int = 2048  # samples at the track's rate: partials of C2 stand apart
    fft_size: int = 8192
    partials: int = 10  # of the candidate fundamental, below `top_hz`
    top_hz: float = 3000.0
    # Median prominence (dB) of the candidate's own partials over the spectrum half-way to
    # their neighbours: no piece of the selection set moves at it, lower ones did (docs/check.md).
    prominence_db: float = 18.0
    smooth_frames: int = 5  # a decision holds for the median of its neighbours


def _spectra_db(samples: np.ndarray, centres: np.ndarray, config: SubharmonicConfig
                ) -> np.ndarray:
    half = config.window // 2
    padded = np.pad(np.asarray(samples, dtype=np.float32), (half, half))
    hann = np.hanning(config.window).astype(np.float32)
    out = np.empty((len(centres), config.fft_size // 2 + 1), dtype=np.float32)
    for start in range(0, len(centres), 128):
        rows = centres[start:start + 128]
        frames = padded[rows[:, None] + np.arange(config.window)[None, :]] * hann
        out[start:start + len(rows)] = 20.0 * np.log10(
            np.abs(np.fft.rfft(frames, config.fft_size, axis=1)) + 1e-7)
    return out


def _level_db(spectra: np.ndarray, hz: np.ndarray, bin_hz: float, spread: float) -> np.ndarray:
    """Each row's highest level within ±`spread` of `hz` (at least a bin either side)."""
    centre = hz / bin_hz
    reach = np.maximum(centre * spread, 1.0)
    lo = np.floor(centre - reach).astype(np.int64)
    hi = np.ceil(centre + reach).astype(np.int64)
    span = int((hi - lo).max()) + 1
    offsets = np.arange(span)[None, :]
    idx = np.clip(lo[:, None] + offsets, 0, spectra.shape[1] - 1)
    values = np.take_along_axis(spectra, idx, axis=1)
    return np.where(offsets <= (hi - lo)[:, None], values, -np.inf).max(axis=1)


def partial_prominence(spectra: np.ndarray, fundamental_hz: np.ndarray, divisor: int,
                       sample_rate: int, config: SubharmonicConfig = SubharmonicConfig()
                       ) -> np.ndarray:
    """(N,) median prominence (dB) of the partials of `fundamental_hz` that are not partials
    of `divisor` times it, each over the mean level half-way to its neighbours."""
    bin_hz = sample_rate / config.fft_size
    rows = []
    for m in range(1, config.partials + 1):
        if m % divisor == 0:
            continue
        hz = m * fundamental_hz
        peak = _level_db(spectra, hz, bin_hz, 0.02)
        between = 0.5 * (_level_db(spectra, hz - fundamental_hz / 2, bin_hz, 0.005)
                         + _level_db(spectra, hz + fundamental_hz / 2, bin_hz, 0.005))
        rows.append(np.where(hz < config.top_hz, peak - between, np.nan))
    return np.nanmedian(np.stack(rows), axis=0)


def correct_subharmonics(samples: np.ndarray, sample_rate: int, centres: np.ndarray,
                         f0_hz: np.ndarray, voiced: np.ndarray,
                         config: SubharmonicConfig = SubharmonicConfig()) -> np.ndarray:
    """f0 with each voiced frame read at a partial of a low note moved down to the note."""
    f0 = np.asarray(f0_hz, dtype=np.float64)
    divisors = sorted(config.divisors)
    candidates = {d: voiced & (f0 / d >= config.lowest_hz) & (f0 / d <= config.highest_hz)
                  for d in divisors}
    looked_at = np.logical_or.reduce(list(candidates.values()))
    if not looked_at.any():
        return f0.copy()
    # One spectrum per frame however many divisors look at it; row_of maps frames to rows.
    spectra = _spectra_db(samples, centres[looked_at], config)
    row_of = np.cumsum(looked_at) - 1
    out = f0.copy()
    for divisor in divisors:
        candidate = candidates[divisor]
        if not candidate.any():
            continue
        low = f0 / divisor
        evidence = np.full(len(f0), -np.inf)
        evidence[candidate] = partial_prominence(spectra[row_of[candidate]], low[candidate],
                                                 divisor, sample_rate, config)
        found = (evidence >= config.prominence_db).astype(np.int8)
        if config.smooth_frames > 1:
            found = median_filter(found, size=config.smooth_frames, mode="nearest")
        out = np.where(candidate & (found > 0), low, out)
    return out
