"""Harmonic salience of CREPE's pitch activations, for a cello's low notes and rooms.

CREPE spreads its belief over one note's partials when the sound is unlike its training
material: a sampled cello's C2 splits between 65 Hz and its fifth partial (E4), a G2 in a room
is read an octave down at 49 Hz, below any note the instrument has. Each frame's activations
are therefore read as evidence for fundamentals: a bin's salience is its own activation plus a
share of the activations at its harmonics, where the bin itself carries some belief (so that a
subharmonic of a clear note, with none of its own, gains nothing), and a reading below the
instrument's lowest note is moved up an octave. The Viterbi path and the voicing then run on
the salience, so a note whose belief is split is tracked and voiced as one.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class SalienceConfig:
    harmonics: int = 5  # partials 2..harmonics lend to their fundamental
    share: float = 0.7  # of each partial's activation
    min_activation: float = 0.1  # a fundamental must carry this much belief of its own
    fold_below_hz: float = 60.0  # readings below this move up an octave (the cello: C2 65 Hz)


def harmonic_salience(acts: np.ndarray, bin_hz: np.ndarray,
                      config: SalienceConfig = SalienceConfig()) -> np.ndarray:
    """(T, B) salience in [0, 1] of (T, B) activations on bins of frequency `bin_hz`."""
    a = np.array(acts, dtype=np.float32)
    per_bin = np.log2(bin_hz[1] / bin_hz[0])  # octaves: the bins are evenly spaced in pitch

    def bins(ratio: float) -> int:
        return int(round(np.log2(ratio) / per_bin))

    octave = bins(2.0)
    low = np.flatnonzero(bin_hz < config.fold_below_hz)
    low = low[low + octave < a.shape[1]]
    a[:, low + octave] = np.maximum(a[:, low + octave], a[:, low])
    a[:, bin_hz < config.fold_below_hz] = 0.0
    salience = a.copy()
    for k in range(2, config.harmonics + 1):
        h = bins(float(k))
        if h < a.shape[1]:
            salience[:, :-h] += config.share * a[:, h:]
    salience = np.where(a >= config.min_activation, salience, a)
    return np.minimum(salience, 1.0)
