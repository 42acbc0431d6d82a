"""Per-frame sound controls -> audio-rate performance curves shared by the voices.

The controls say what is played (pitch, string, dynamic, bow speed, note starts) at 30 fps; a
voice needs how it is played, per sample: the instantaneous pitch with vibrato and the slightly
sharp settling of a bow attack, the amplitude envelope with its rise, bow-change dips and
release ring, and the time since each articulation for the transients. Every per-note random
choice (vibrato rate/depth/delay, attack inflection) comes from the caller's generator, so a
voice is deterministic for a seed. Everything is vectorised over samples.

Typical values (cello pedagogy and vibrato measurements, e.g. Seashore's and later studies of
string vibrato): rate ~5-6.5 Hz, extent ~±15-30 cents, onset after ~0.1-0.3 s of a sustained
note; open strings are not vibrated (only stopped strings can be).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy.signal import lfilter

CENTS_PER_OCTAVE = 1200.0
LN2 = float(np.log(2.0))


@lru_cache(maxsize=1)
def open_string_hz() -> np.ndarray:
    """Open pitches C G D A of the project's cello."""
    from elgar_phys.geometry.cello import default_cello

    hz = np.array(default_cello().open_pitch_hz, dtype=np.float64)
    hz.setflags(write=False)
    return hz


@dataclass(frozen=True)
class ExpressionConfig:
    """How a voice interprets the controls; each voice has its own defaults."""

    vibrato_rate_hz: tuple[float, float] = (5.0, 6.2)  # per-note uniform range
    vibrato_depth_cents: tuple[float, float] = (15.0, 25.0)  # peak deviation
    vibrato_delay_s: tuple[float, float] = (0.12, 0.30)  # from the note start
    vibrato_ramp_s: float = 0.25  # depth grows over this after the delay
    vibrato_min_note_s: float = 0.35  # shorter notes are not vibrated
    vibrato_probability: float = 0.9  # of a long stopped note
    open_string_cents: float = 15.0  # a note this close to its string's open pitch is open
    new_note_cents: float = 40.0  # a pitch jump this large starts a note even without note_on
    attack_cents: tuple[float, float] = (6.0, 14.0)  # sharp onset of a bow attack
    attack_pitch_s: float = 0.03  # decay time of that inflection
    jitter_cents: float = 1.5  # slow random pitch wander (rms)
    rise_s: float = 0.018  # one-pole time constant of the envelope
    release_s: float = 0.10  # ring-out of a stopped string after the bow stops
    open_release_s: float = 0.40  # open strings ring longer (no finger damping)
    damped_release_s: float = 0.02  # a still bow left on the string stops it within ~0.1 s
    bow_change_dip: float = 0.6  # depth of the amplitude dip at a bow change
    dip_width_s: float = 0.012  # its Gaussian half-width
    transient_s: float = 0.035  # decay time of the attack transient envelope
    legato_transient_s: float = 0.015  # finger-change transient (no bow change)
    level_exponent: float = 1.5  # amplitude = loudness ** exponent (pp 0.2 -> -21 dB)
    min_speed_gain: float = 0.25  # amplitude fraction at zero bow speed
    full_speed_m_s: float = 0.05  # bow speed above which the speed no longer limits it
    glide_s: float = 0.004  # smoothing of pitch steps between notes


CONTROL_DECIMATION = 8  # curves are computed at sr / 8 (2 kHz at 16 kHz), then interpolated


@dataclass
class PerformanceCurves:
    """Curves for one rendering: `phase` at the audio rate (N,), the others at the control rate
    sr / decimation (M,); `audio(x)` interpolates one of those to the audio rate."""

    sr: int
    decimation: int
    phase: np.ndarray  # (N,) cumulative phase of the fundamental, radians (float64)
    f0_hz: np.ndarray  # instantaneous pitch incl. vibrato and attack inflection
    envelope: np.ndarray  # amplitude 0..1: dynamic, rise, dips, release
    loudness: np.ndarray  # the dynamic, held through the release
    speed: np.ndarray  # |bow speed| m/s
    bow_sign: np.ndarray  # smooth sign of the bow velocity (+1 down, -1 up)
    attack: np.ndarray  # 0..1, decays after each bow attack (new stroke)
    legato: np.ndarray  # 0..1, decays after each slurred note change
    open_string: np.ndarray  # bool: the current note is an open string
    string: np.ndarray  # int: string of the current note (0 C .. 3 A)

    def __len__(self) -> int:
        return int(self.phase.shape[0])

    def audio(self, x: np.ndarray) -> np.ndarray:
        """Linear interpolation of a control-rate curve to the N audio samples."""
        return upsample(x, self.decimation, len(self))


