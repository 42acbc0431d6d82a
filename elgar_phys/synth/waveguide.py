"""Physically modelled bowed string: one digital waveguide per string, bowed through a friction
curve, radiating through the cello body.

Each string is a loop of velocity waves in two delay lines that meet at the bow: one runs from
the bow to the nut (or stopping finger) and back, the other to the bridge and back. Both ends
reflect with an inverting, slightly low-passing filter, so the loop loses energy faster at high
frequencies; the loop gain sets the free string's decay (long for an open string, short once a
finger or a resting bow damps it). The delay lengths follow the pitch (vibrato, slides and shifts
change them smoothly, read with cubic Lagrange interpolation) and the bow position
beta = bow-bridge distance / vibrating length.

At the bow the string velocity is v = v_h + f / 2Z, where v_h is the sum of the waves arriving
from both sides, Z the string's wave impedance and f the friction force. The bow sticks while
the force needed to hold the string to the bow stays under static friction, and slips otherwise
along a hyperbolic friction curve mu(dv) = mu_d + (mu_s - mu_d) v0 / (v0 + |dv|) (the fit of
J. H. Smith and J. Woodhouse, "The tribology of rosin", J. Mech. Phys. Solids 48, 2000); the
slip velocity is the root of a quadratic, and a slipping bow keeps slipping while a slip solution
exists (the hysteresis of Friedlander's construction). Helmholtz motion, its corner, the
pre-Helmholtz scrape of an attack and the loss of Helmholtz motion at a bow change (the bow
slows through zero and turns) come out of this interaction rather than being drawn.

The bow force is a loudness-dependent fraction of Schelleng's maximum 2 Z v_b / ((mu_s - mu_d)
beta) (J. C. Schelleng, "The bowed string and the player", JASA 53, 1973), so every string and
contact point stays in the playable range. The bridge force Z (v_in - v_reflected), summed over
the strings (those the bow has left ring on), is filtered by the body's modal impulse response.
The string loop runs at a multiple of the output rate, at least `min_internal_hz`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numba import njit
from scipy.signal import oaconvolve, resample_poly

from elgar_phys.synth.body_resonance import INSTRUMENTS, ResonanceConfig, body_impulse_response
from elgar_phys.synth.expression import (
    CENTS_PER_OCTAVE,
    ExpressionConfig,
    open_string_hz,
    performance_curves,
)

BUFFER = 1 << 13  # delay-line length (power of two): periods down to 15 Hz at 96 kHz
MIN_F0_HZ = 20.0


def _waveguide_expression() -> ExpressionConfig:
    # The model makes its own attack, dips and release; only pitch and timing are read.
    return ExpressionConfig(vibrato_rate_hz=(4.9, 6.3), vibrato_depth_cents=(12.0, 24.0),
                            vibrato_delay_s=(0.12, 0.32), attack_cents=(2.0, 6.0),
                            attack_pitch_s=0.04, transient_s=0.05)


@dataclass(frozen=True)
class WaveguideConfig:
    expression: ExpressionConfig = field(default_factory=_waveguide_expression)
    body: ResonanceConfig = ResonanceConfig(bridge_hill=(2300.0, 2.3, 1.2), lowpass_hz=5500.0,
                                  dense_level=0.5, floor_level=0.3)
    min_internal_hz: float = 44100.0
    # Wave impedance sqrt(tension x linear density), kg/s, C G D A: the wound low strings are
    # heavier at a similar tension (typical cello string sets: 130-150 N).
    impedance: tuple[float, float, float, float] = (1.3, 0.9, 0.65, 0.45)
    impedance_spread: float = 0.08  # log-normal sigma per instrument
    # T60 of the free string (s): open C G D A ring long; a stopping finger damps more; after
    # the bow leaves a stopped note the finger releases; a still bow on the string stops it.
    open_t60_s: tuple[float, float, float, float] = (3.0, 2.6, 2.2, 1.8)
    stopped_t60_s: float = 1.0
    lifted_t60_s: float = 0.5
    damped_t60_s: float = 0.06
    # Corner frequency of the reflection low-pass at the bridge (C G D A) and at a stopping
    # finger (a soft pad absorbs the highs); the nut of an open string reflects brightly.
    bridge_corner_hz: tuple[float, float, float, float] = (9000.0, 11000.0, 13000.0, 15000.0)
    finger_corner_hz: float = 7000.0
    nut_corner_hz: float = 20000.0
    brightness_spread: float = 0.15  # log-normal sigma of the corners per instrument
    # Friction curve (rosin) and its per-instrument variation (uniform ranges).
    mu_static: tuple[float, float] = (0.75, 0.9)
    mu_dynamic: tuple[float, float] = (0.3, 0.4)
    v0_m_s: tuple[float, float] = (0.07, 0.14)
    friction_noise: float = 0.04  # rms relative fluctuation of friction while bowing
    attack_noise: float = 0.25  # extra at a fresh stroke, decaying with the attack transient
    # Bow force between Schelleng's minimum and maximum (the maximum scaled by
    # max_force_scale: the simple formula overestimates it), as a fraction of the way in log,
    # from pp (loudness 0) to ff (1); the contact point moves away from the bridge where the
    # two would cross.
    force_pp: float = 0.3
    force_ff: float = 0.65
    force_spread: float = 0.08  # sigma of that fraction per note
    max_force_scale: float = 0.4
    min_force_margin: float = 2.0  # the playable range spans at least this ratio
    # Bow-bridge distance (m) on the open string, far at pp, near at ff; on a stopped string it
    # shrinks with the square root of the vibrating length (players move toward the bridge in
    # high positions, but not in proportion).
    bow_distance_pp_m: float = 0.065
    bow_distance_ff_m: float = 0.022
    bow_distance_spread: float = 0.15  # log-normal sigma per note
    beta_range: tuple[float, float] = (0.015, 0.35)
    min_force_speed_m_s: float = 0.03  # the force reads at least this bow speed
    # Bow change: the bow velocity passes through zero as a sine over this half-width (s),
    # and the force eases by change_force_dip meanwhile.
    change_half_width_s: tuple[float, float] = (0.015, 0.035)
    change_force_dip: float = 0.3
    # A re-articulation in the same direction (portato): the bow slows to this fraction.
    portato_speed: float = 0.25
    # A stroke from rest: the bow speed rises over this time (s); the force starts higher
    # (the bow "catches" the string).
    attack_rise_s: tuple[float, float] = (0.012, 0.04)
    attack_force: float = 0.6  # force boost at the start of a stroke from rest
    gain: float = 0.05


# ---------------------------------------------------------------------------------------------
# The per-sample string loop


@njit(cache=True)
def _read(buf: np.ndarray, w: int, delay: float) -> float:
    """buf[w - delay] by cubic Lagrange interpolation (delay >= 2)."""
    n0 = int(delay)
    d = delay - n0 + 1.0  # delay relative to the sample at n0 - 1
    mask = buf.size - 1
    x0 = buf[(w - n0 + 1) & mask]
    x1 = buf[(w - n0) & mask]
    x2 = buf[(w - n0 - 1) & mask]
    x3 = buf[(w - n0 - 2) & mask]
    dm1, dm2, dm3 = d - 1.0, d - 2.0, d - 3.0
    return (-dm1 * dm2 * dm3 / 6.0 * x0 + d * dm2 * dm3 / 2.0 * x1
            - d * dm1 * dm3 / 2.0 * x2 + d * dm1 * dm2 / 6.0 * x3)


@njit(cache=True)
def _bow_junction(vh: float, vb: float, r: float, mus: float, mud: float, v0: float,
                  slipping: bool) -> tuple[float, bool]:
    """Velocity injected at the bow (f / 2Z) and the new slip state.

    u_h = v_h - v_b is the string's velocity relative to the bow without friction; r = F / 2Z.
    Slipping at |u| = x solves x = a - r mu(x), a = |u_h|, i.e. x^2 + B x + C = 0.
    """
    uh = vh - vb
    a = abs(uh)
    sgn = 1.0 if uh >= 0.0 else -1.0
    rmus = r * mus
    b = v0 - a + r * mud
    c = v0 * (rmus - a)
    disc = b * b - 4.0 * c
    x = -1.0
    if disc >= 0.0:
        x = 0.5 * (-b + np.sqrt(disc))
    if slipping and x > 0.0:
        return sgn * x - uh, True
    if a <= rmus:
        return -uh, False  # stick: the string moves with the bow
    return sgn * max(x, 0.0) - uh, True


@njit(cache=True)
def _string_loop(n: int, hop: int, bowed: np.ndarray, bow_v: np.ndarray, force: np.ndarray,
                 noise_level: np.ndarray, d_bridge: np.ndarray, d_nut: np.ndarray,
                 loop_gain: np.ndarray, pole_nut: np.ndarray, pole_bridge: np.ndarray,
                 impedance: np.ndarray, mus: float, mud: float, v0: float,
                 noise: np.ndarray, decay: float) -> np.ndarray:
    """Bridge force (n,) at the internal rate; control arrays have one value every `hop`
    samples (linearly interpolated; the bowed string and the nut pole are taken as held)."""
    n_str = impedance.size
    buf_nut = np.zeros((n_str, BUFFER))
    buf_bridge = np.zeros((n_str, BUFFER))
    lp_nut = np.zeros(n_str)
    lp_bridge = np.zeros(n_str)
    slipping = np.zeros(n_str, dtype=np.bool_)
    level = np.zeros(n_str)  # peak follower of each string's waves: skip silent strings
    active = np.zeros(n_str, dtype=np.bool_)
    out = np.zeros(n)
    inv_hop = 1.0 / hop
    for i in range(n):
        pos = i * inv_hop
        j = int(pos)
        fr = pos - j
        w = i & (BUFFER - 1)
        bs = bowed[j]
        f_bow = force[j] + fr * (force[j + 1] - force[j])
        for s in range(n_str):
            driven = s == bs and f_bow > 0.0
            if not (active[s] or driven):
                continue
            db = d_bridge[s, j] + fr * (d_bridge[s, j + 1] - d_bridge[s, j])
            dn = d_nut[s, j] + fr * (d_nut[s, j + 1] - d_nut[s, j])
            yb = _read(buf_bridge[s], w, db)
            yn = _read(buf_nut[s], w, dn)
            pb = pole_bridge[s]
            lp_bridge[s] = (1.0 - pb) * yb + pb * lp_bridge[s]
            rb = -lp_bridge[s]
            g = loop_gain[s, j] + fr * (loop_gain[s, j + 1] - loop_gain[s, j])
            pn = pole_nut[s, j]
            lp_nut[s] = (1.0 - pn) * yn + pn * lp_nut[s]
            rn = -g * lp_nut[s]
            out[i] += impedance[s] * (yb - rb)
            dv = 0.0
            if driven:
                vb = bow_v[j] + fr * (bow_v[j + 1] - bow_v[j])
                k = 1.0 + (noise_level[j] + fr * (noise_level[j + 1] - noise_level[j])) \
                    * noise[i]
                k = max(k, 0.1)
                dv, slip = _bow_junction(rb + rn, vb, f_bow / (2.0 * impedance[s]), mus * k,
                                         mud * k, v0, slipping[s])
                slipping[s] = slip
            else:
                slipping[s] = True  # a bow that lands finds the string moving
            to_nut = rb + dv
            to_bridge = rn + dv
            buf_nut[s, w] = to_nut
            buf_bridge[s, w] = to_bridge
            level[s] = max(abs(to_nut) + abs(to_bridge), level[s] * decay)
            if driven:
                active[s] = True
            elif level[s] < 1e-7:
                active[s] = False
                buf_nut[s, :] = 0.0
                buf_bridge[s, :] = 0.0
                lp_nut[s] = 0.0
                lp_bridge[s] = 0.0
                level[s] = 0.0
    return out


# ---------------------------------------------------------------------------------------------
# Controls -> string and bow parameters at the control rate


def _fill(values: np.ndarray, valid: np.ndarray, default: float) -> np.ndarray:
    """Forward-fill values where valid; `default` before the first valid sample."""
    idx = np.maximum.accumulate(np.where(valid, np.arange(values.size), -1))
    return np.where(idx >= 0, values[np.maximum(idx, 0)], default)


def _pole(corner_hz: np.ndarray | float, rate: float) -> np.ndarray:
    return np.exp(-2 * np.pi * np.minimum(corner_hz, 0.45 * rate) / rate)


def _phase_delay(pole: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Phase delay (samples) of (1 - p) / (1 - p z^-1) at w rad/sample."""
    return np.arctan2(pole * np.sin(w), 1 - pole * np.cos(w)) / w


