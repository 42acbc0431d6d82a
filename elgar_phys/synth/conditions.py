"""Recording conditions: the room, microphone and chain between a cello and a file.

A voice renders the instrument dry, at the player's ear. A user's recording has been through a
room (reverberation), a microphone at some distance (less direct sound, darker, coloured), a
preamp and maybe a compressor, a noise floor, a level set by whoever recorded it, a lossy codec
that cut the top octave, and perhaps a lower sample rate. `draw_conditions` draws one such chain
from seeded ranges; `apply_conditions` runs audio through it. The result has the input's length
and no latency (the direct sound stays where it was), so sound and motion still agree frame for
frame, and it is a pure function of the audio and the conditions.
"""

from __future__ import annotations

from dataclasses import Field, dataclass
from typing import Any

import numpy as np
from scipy.signal import (
    butter,
    filtfilt,
    lfilter,
    oaconvolve,
    resample_poly,
    sosfilt,
    sosfiltfilt,
)

from elgar_phys.core.config import ConfigDict

# Capture rates a recording may have passed through; those under the working rate band-limit it.
CAPTURE_RATES = (8000, 11025, 16000, 22050, 32000, 44100, 48000)


@dataclass(frozen=True)
class RecordingConditions(ConfigDict):
    """One recording chain; every field is a plain number, so it writes to JSON per clip (and
    from_dict refuses anything but a finite number)."""

    seed: int = 0  # the room's own noise (its impulse response)
    rt60_s: float = 0.0  # reverberation time; 0: a dry room
    direct_to_reverb_db: float = 20.0  # falls as the microphone moves away
    predelay_s: float = 0.01  # direct sound to the first reflections
    air_cutoff_hz: float = 20000.0  # distance and the microphone's own roll-off
    tilt_db_per_octave: float = 0.0  # microphone colour around 1 kHz
    low_cut_hz: float = 20.0  # rumble filter / small-diaphragm bass loss
    peak_hz: float = 1000.0  # one resonance of the microphone or the room
    peak_db: float = 0.0
    peak_q: float = 1.0
    compressor_threshold_db: float = 0.0  # relative to the peak; 0: no compression
    compressor_ratio: float = 1.0
    codec_cutoff_hz: float = 0.0  # lossy-codec band limit; 0: none
    capture_rate_hz: int = 0  # the rate it was recorded at; 0: the working rate
    peak_dbfs: float = -3.0  # the level it was recorded at
    noise_floor_dbfs: float = -120.0  # RMS of the noise added after the level
    noise_tilt_db_per_octave: float = -3.0  # -3: pink, 0: white
    hum_dbfs: float = -120.0  # mains hum and its harmonics
    hum_hz: float = 50.0

    @classmethod
    def _field_from_json(cls, f: Field, value: Any) -> Any:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ValueError(f"recording condition {f.name} must be a number, not {value!r}")
        if not np.isfinite(value):
            raise ValueError(f"recording condition {f.name} must be finite, not {value!r}")
        return int(value) if f.type in ("int", int) else float(value)


@dataclass(frozen=True)
class ConditionsConfig:
    """Ranges the conditions are drawn from (uniform unless noted); the defaults span a close
    dry studio microphone to a distant one in a hall, a phone in a room and a compressed,
    band-limited stream."""

    p_dry: float = 0.15  # no room at all (a close microphone in a dead booth)
    rt60_s: tuple[float, float] = (0.2, 2.5)
    direct_to_reverb_db: tuple[float, float] = (-3.0, 18.0)
    predelay_s: tuple[float, float] = (0.003, 0.03)
    air_cutoff_hz: tuple[float, float] = (5000.0, 20000.0)  # log-uniform
    tilt_db_per_octave: tuple[float, float] = (-3.0, 2.0)
    low_cut_hz: tuple[float, float] = (20.0, 100.0)  # log-uniform
    peak_hz: tuple[float, float] = (150.0, 5000.0)  # log-uniform
    peak_db: tuple[float, float] = (-8.0, 8.0)
    peak_q: tuple[float, float] = (0.5, 3.0)
    p_compressor: float = 0.4
    compressor_threshold_db: tuple[float, float] = (-30.0, -8.0)
    compressor_ratio: tuple[float, float] = (1.5, 8.0)
    p_codec: float = 0.3
    codec_cutoff_hz: tuple[float, float] = (3500.0, 7500.0)
    p_capture_rate: float = 0.3
    peak_dbfs: tuple[float, float] = (-24.0, -1.0)
    noise_floor_dbfs: tuple[float, float] = (-80.0, -30.0)
    # The noise stays at least this far under the peak: a recording with less headroom than
    # that is not one anybody would hand over as the music.
    min_peak_to_noise_db: float = 30.0
    noise_tilt_db_per_octave: tuple[float, float] = (-6.0, 0.0)
    p_hum: float = 0.2
    hum_dbfs: tuple[float, float] = (-70.0, -40.0)


def _uniform(rng: np.random.Generator, span: tuple[float, float]) -> float:
    return float(rng.uniform(*span))


def _log_uniform(rng: np.random.Generator, span: tuple[float, float]) -> float:
    return float(np.exp(rng.uniform(np.log(span[0]), np.log(span[1]))))