def upsample(x: np.ndarray, factor: int, n: int) -> np.ndarray:
    """x sampled every `factor` samples -> n samples, linearly interpolated (an outer product
    per segment instead of a gather: several times faster)."""
    if x.size < 2:
        return np.full(n, x[0] if x.size else 0.0)
    segments = -(-n // factor)
    if segments >= x.size:
        x = np.append(x, np.full(segments + 1 - x.size, x[-1]))
    start = x[:segments]
    slope = x[1:segments + 1] - start
    w = np.arange(factor) / factor
    return (start[:, None] + slope[:, None] * w[None, :]).ravel()[:n]


def _fill_silent(values: np.ndarray, sounding: np.ndarray) -> np.ndarray:
    """Silent frames take the value of the last sounding frame (the first one before it)."""
    if not sounding.any():
        return values.copy()
    idx = np.where(sounding, np.arange(len(values)), -1)
    idx = np.maximum.accumulate(idx)
    idx[idx < 0] = int(np.argmax(sounding))
    return values[idx]


def _one_pole(x: np.ndarray, tau_s: float, sr: float, start: float | None = None
              ) -> np.ndarray:
    """One-pole low-pass with time constant tau_s, starting at `start` (default: x[0])."""
    a = float(np.exp(-1.0 / max(tau_s * sr, 1e-9)))
    y0 = (x[0] if x.size else 0.0) if start is None else start
    y, _ = lfilter([1.0 - a], [1.0, -a], x, zi=[y0 * a])
    return y


def smooth_noise(rng: np.random.Generator, n: int, sr: float, rate_hz: float) -> np.ndarray:
    """Unit-variance slow noise: random values at 2·rate_hz knots, linearly interpolated."""
    knots = max(2, int(np.ceil(n / sr * rate_hz * 2)) + 2)
    values = rng.standard_normal(knots)
    return np.interp(np.arange(n) * (rate_hz * 2 / sr), np.arange(knots), values)


def _hold_release(level: np.ndarray, tau_s: np.ndarray | float, sr: float) -> np.ndarray:
    """max over past samples s of level[s]·exp(-(t-s)/tau): an instant rise, exponential fall.

    In the log domain this is a running maximum, so it is one vectorised pass.
    """
    floor = 1e-9  # log(0) guard, removed again so silence stays exactly 0
    t = np.arange(level.size) / (sr * np.asarray(tau_s))
    return np.maximum(np.exp(np.maximum.accumulate(np.log(level + floor) + t) - t) - floor, 0.0)


def _damping(damped: np.ndarray, sounding: np.ndarray, tau_s: float, rate: float
             ) -> np.ndarray:
    """Gain of a string that a still bow damps: exp(-t / tau) from the first damped sample
    after the sound stops, until the string sounds again; 1 elsewhere."""
    i = np.arange(damped.size)
    last_sound = np.maximum.accumulate(np.where(sounding, i, -1))
    start = damped & ~sounding & ~np.concatenate([[False], damped[:-1]])
    last_start = np.maximum.accumulate(np.where(start, i, -1))
    active = (last_start >= 0) & (last_start > last_sound)
    return np.where(active, np.exp(-(i - last_start) / (rate * tau_s)), 1.0)


def performance_curves(controls, sr: int, rng: np.random.Generator,
                       config: ExpressionConfig) -> PerformanceCurves:
    """Interpret `controls` (a SoundControls) for a voice at `sr` Hz."""
    count = len(controls)
    n = int(round(count * sr / controls.fps))
    sounding = controls.sounding
    f0 = np.where(sounding, controls.f0_hz, 0.0)
    string = np.where(sounding, controls.string, -1)
    frame = np.arange(count)

    # Note starts: an explicit note_on, the first sounding frame after silence, or a pitch jump.
    prev_sounding = np.concatenate([[False], sounding[:-1]])
    log_f0 = np.log2(np.maximum(_fill_silent(f0, sounding), 1.0))
    jump = np.abs(np.diff(log_f0, prepend=log_f0[:1])) * CENTS_PER_OCTAVE > config.new_note_cents
    start = sounding & (controls.note_on | ~prev_sounding | jump)
    direction = np.sign(_fill_silent(controls.bow_speed, sounding))
    prev_direction = np.concatenate([direction[:1], direction[:-1]])
    bow_change = (direction != prev_direction) & (direction != 0) & (prev_direction != 0)
    # A new stroke: after silence, a bow change, or a re-articulated note on the same pitch.
    stroke = start & (~prev_sounding | bow_change | ~jump)
    slur = start & ~stroke

    note_of_frame = np.maximum(np.cumsum(start) - 1, 0)
    start_frames = np.flatnonzero(start)
    if start_frames.size == 0:
        start_frames = np.array([0])
    n_notes = start_frames.size
    # A note lasts until the next start or the first silent frame after its start.
    next_silent = np.where(~sounding, frame, count)
    next_silent = np.minimum.accumulate(next_silent[::-1])[::-1]
    next_start = np.append(start_frames[1:], count)
    end_frames = np.minimum(next_start, next_silent[start_frames])
    onset_s = np.maximum(start_frames - 0.5, 0.0) / controls.fps
    note_s = (end_frames - start_frames) / controls.fps
    note_string = string[start_frames]
    open_hz = open_string_hz()
    note_open = (note_string >= 0) & (np.abs(
        CENTS_PER_OCTAVE * np.log2(np.maximum(f0[start_frames], 1e-9)
                                   / open_hz[np.maximum(note_string, 0)]))
        < config.open_string_cents)

    # Control sample -> frame position; frame t is centred at t / fps.
    decim = CONTROL_DECIMATION
    rate = sr / decim
    m = n // decim + 2
    t = np.arange(m) / rate
    u = np.clip(t * controls.fps, 0.0, count - 1)
    nearest = np.minimum(np.floor(u + 0.5).astype(np.int64), count - 1)
    i0 = np.minimum(np.floor(u).astype(np.int64), count - 1)
    i1 = np.minimum(i0 + 1, count - 1)
    w = u - i0
    gate = sounding[nearest]
    note = note_of_frame[nearest]
    tau = t - onset_s[note]

    # Pitch: linear (in log) between frames, so slides stay smooth; a step at the midpoint
    # where a note is struck (note_on) or the sound starts or stops.
    boundary = (start[i1] & (controls.note_on[i1] | ~sounding[i0])) | (sounding[i0] != sounding[i1])
    log_pitch = np.where(boundary, log_f0[nearest], (1 - w) * log_f0[i0] + w * log_f0[i1])
    log_pitch = _one_pole(log_pitch, config.glide_s, rate)

    cents = config.jitter_cents * smooth_noise(rng, m, rate, 12.0)
    # Vibrato, per note (drawn for every note so the stream of draws does not depend on which
    # notes qualify).
    vib_rate = rng.uniform(*config.vibrato_rate_hz, n_notes)
    depth = rng.uniform(*config.vibrato_depth_cents, n_notes)
    delay = rng.uniform(*config.vibrato_delay_s, n_notes)
    vib_phase = rng.uniform(0, 2 * np.pi, n_notes)
    vibrated = ((note_s >= config.vibrato_min_note_s) & ~note_open
                & (rng.random(n_notes) < config.vibrato_probability))
    ramp = np.clip((tau - delay[note]) / config.vibrato_ramp_s, 0.0, 1.0)
    ramp = ramp * ramp * (3 - 2 * ramp) * vibrated[note]
    drift = 1.0 + 0.15 * smooth_noise(rng, m, rate, 1.5)  # depth and rate wander slowly
    cents += depth[note] * drift * ramp * np.sin(
        2 * np.pi * vib_rate[note] * tau * (1 + 0.03 * (drift - 1)) + vib_phase[note])
    attack_cents = rng.uniform(*config.attack_cents, n_notes)
    after = tau >= 0
    is_stroke = stroke[start_frames]
    is_slur = slur[start_frames]
    attack = np.where(after & is_stroke[note], np.exp(-np.maximum(tau, 0) / config.transient_s),
                      0.0)
    legato = np.where(after & is_slur[note],
                      np.exp(-np.maximum(tau, 0) / config.legato_transient_s), 0.0)
    cents += attack_cents[note] * np.where(after & is_stroke[note],
                                           np.exp(-np.maximum(tau, 0) / config.attack_pitch_s),
                                           0.0)
    f0_inst = np.exp2(log_pitch + cents / CENTS_PER_OCTAVE)
    phase = (2 * np.pi / sr) * np.cumsum(upsample(f0_inst, decim, n))

    # Dynamics: loudness^p, limited by bow speed, gated, released, risen.
    speed_frames = np.abs(_fill_silent(controls.bow_speed, sounding))
    speed = np.interp(u, frame, speed_frames)
    loud = np.interp(u, frame, _fill_silent(controls.loudness, sounding))
    speed_gain = config.min_speed_gain + (1 - config.min_speed_gain) * np.clip(
        speed / config.full_speed_m_s, 0.0, 1.0)
    level = np.where(gate, loud ** config.level_exponent * speed_gain, 0.0)
    open_now = note_open[note]
    level = np.where(open_now, _hold_release(level, config.open_release_s, rate),
                     _hold_release(level, config.release_s, rate))
    level = level * _damping(controls.damped[nearest], gate,
                             config.damped_release_s, rate)
    level = _one_pole(level, config.rise_s, rate, start=0.0)  # a note at t = 0 rises too
    # Bow changes inside a sounding passage: the bow stops and turns, the string speaks again.
    change_s = onset_s[is_stroke & prev_sounding[start_frames]]
    if change_s.size:
        k = np.clip(np.searchsorted(change_s, t), 1, change_s.size) - 1
        k_next = np.minimum(k + 1, change_s.size - 1)
        dist = np.minimum(np.abs(t - change_s[k]), np.abs(t - change_s[k_next]))
        level *= 1 - config.bow_change_dip * np.exp(-0.5 * (dist / config.dip_width_s) ** 2)
    # Bow direction; a frame with the bow at rest keeps the direction it had (down at first).
    moving = sounding & (controls.bow_speed != 0)
    direction = np.sign(_fill_silent(controls.bow_speed, moving)) if moving.any() \
        else np.ones(count)
    sign = np.tanh(3.0 * np.interp(u, frame, direction))

    return PerformanceCurves(
        sr=sr, decimation=decim, f0_hz=f0_inst, phase=phase, envelope=level, loudness=loud,
        speed=speed, bow_sign=sign, attack=attack, legato=legato, open_string=open_now,
        string=np.maximum(note_string[note], 0))