def _smooth_bump(x: np.ndarray) -> np.ndarray:
    """1 at 0, falling to 0 at |x| = 1 (raised cosine)."""
    return np.where(np.abs(x) < 1, 0.5 + 0.5 * np.cos(np.pi * np.clip(x, -1, 1)), 0.0)


@dataclass
class _Bowing:
    """Control-rate bow and string parameters for the loop."""

    bowed: np.ndarray  # (M,) int string under the bow, -1 none
    velocity: np.ndarray  # (M,) signed bow velocity m/s
    force: np.ndarray  # (M,) N
    noise_level: np.ndarray  # (M,)
    beta: np.ndarray  # (M,) bow position on the bowed string


def _frame_events(controls, new_note_cents: float) -> dict[str, np.ndarray]:
    """Frame indices of stroke starts from rest, bow reversals and same-direction
    re-articulations, with the direction of every frame."""
    sounding = controls.sounding
    prev = np.concatenate([[False], sounding[:-1]])
    moving = sounding & (controls.bow_speed != 0)
    direction = np.sign(_fill(controls.bow_speed, moving, 1.0))
    direction[direction == 0] = 1.0
    prev_dir = np.concatenate([direction[:1], direction[:-1]])
    log_f0 = np.log2(np.maximum(_fill(controls.f0_hz, sounding, 1.0), 1.0))
    jump = np.abs(np.diff(log_f0, prepend=log_f0[:1])) * CENTS_PER_OCTAVE > new_note_cents
    string = controls.string
    prev_string = np.concatenate([string[:1], string[:-1]])
    start = sounding & ~prev
    reverse = sounding & prev & (direction != prev_dir)
    # A note start on the same pitch and string in the same direction re-articulates.
    portato = sounding & prev & controls.note_on & ~reverse & ~jump & (string == prev_string)
    return {"start": np.flatnonzero(start), "reverse": np.flatnonzero(reverse),
            "portato": np.flatnonzero(portato), "direction": direction}