def draw_conditions(rng: np.random.Generator,
                    config: ConditionsConfig | None = None) -> RecordingConditions:
    """One random recording chain. Every draw is made whether or not its stage ends up on, so
    the stream a caller's generator is left in does not depend on the coin flips."""
    c = config or ConditionsConfig()
    dry = rng.random() < c.p_dry
    rt60 = _uniform(rng, c.rt60_s)
    drr = _uniform(rng, c.direct_to_reverb_db)
    compress = rng.random() < c.p_compressor
    threshold = _uniform(rng, c.compressor_threshold_db)
    ratio = _uniform(rng, c.compressor_ratio)
    codec = rng.random() < c.p_codec
    cutoff = _uniform(rng, c.codec_cutoff_hz)
    capture = rng.random() < c.p_capture_rate
    rate = int(rng.choice(CAPTURE_RATES))
    hum = rng.random() < c.p_hum
    hum_level = _uniform(rng, c.hum_dbfs)
    peak = _uniform(rng, c.peak_dbfs)
    noise = min(_uniform(rng, c.noise_floor_dbfs), peak - c.min_peak_to_noise_db)
    return RecordingConditions(
        seed=int(rng.integers(0, 2**31 - 1)),
        rt60_s=0.0 if dry else rt60,
        direct_to_reverb_db=drr,
        predelay_s=_uniform(rng, c.predelay_s),
        air_cutoff_hz=_log_uniform(rng, c.air_cutoff_hz),
        tilt_db_per_octave=_uniform(rng, c.tilt_db_per_octave),
        low_cut_hz=_log_uniform(rng, c.low_cut_hz),
        peak_hz=_log_uniform(rng, c.peak_hz),
        peak_db=_uniform(rng, c.peak_db),
        peak_q=_uniform(rng, c.peak_q),
        compressor_threshold_db=threshold if compress else 0.0,
        compressor_ratio=ratio if compress else 1.0,
        codec_cutoff_hz=cutoff if codec else 0.0,
        capture_rate_hz=rate if capture else 0,
        peak_dbfs=peak,
        noise_floor_dbfs=noise,
        noise_tilt_db_per_octave=_uniform(rng, c.noise_tilt_db_per_octave),
        hum_dbfs=min(hum_level, peak - c.min_peak_to_noise_db) if hum else -120.0,
        hum_hz=float(rng.choice((50.0, 60.0))),
    )


def room_impulse_response(cond: RecordingConditions, sr: int) -> np.ndarray:
    """The room's reverberant part (no direct sound): a few early reflections, then exponentially
    decaying noise whose highs die faster (air and wall absorption), unit energy."""
    rng = np.random.default_rng(cond.seed)
    length = int(min(cond.rt60_s * 1.2, 4.0) * sr) + 1
    t = np.arange(length) / sr
    ir = np.zeros(length)
    start = int(cond.predelay_s * sr)
    # Late field: two bands with their own T60 (the highs about half as long).
    late = rng.standard_normal(length)
    sos = butter(2, min(2000.0, 0.45 * sr) / (sr / 2), output="sos")
    low = sosfilt(sos, late)
    high = late - low
    decay = 6.9078 / max(cond.rt60_s, 1e-3)  # ln(1000): 60 dB
    ir += low * np.exp(-decay * t) + high * np.exp(-2.0 * decay * t)
    ramp = np.clip((t - cond.predelay_s) / max(cond.predelay_s, 1e-3), 0.0, 1.0)
    ir *= ramp
    # Early reflections: sparse taps inside the first 80 ms after the pre-delay.
    taps = start + (rng.uniform(0.0, 0.08, 8) * sr).astype(int)
    taps = taps[taps < length]
    ir[taps] += rng.uniform(-1.0, 1.0, taps.size) * 3.0 * np.exp(-decay * t[taps])
    ir[:start] = 0.0
    energy = np.sqrt(np.sum(ir**2))
    return ir / energy if energy > 0 else ir


def _peaking_biquad(f0: float, gain_db: float, q: float, sr: int) -> tuple[np.ndarray, ...]:
    """RBJ audio-EQ-cookbook peaking filter (R. Bristow-Johnson's formulas)."""
    a = 10 ** (gain_db / 40)
    w0 = 2 * np.pi * min(f0, 0.45 * sr) / sr
    alpha = np.sin(w0) / (2 * q)
    b = np.array([1 + alpha * a, -2 * np.cos(w0), 1 - alpha * a])
    den = np.array([1 + alpha / a, -2 * np.cos(w0), 1 - alpha / a])
    return b / den[0], den / den[0]


def _spectral_tilt(x: np.ndarray, sr: int, db_per_octave: float, pivot_hz: float = 1000.0
                   ) -> np.ndarray:
    """Zero-phase gain of `db_per_octave` per octave around `pivot_hz` (bounded at 20 Hz)."""
    if db_per_octave == 0.0 or x.size == 0:
        return x
    spectrum = np.fft.rfft(x)
    freqs = np.maximum(np.fft.rfftfreq(x.size, 1.0 / sr), 20.0)
    spectrum *= 10 ** (db_per_octave * np.log2(freqs / pivot_hz) / 20)
    return np.fft.irfft(spectrum, n=x.size)


