"""A modal model of the cello body: the filter between the string's force on the bridge and the
radiated sound.

The body is a sum of damped second-order resonators (modes). The low modes follow published
cello modal analyses (approximate; individual instruments differ by ~5-10 %): the main air
(Helmholtz cavity) mode A0 near 100 Hz, the first corpus (wood) modes near 170-220 Hz, further
corpus and air modes between ~300 and 600 Hz (Fletcher & Rossing, "The Physics of Musical
Instruments", 2nd ed., ch. 10; Bynum & Rossing's holographic cello studies). Above ~600 Hz the
modes overlap; they are drawn at random around a broad "bridge hill" (the bridge's rocking
resonances, near 2-2.5 kHz for a cello) with random signs, which gives the irregular peaks and
notches of measured responses. Radiation falls off above ~5 kHz and below A0.

Each instrument number is a slightly different cello (mode frequencies and levels vary); voices
draw one of INSTRUMENTS from their seed, so the responses are computed once per process.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy.signal import butter, sosfilt

# (frequency Hz, quality factor, relative level): the well-separated low modes.
LOW_MODES = (
    (100.0, 20.0, 0.9),  # A0: air pumping through the f-holes
    (172.0, 24.0, 0.5),  # A1 / first corpus mode region
    (198.0, 22.0, 1.0),  # T1-like main top-plate (wood) mode
    (222.0, 26.0, 0.7),  # corpus bending (B1-)
    (300.0, 20.0, 0.8),  # corpus bending (B1+)
    (385.0, 20.0, 0.6),
    (460.0, 18.0, 0.7),
    (560.0, 18.0, 0.5),
)
INSTRUMENTS = 32


@dataclass(frozen=True)
class ResonanceConfig:
    frequency_spread: float = 0.04  # log-normal sigma of the low-mode frequencies (instrument)
    level_spread_db: float = 2.0  # of the low-mode levels
    dense_modes: int = 48  # random modes between dense_band
    dense_band_hz: tuple[float, float] = (600.0, 6000.0)
    dense_q: tuple[float, float] = (25.0, 60.0)
    dense_level: float = 0.45  # relative to the bridge-hill trend
    floor_level: float = 0.25  # direct, non-resonant radiation
    # The bridge hill: a broad, heavily damped resonance (frequency Hz, quality factor, level).
    bridge_hill: tuple[float, float, float] = (2200.0, 2.2, 1.1)
    floor_highpass_hz: float = 70.0
    lowpass_hz: float = 5000.0  # radiation / string damping roll-off
    ir_seconds: float = 0.5


def _resonator_ir(t: np.ndarray, f_hz: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Impulse responses (M, N) of unit-peak band-pass modes (ω/Q)s / (s² + (ω/Q)s + ω²)."""
    w = 2 * np.pi * f_hz[:, None]
    alpha = w / (2 * q[:, None])
    wd = w * np.sqrt(1 - 1 / (4 * q[:, None] ** 2))
    return (w / q[:, None]) * np.exp(-alpha * t) * (np.cos(wd * t) - alpha / wd * np.sin(wd * t))


@lru_cache(maxsize=2 * INSTRUMENTS)
def body_impulse_response(sr: int, instrument: int,
                          config: ResonanceConfig = ResonanceConfig()) -> np.ndarray:
    """The body's impulse response at `sr` (impulse-invariant modes), normalised so that its
    magnitude response averages 1 (in log) over 100 Hz - 4 kHz."""
    rng = np.random.default_rng([instrument, 0xB0D7])
    nyquist = sr / 2
    f, q, g = (np.array(col) for col in zip(*LOW_MODES, strict=True))
    f = f * np.exp(config.frequency_spread * rng.standard_normal(f.size))
    g = g * 10 ** (config.level_spread_db * rng.standard_normal(g.size) / 20)
    lo, hi = config.dense_band_hz
    fd = np.exp(rng.uniform(np.log(lo), np.log(min(hi, 0.9 * nyquist)), config.dense_modes))
    qd = rng.uniform(*config.dense_q, config.dense_modes)
    hill_f, hill_q, hill_g = config.bridge_hill
    hill_f *= np.exp(config.frequency_spread * rng.standard_normal())
    x = fd / hill_f  # dense levels follow the hill's band-pass trend
    trend = (x / hill_q) / np.sqrt((1 - x * x) ** 2 + (x / hill_q) ** 2)
    gd = config.dense_level * (0.5 + trend) * rng.lognormal(0, 0.5, config.dense_modes)
    gd *= rng.choice([-1.0, 1.0], config.dense_modes)
    freqs = np.concatenate([f, fd, [hill_f]])
    qs = np.concatenate([q, qd, [hill_q]])
    gains = np.concatenate([g, gd, [hill_g]])
    keep = freqs < 0.95 * nyquist
    n = int(config.ir_seconds * sr)
    t = np.arange(n) / sr
    ir = gains[keep] @ _resonator_ir(t, freqs[keep], qs[keep]) / sr
    floor = np.zeros(n)
    floor[0] = config.floor_level
    floor = sosfilt(butter(2, config.floor_highpass_hz / nyquist, "highpass", output="sos"), floor)
    ir = sosfilt(butter(2, min(config.lowpass_hz / nyquist, 0.95), output="sos"), ir + floor)
    magnitude = np.abs(np.fft.rfft(ir, 1 << 15))
    freq = np.fft.rfftfreq(1 << 15, 1 / sr)
    band = (freq >= 100) & (freq <= 4000)
    ir /= np.exp(np.mean(np.log(magnitude[band] + 1e-12)))
    ir.setflags(write=False)
    return ir


@lru_cache(maxsize=2 * INSTRUMENTS)
def body_response(sr: int, instrument: int, config: ResonanceConfig = ResonanceConfig()
                  ) -> tuple[np.ndarray, np.ndarray]:
    """(complex frequency response, uniform frequency grid Hz from 0) of
    body_impulse_response(sr, instrument, config)."""
    ir = body_impulse_response(sr, instrument, config)
    n_fft = 1 << max(15, int(np.ceil(np.log2(ir.size))))
    response, freq = np.fft.rfft(ir, n_fft), np.fft.rfftfreq(n_fft, 1 / sr)
    response.setflags(write=False)
    freq.setflags(write=False)
    return response, freq