def _bowing(controls, curves, config: WaveguideConfig, rng: np.random.Generator,
            impedance: np.ndarray, mus: float, mud: float) -> _Bowing:
    rate = curves.sr / curves.decimation
    m = curves.f0_hz.size
    count = len(controls)
    t = np.arange(m) / rate
    u = np.clip(t * controls.fps, 0.0, count - 1)
    nearest = np.minimum(np.floor(u + 0.5).astype(np.int64), count - 1)
    gate = controls.sounding[nearest]
    events = _frame_events(controls, config.expression.new_note_cents)
    speed = np.maximum(curves.speed, 0.0)
    sign = events["direction"][nearest].astype(np.float64)
    profile = np.ones(m)  # multiplies speed * sign
    force_gain = np.ones(m)
    noise_boost = np.zeros(m)
    for k in events["reverse"]:
        tc = (k - 0.5) / controls.fps
        hw = rng.uniform(*config.change_half_width_s)
        x = (t - tc) / hw
        near = np.abs(x) < 1
        # The old direction slows to zero at tc, the new one speeds up from it.
        profile[near] = np.abs(np.sin(0.5 * np.pi * x[near]))
        force_gain *= 1 - config.change_force_dip * _smooth_bump(x)
        noise_boost = np.maximum(noise_boost, np.where(x > 0, np.exp(-np.maximum(x, 0)), 0.0))
    for k in events["portato"]:
        tc = (k - 0.5) / controls.fps
        hw = rng.uniform(*config.change_half_width_s)
        profile *= 1 - (1 - config.portato_speed) * _smooth_bump((t - tc) / hw)
    for k in events["start"]:
        ton = (k - 0.5) / controls.fps
        rise = rng.uniform(*config.attack_rise_s)
        x = (t - ton) / rise
        ramp = np.clip(x, 0, 1)
        near = (x > -1) & (x < 1)
        profile[near] *= ramp[near] * ramp[near] * (3 - 2 * ramp[near])
        force_gain *= 1 + config.attack_force * np.where(x > 0, np.exp(-np.maximum(x, 0)), 0.0)
    velocity = np.where(gate, speed * sign * profile, 0.0)

    # Per-note spreads of force and contact point.
    n_frames_notes = np.cumsum(controls.note_on | np.concatenate(
        [[True], controls.sounding[1:] & ~controls.sounding[:-1]]))
    n_notes = int(n_frames_notes[-1]) + 1 if count else 1
    note = n_frames_notes[nearest]
    force_jitter = config.force_spread * rng.standard_normal(n_notes)[note]
    distance_jitter = rng.lognormal(0.0, config.bow_distance_spread, n_notes)[note]

    loud = curves.loudness
    string = np.clip(curves.string, 0, 3)
    open_hz = open_string_hz()[string]
    length_ratio = np.clip(open_hz / np.maximum(curves.f0_hz, MIN_F0_HZ), 0.05, 1.0)
    distance = (config.bow_distance_pp_m + (config.bow_distance_ff_m - config.bow_distance_pp_m)
                * loud) * distance_jitter * np.sqrt(length_ratio)
    from elgar_phys.geometry.cello import default_cello

    length = default_cello().string_length[string] * length_ratio
    # Schelleng: F_max = 2 Z v / (dmu beta), F_min = Z^2 v / (2 R dmu beta^2), with the
    # bridge resistance R = 2 Z / (1 - g) from the loop gain g per period at f0, so
    # F_min / F_max = (1 - g) / (8 beta).
    t60 = np.where(curves.open_string, np.asarray(config.open_t60_s)[string],
                   config.stopped_t60_s)
    loss = 1 - 10 ** (-3.0 / (np.maximum(curves.f0_hz, MIN_F0_HZ) * t60))
    beta_floor = loss * config.min_force_margin / (8 * config.max_force_scale)
    beta = np.clip(np.maximum(distance / length, beta_floor), *config.beta_range)
    f_max = config.max_force_scale * 2 * impedance[string] * np.maximum(
        speed, config.min_force_speed_m_s) / ((mus - mud) * beta)
    f_min = np.minimum(f_max * loss / (8 * beta * config.max_force_scale), f_max)
    fraction = np.clip(config.force_pp + (config.force_ff - config.force_pp) * loud
                       + force_jitter, 0.0, 1.0)
    force = np.where(gate, f_min ** (1 - fraction) * f_max ** fraction * force_gain, 0.0)
    noise_level = config.friction_noise + config.attack_noise * curves.attack \
        + config.attack_noise * noise_boost
    bowed = np.where(gate, string, -1)
    return _Bowing(bowed=bowed.astype(np.int64), velocity=velocity, force=force,
                   noise_level=noise_level, beta=beta)


