"""Two cello voices of different construction, so that audio models see more than one timbre.

"bowed": spectral (additive) model. Every 10 ms the harmonic amplitudes are set from the
dynamic, the bow speed and the attack state (spectral slope, bow-position notches, string
roll-off), given sawtooth-like phases, multiplied by the body's complex response at each
harmonic, and written into one band-limited period (a wavetable, by inverse FFT); the
fundamental's phase reads the tables out, crossfading between neighbouring ones. Vibrato
therefore sweeps the harmonics across the body resonances and their levels move, as on a real
cello. Bow noise (band-passed noise, pulsed at the fundamental as the string slips) and a
scratchy, rough onset are added.

"helmholtz": time-domain physical sketch. Helmholtz motion of a bowed string drives the
bridge with a sawtooth force whose polarity follows the bow direction and whose corner is
rounded more at soft dynamics; it is synthesised band-limited (polyBLEP at twice the rate),
gets friction noise during each slip, a period-doubled, jittery pre-Helmholtz onset, and is
filtered by the cello body's modal impulse response (elgar_phys.synth.body), so the body rings
after the bow stops.

Both read the same interpretation of the controls (elgar_phys.synth.expression) with their own
settings and random streams.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
import scipy.fft
from scipy.signal import butter, lfilter, oaconvolve, resample_poly, sosfilt

from elgar_phys.synth.body_resonance import (
    INSTRUMENTS,
    ResonanceConfig,
    body_impulse_response,
    body_response,
)
from elgar_phys.synth.expression import (
    ExpressionConfig,
    performance_curves,
    smooth_noise,
    upsample,
)


@lru_cache(maxsize=32)
def _band_pass(sr: int, lo_hz: float, hi_hz: float) -> tuple[np.ndarray, float]:
    """Second-order Butterworth band-pass (clamped below Nyquist) and its rms gain on white
    noise, approximately."""
    hi = min(hi_hz, 0.45 * sr)
    sos = butter(2, [lo_hz / (sr / 2), hi / (sr / 2)], "bandpass", output="sos")
    return sos, float(np.sqrt(max((hi - lo_hz) / (sr / 2), 1e-3)))


def _band_noise(rng: np.random.Generator, n: int, sr: int, lo_hz: float, hi_hz: float
                ) -> np.ndarray:
    """White noise band-passed to [lo_hz, hi_hz], ~unit rms."""
    sos, gain = _band_pass(sr, lo_hz, hi_hz)
    return sosfilt(sos, rng.standard_normal(n)) / gain


# ---------------------------------------------------------------------------------------------
# "bowed": spectral model


@dataclass(frozen=True)
class BowedConfig:
    expression: ExpressionConfig = field(default_factory=ExpressionConfig)
    # A darker, warmer instrument than the helmholtz voice's.
    # Its direct radiation reaches lower, so the C string's fundamental is not lost under the
    # third harmonic on the T1 mode (trackers then report the twelfth).
    body: ResonanceConfig = ResonanceConfig(bridge_hill=(1900.0, 2.0, 0.7), lowpass_hz=3800.0,
                                  dense_level=0.3, floor_level=0.45, floor_highpass_hz=45.0)
    table_size: int = 1024  # samples per wavetable period (>= 7 per cycle of the top harmonic)
    hop_s: float = 0.01  # wavetable update interval
    chunk_hops: int = 256  # tables built at once (bounds memory on long clips)
    max_harmonic_hz: float = 10000.0
    nyquist_margin: float = 0.9  # harmonics fade out between 0.8 and 0.9 of Nyquist
    # Amplitude of harmonic k ~ k^-slope (near 1/k, the Helmholtz sawtooth): steeper at pp,
    # flatter at ff; above the string's roll-off (lower at pp) a further -12 dB/octave.
    slope_pp: float = 1.25
    slope_ff: float = 0.9
    speed_darkening: float = 0.3  # slope added for a fast, light bow (toward flautando)
    attack_brightening: float = 0.35  # slope removed at a fresh attack (scratchy onset)
    slope_min: float = 0.8
    # Bow-bridge distance as a fraction of the string: further at pp, closer at ff. Harmonics
    # near multiples of 1/beta are weak (only partly: the bow hair has a width, and the
    # Helmholtz corner is not perfectly sharp).
    bow_position_pp: float = 0.15
    bow_position_ff: float = 0.07
    comb_depth: float = 0.6
    comb_width: float = 0.8  # harmonics
    # Roll-off of the heavier wound lower strings is lower (C G D A); x0.35 at loudness 0,
    # x1.25 at 1.
    string_rolloff_hz: tuple[float, float, float, float] = (2600.0, 3200.0, 3900.0, 4600.0)
    low_shelf_gain: float = 0.8  # +5 dB toward 0 Hz, +4 dB at C2, +1.3 dB at 200 Hz
    low_shelf_hz: float = 100.0
    shimmer: float = 0.05  # slow random variation of each harmonic's level
    phase_scatter: float = 0.3  # radians, of the source harmonics' phases
    bow_noise: float = 0.015
    attack_noise: float = 0.35
    roughness: float = 0.35  # amplitude jitter depth during the onset
    gain: float = 0.12
    polarity: bool = True  # the waveform flips sign with the bow direction (as in "helmholtz")


def _harmonic_amplitudes(f0: np.ndarray, loud: np.ndarray, speed: np.ndarray,
                         attack: np.ndarray, string: np.ndarray, k: np.ndarray, sr: int,
                         body: tuple[np.ndarray, np.ndarray], shimmer: np.ndarray,
                         config: BowedConfig) -> np.ndarray:
    """(H, K) complex harmonic amplitudes at the table hops: the source's magnitudes times the
    body's complex response (its phase included, as the bridge force is filtered by it)."""
    freq = f0[:, None] * k[None, :]
    slope = (config.slope_pp + (config.slope_ff - config.slope_pp) * loud
             + config.speed_darkening * np.clip(speed / 0.8, 0, 1)
             - config.attack_brightening * attack)
    amp = k[None, :] ** -np.maximum(slope, config.slope_min)[:, None]
    beta = config.bow_position_pp + (config.bow_position_ff - config.bow_position_pp) * loud
    # Notches around harmonics n / beta (n >= 1) only: the low harmonics of the bridge force do
    # not depend on the bow position.
    x = k[None, :] * beta[:, None]
    nearest = np.maximum(np.round(x), 1.0)
    miss = (x - nearest) / beta[:, None]  # in harmonics
    amp *= 1 - config.comb_depth * np.exp(-0.5 * (miss / config.comb_width) ** 2)
    rolloff = np.asarray(config.string_rolloff_hz)[string] * (0.35 + 0.9 * loud + attack)
    amp /= np.sqrt(1 + (freq / rolloff[:, None]) ** 4)
    # A close microphone's proximity effect lifts the lowest octave (low shelf).
    amp *= 1 + config.low_shelf_gain / (1 + (freq / config.low_shelf_hz) ** 2)
    response, grid = body  # a uniform grid from 0 Hz: interpolate by index, not by search
    pos = np.minimum(freq / grid[1], response.size - 1.001)
    i = pos.astype(np.int64)
    amp = amp * (response[i] + (pos - i) * (response[i + 1] - response[i]))
    top = min(config.max_harmonic_hz, config.nyquist_margin * sr / 2)
    amp *= np.clip((top - freq) / (0.1 * top), 0, 1)
    return amp * shimmer