def _zero_phase(sos: np.ndarray, x: np.ndarray) -> np.ndarray:
    return sosfiltfilt(sos, x) if x.size > 30 else x


def _compress(x: np.ndarray, sr: int, threshold_db: float, ratio: float) -> np.ndarray:
    """Feed-forward RMS compressor with a 10 ms / 150 ms attack and release, make-up gain back
    to the input's peak; the threshold is relative to that peak."""
    if ratio <= 1.0 or x.size == 0:
        return x
    peak = np.max(np.abs(x))
    if peak <= 0:
        return x
    power = (x / peak) ** 2
    attack, release = np.exp(-1 / (0.010 * sr)), np.exp(-1 / (0.150 * sr))
    # A level detector with separate attack and release: the faster one-pole follows rises,
    # the slower one falls; their maximum is a cheap, vectorised stand-in for a branching one.
    fast = lfilter([1 - attack], [1, -attack], power)
    slow = lfilter([1 - release], [1, -release], power)
    level_db = 10 * np.log10(np.maximum(np.maximum(fast, slow), 1e-12))
    over = np.maximum(level_db - threshold_db, 0.0)
    gain = 10 ** (-over * (1 - 1 / ratio) / 20)
    y = x * gain
    y_peak = np.max(np.abs(y))
    return y * (peak / y_peak) if y_peak > 0 else y


def _noise(n: int, sr: int, tilt: float, rms_dbfs: float, rng: np.random.Generator
           ) -> np.ndarray:
    if n == 0:
        return np.zeros(0)
    noise = _spectral_tilt(rng.standard_normal(n), sr, tilt)
    rms = np.sqrt(np.mean(noise**2))
    return noise * (10 ** (rms_dbfs / 20) / rms if rms > 0 else 0.0)


def apply_conditions(audio: np.ndarray, sr: int, cond: RecordingConditions) -> np.ndarray:
    """`audio` (mono, float) as recorded through `cond`: same length, no latency, float32 within
    [-1, 1]. Deterministic in (audio, sr, cond)."""
    x = np.asarray(audio, dtype=np.float64).reshape(-1)
    n = x.size
    if n == 0:
        return np.zeros(0, dtype=np.float32)
    nyquist = sr / 2
    # Room: direct sound where it was, plus the reverberant field at the direct-to-reverb ratio.
    if cond.rt60_s > 0:
        ir = room_impulse_response(cond, sr)
        wet = oaconvolve(x, ir)[:n]
        dry_rms, wet_rms = np.sqrt(np.mean(x**2)), np.sqrt(np.mean(wet**2))
        if wet_rms > 0 and dry_rms > 0:
            x = x + wet * (dry_rms / wet_rms) * 10 ** (-cond.direct_to_reverb_db / 20)
    # Microphone: distance and roll-off, colour, a resonance, a low cut (all zero-phase).
    if cond.air_cutoff_hz < 0.45 * sr:
        x = _zero_phase(butter(2, cond.air_cutoff_hz / nyquist, output="sos"), x)
    x = _spectral_tilt(x, sr, cond.tilt_db_per_octave)
    if cond.peak_db != 0.0:
        b, a = _peaking_biquad(cond.peak_hz, cond.peak_db, cond.peak_q, sr)
        x = filtfilt(b, a, x) if n > 15 else x
    if cond.low_cut_hz > 20.0:
        x = _zero_phase(butter(2, min(cond.low_cut_hz, 0.4 * sr) / nyquist, "highpass",
                               output="sos"), x)
    x = _compress(x, sr, cond.compressor_threshold_db, cond.compressor_ratio)
    # Level, then what the converter and the codec do to it.
    peak = np.max(np.abs(x))
    if peak > 0:
        x = x * (10 ** (cond.peak_dbfs / 20) / peak)
    rng = np.random.default_rng([cond.seed, 1])
    x = x + _noise(n, sr, cond.noise_tilt_db_per_octave, cond.noise_floor_dbfs, rng)
    if cond.hum_dbfs > -120.0:
        t = np.arange(n) / sr
        hum = sum(np.sin(2 * np.pi * k * cond.hum_hz * t) / k for k in (1, 2, 3)
                  if k * cond.hum_hz < nyquist)
        hum_rms = np.sqrt(np.mean(hum**2))
        x = x + hum * (10 ** (cond.hum_dbfs / 20) / hum_rms)
    if 0 < cond.capture_rate_hz < sr:
        g = np.gcd(int(cond.capture_rate_hz), int(sr))
        down = resample_poly(x, cond.capture_rate_hz // g, sr // g)
        x = resample_poly(down, sr // g, cond.capture_rate_hz // g)[:n]
        x = np.pad(x, (0, n - x.size))
    if 0 < cond.codec_cutoff_hz < 0.45 * sr:
        x = _zero_phase(butter(8, cond.codec_cutoff_hz / nyquist, output="sos"), x)
    return np.clip(x, -1.0, 1.0).astype(np.float32)