def render_waveguide(controls, sr: int, seed: int,
                     config: WaveguideConfig = WaveguideConfig()) -> np.ndarray:
    """The waveguide voice: float64 mono samples (unclipped), round(len · sr / fps) long."""
    n_out = int(round(len(controls) * sr / controls.fps))
    if n_out == 0 or len(controls) == 0:
        return np.zeros(n_out)
    rng = np.random.default_rng([seed, 3])
    curves = performance_curves(controls, sr, rng, config.expression)
    instrument = int(rng.integers(INSTRUMENTS))
    up = max(1, int(np.ceil(config.min_internal_hz / sr - 1e-9)))
    rate = sr * up
    hop = curves.decimation * up
    m = curves.f0_hz.size
    n_str = 4

    impedance = np.asarray(config.impedance) * rng.lognormal(0, config.impedance_spread, n_str)
    bright = rng.lognormal(0, config.brightness_spread, 2)
    mus = rng.uniform(*config.mu_static)
    mud = rng.uniform(*config.mu_dynamic)
    v0 = rng.uniform(*config.v0_m_s)
    bow = _bowing(controls, curves, config, rng, impedance, mus, mud)

    # Per-string pitch, bow position and losses: a string holds its last note while the bow
    # is elsewhere.
    count = len(controls)
    u = np.clip(np.arange(m) / (sr / curves.decimation) * controls.fps, 0.0, count - 1)
    nearest = np.minimum(np.floor(u + 0.5).astype(np.int64), count - 1)
    damped_now = controls.damped[nearest]
    open_hz = open_string_hz()
    pole_bridge = _pole(np.asarray(config.bridge_corner_hz) * bright[0], rate)
    d_bridge = np.empty((n_str, m + 1))
    d_nut = np.empty((n_str, m + 1))
    gain = np.empty((n_str, m + 1))
    pole_nut = np.empty((n_str, m + 1))
    last_string = _fill(curves.string.astype(np.float64), bow.bowed >= 0, -1.0)
    for s in range(n_str):
        on = bow.bowed == s
        f0 = np.maximum(_fill(curves.f0_hz, on, open_hz[s]), MIN_F0_HZ)
        beta = _fill(bow.beta, on, 0.1)
        is_open = _fill(curves.open_string.astype(np.float64), on, 1.0) > 0.5
        t60 = np.where(is_open, config.open_t60_s[s],
                       np.where(on, config.stopped_t60_s, config.lifted_t60_s))
        t60 = np.where(damped_now & (last_string == s) & ~on, config.damped_t60_s, t60)
        corner = np.where(is_open, config.nut_corner_hz, config.finger_corner_hz) * bright[1]
        pn = _pole(corner, rate)
        wrad = 2 * np.pi * f0 / rate
        period = rate / f0
        pd_b = _phase_delay(np.full(m, pole_bridge[s]), wrad)
        pd_n = _phase_delay(pn, wrad)
        db = np.maximum(beta * period - pd_b, 2.0)
        dn = np.maximum(period - pd_b - pd_n - db, 2.0)
        # Loop gain per round trip for the T60 at the fundamental (the bridge filter's own
        # loss at f0 counted).
        bridge_loss = np.abs((1 - pole_bridge[s]) / (1 - pole_bridge[s] * np.exp(-1j * wrad)))
        nut_loss = np.abs((1 - pn) / (1 - pn * np.exp(-1j * wrad)))
        g = 10 ** (-3.0 / (f0 * t60)) / (bridge_loss * nut_loss)
        for arr, val in ((d_bridge, db), (d_nut, dn), (gain, np.minimum(g, 0.99999)),
                         (pole_nut, pn)):
            arr[s, :m] = val
            arr[s, m] = val[-1]

    def pad(x: np.ndarray) -> np.ndarray:
        return np.append(x, x[-1])

    n_int = n_out * up
    noise = rng.standard_normal(n_int)
    bridge = _string_loop(n_int, hop, pad(bow.bowed), pad(bow.velocity), pad(bow.force),
                          pad(bow.noise_level), d_bridge, d_nut, gain, pole_nut,
                          pole_bridge, impedance, mus, mud, v0, noise,
                          1.0 - 1.0 / (0.05 * rate))
    if up > 1:
        bridge = resample_poly(bridge, 1, up)[:n_out]
    ir = body_impulse_response(sr, instrument, config.body)
    return config.gain * oaconvolve(bridge, ir)[:n_out]