def render_bowed(controls, sr: int, seed: int, config: BowedConfig | None = None) -> np.ndarray:
    """The spectral voice; float64 samples (unclipped)."""
    config = config or BowedConfig()
    rng = np.random.default_rng([seed, 1])
    curves = performance_curves(controls, sr, rng, config.expression)
    n = len(curves)
    body = body_response(sr, int(rng.integers(INSTRUMENTS)), config.body)
    hop = max(1, int(round(config.hop_s * sr)))
    size = config.table_size
    n_harm = int(min(config.max_harmonic_hz, sr / 2) // 55.0)
    k = np.arange(1, n_harm + 1, dtype=np.float64)
    # Sawtooth-like source phases (all sines), slightly scattered.
    rotation = np.exp(1j * (-np.pi / 2 + config.phase_scatter * rng.standard_normal(n_harm)))
    rotation *= size / 2
    n_hops = n // hop + 2
    at = np.minimum(np.round(np.arange(n_hops) * hop / curves.decimation).astype(np.int64),
                    curves.f0_hz.size - 1)  # control-rate index of each table
    # Shimmer: AR(1) noise along the hops per harmonic, made chunk by chunk (state carried) so
    # long clips do not hold it whole.
    shimmer_state = np.zeros((1, n_harm))
    shimmer_rows = np.zeros((0, n_harm))
    harmonic = np.zeros(n)
    cycle = (curves.phase / (2 * np.pi)) % 1.0 * size
    for j0 in range(0, n_hops - 1, config.chunk_hops):
        j1 = min(j0 + config.chunk_hops + 1, n_hops)  # one extra table to crossfade into
        fresh, shimmer_state = lfilter([0.1], [1, -0.9],
                                       rng.standard_normal((j1 - j0 - len(shimmer_rows), n_harm)),
                                       axis=0, zi=shimmer_state)
        shimmer_rows = np.concatenate([shimmer_rows, fresh])  # rows j0 .. j1-1
        sel = at[j0:j1]
        amp = _harmonic_amplitudes(curves.f0_hz[sel], curves.loudness[sel], curves.speed[sel],
                                   curves.attack[sel], curves.string[sel], k, sr, body,
                                   1 + config.shimmer / 0.23 * shimmer_rows, config)
        shimmer_rows = shimmer_rows[-1:]  # the next chunk starts at this one's last table
        spectrum = np.zeros((j1 - j0, size // 2 + 1), dtype=np.complex64)
        spectrum[:, 1:n_harm + 1] = amp * rotation
        tables = scipy.fft.irfft(spectrum, size, axis=1)
        tables = np.concatenate([tables, tables[:, :1]], axis=1).ravel()  # wrap column
        s0, s1 = j0 * hop, min((j1 - 1) * hop, n)
        if s0 >= s1:
            break
        pos = cycle[s0:s1]
        i = np.minimum(pos.astype(np.int64), size - 1)
        frac = (pos - i).astype(np.float32)
        rel = np.arange(s0, s1) - s0
        row = rel // hop
        w = ((rel % hop) / hop).astype(np.float32)
        base0 = row * (size + 1) + i
        base1 = base0 + (size + 1)
        a = tables[base0] + frac * (tables[base0 + 1] - tables[base0])
        b = tables[base1] + frac * (tables[base1 + 1] - tables[base1])
        harmonic[s0:s1] = a + w * (b - a)

    # Gains at the control rate, interpolated once each.
    env = curves.envelope
    rough = curves.audio(env * config.roughness * curves.attack)
    bow_gain = curves.audio(env * config.bow_noise * (1.4 - curves.loudness)
                            * np.clip(0.3 + curves.speed / 0.4, 0, 2))
    onset_gain = curves.audio(env * config.attack_noise * (curves.attack + 0.3 * curves.legato))
    # The waveform's polarity follows the bow direction, as the Helmholtz corner's travel
    # reverses with the bow; the sign crosses zero smoothly at a bow change. The phases above
    # make a falling sawtooth, the helmholtz voice's down-bow force a rising one: the minus
    # keeps one convention for both voices.
    if config.polarity:
        harmonic *= -curves.audio(curves.bow_sign)
    out = harmonic * (curves.audio(env) + rough * smooth_noise(rng, n, sr, 120.0))
    # Bow noise pulses with the slips, once per period (cycle 0 = the table's start).
    pulse = 1 + 0.7 * np.cos(cycle * (2 * np.pi / size))
    out += _band_noise(rng, n, sr, 900.0, 6500.0) * pulse * bow_gain
    out += _band_noise(rng, n, sr, 300.0, 7000.0) * onset_gain
    return config.gain * out


# ---------------------------------------------------------------------------------------------
# "helmholtz": band-limited sawtooth through a modal body


def _helmholtz_expression() -> ExpressionConfig:
    return ExpressionConfig(vibrato_rate_hz=(4.8, 6.0), vibrato_depth_cents=(14.0, 24.0),
                            vibrato_delay_s=(0.15, 0.35), attack_cents=(3.0, 9.0),
                            attack_pitch_s=0.05, rise_s=0.03, transient_s=0.06,
                            release_s=0.06, open_release_s=0.3, bow_change_dip=0.4)


@dataclass(frozen=True)
class HelmholtzConfig:
    expression: ExpressionConfig = field(default_factory=_helmholtz_expression)
    # A brighter instrument, with a stronger bridge hill and more irregular upper modes.
    body: ResonanceConfig = ResonanceConfig(bridge_hill=(2500.0, 2.5, 1.4), lowpass_hz=6000.0,
                                  dense_level=0.6, floor_level=0.2)
    oversample: int = 2
    corner_hz: float = 650.0  # the soft-dynamic corner rounding (one-pole low-pass)
    brightness_pp: float = 0.15  # share of the unrounded sawtooth at pp ...
    brightness_ff: float = 1.0  # ... and at ff
    slip_fraction: float = 0.12  # part of each period the string slips under the bow
    slip_noise: float = 0.04
    attack_noise: float = 0.25
    period_doubling: float = 0.4  # alternate-period level difference at the onset
    phase_jitter_rad: float = 0.5  # period jitter at the onset
    gain: float = 0.27


def _polyblep_saw(cycle: np.ndarray, dt: np.ndarray) -> np.ndarray:
    """Band-limited rising sawtooth in [-1, 1] of phase fraction `cycle`, increment `dt`.

    The polyBLEP residual is applied only to the samples next to each drop.
    """
    saw = 2 * cycle - 1
    lo = np.flatnonzero(cycle < dt)
    x = cycle[lo] / dt[lo]
    saw[lo] -= 2 * x - x * x - 1
    hi = np.flatnonzero(cycle > 1 - dt)
    y = (cycle[hi] - 1) / dt[hi]
    saw[hi] -= y * y + 2 * y + 1
    return saw


def _bridge_force(phase: np.ndarray, f0: np.ndarray, sr: int, up: int) -> np.ndarray:
    """The sawtooth bridge force at sr, rendered at up · sr (phase linearly interpolated) and
    decimated."""
    if up > 1:
        phase = upsample(phase, up, phase.size * up)
        f0 = np.repeat(f0, up)
    turns = phase / (2 * np.pi)
    saw = _polyblep_saw(turns - np.floor(turns), np.maximum(f0 / (sr * up), 1e-9))
    return resample_poly(saw, 1, up) if up > 1 else saw


def render_helmholtz(controls, sr: int, seed: int,
                     config: HelmholtzConfig | None = None) -> np.ndarray:
    """The time-domain voice; float64 samples (unclipped)."""
    config = config or HelmholtzConfig()
    rng = np.random.default_rng([seed, 2])
    curves = performance_curves(controls, sr, rng, config.expression)
    n = len(curves)
    ir = body_impulse_response(sr, int(rng.integers(INSTRUMENTS)), config.body)
    rate = sr / curves.decimation
    attack, env = curves.attack, curves.envelope
    # Period jitter at the onset, before Helmholtz motion settles.
    jitter = config.phase_jitter_rad * attack * smooth_noise(rng, attack.size, rate, 150.0)
    phase = curves.phase + curves.audio(jitter)
    saw = _bridge_force(phase, curves.audio(curves.f0_hz), sr, config.oversample)
    a = float(np.exp(-2 * np.pi * config.corner_hz / sr))
    rounded = lfilter([1 - a], [1, -a], saw)
    bright = np.clip(config.brightness_pp + (config.brightness_ff - config.brightness_pp)
                     * curves.loudness + 0.5 * attack, 0, 1.2)
    force = rounded + curves.audio(bright) * (saw - rounded)
    # Polarity follows the bow direction; at the onset alternate periods differ in level
    # (period doubling, a raucous start).
    turns = phase / (2 * np.pi)
    periods = np.floor(turns)
    cycle = turns - periods
    alternate = 2.0 * (periods % 2) - 1
    level = env * curves.bow_sign
    force *= curves.audio(level) + curves.audio(level * config.period_doubling * attack) \
        * alternate
    # Friction noise while the string slips under the bow (a window at the start of each
    # period, where the sawtooth drops), louder for a faster bow.
    slip = np.maximum(1 - cycle / config.slip_fraction, 0) + np.maximum(
        (cycle - 1) / config.slip_fraction + 1, 0)
    slip_gain = curves.audio(env * config.slip_noise * (0.5 + curves.speed / 0.3))
    force += rng.standard_normal(n) * slip * slip_gain
    force += _band_noise(rng, n, sr, 200.0, 7000.0) * curves.audio(
        env * config.attack_noise * attack)
    return config.gain * oaconvolve(force, ir)[:n]


def render_voice(controls, sr: int, voice: str, seed: int) -> np.ndarray:
    if voice == "bowed":
        return render_bowed(controls, sr, seed)
    if voice == "helmholtz":
        return render_helmholtz(controls, sr, seed)
    raise ValueError(f"unknown numpy voice {voice!r}")
