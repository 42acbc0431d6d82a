"""Sampled cellos: a performance's controls played by the General MIDI cello of a soundfont,
rendered by the fluidsynth program.

Only where the `fluidsynth` binary and the soundfont are installed. The controls become a
one-track MIDI file that follows the plan note for note: a note-on at every note start of the
controls (a sampled cello can only show a bow change by re-attacking), a note-off where the
sound stops, 14-bit pitch bend over a 12-semitone range for slides and vibrato (the vibrato and
pitch inflections of `elgar_phys.synth.expression`, the same interpretation the numpy voices
use), expression (CC 11) for the dynamic. Reverb and chorus are off: recording conditions are a
separate stage. Which fonts may sound training data is `elgar_phys.synth.voice_policy`'s.
"""

from __future__ import annotations

import shutil
import struct
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from elgar_phys.synth.voice_policy import (
    EVALUATION_SOUNDFONTS,
    SF_PREFIX,
    SOUNDFONTS,
    TRAINING_SOUNDFONTS,
    default_soundfont,
    installed_soundfont,
)

__all__ = ["SOUNDFONTS", "TRAINING_SOUNDFONTS", "EVALUATION_SOUNDFONTS", "FluidConfig",
           "FluidVariation", "VoiceUnavailable", "available_soundfonts", "controls_to_midi",
           "draw_variation", "fluidsynth_setup", "render_fluidsynth", "soundfont_path"]

CELLO_PROGRAM = 42  # zero-based GM program number (43 "Cello" one-based)
BEND_RANGE_SEMITONES = 2.0  # the GM default pitch-bend range (plain MIDI, no variation)
TICKS_PER_BEAT = 480
TEMPO_US = 500_000  # 120 bpm: 960 ticks per second
_INSTALL_HINT = {"timgm6mb": "timgm6mb-soundfont", "csound_gm": "csound-soundfont",
                 "opl3": "opl3-soundfont", "fluidr3": "fluid-soundfont-gm",
                 "musescore_general": "musescore-general-soundfont-small"}


class VoiceUnavailable(RuntimeError):
    """The voice needs software that is not installed here."""


@dataclass(frozen=True)
class FluidConfig:
    """How the controls are played on a sampled cello; the ranges are what a seed draws from."""

    gain: float = 0.6  # fluidsynth's master gain
    bend_range_semitones: int = 12  # set by RPN 0: slides stay bends, not new attacks
    bend_rate_hz: float = 100.0  # pitch-bend messages per second (vibrato is ~5-6 Hz)
    velocity_soft: tuple[int, int] = (28, 48)  # note-on velocity at loudness 0 ...
    velocity_loud: tuple[int, int] = (104, 127)  # ... and at loudness 1
    velocity_gamma: tuple[float, float] = (0.7, 1.4)  # curvature of velocity vs loudness
    expression_floor: tuple[float, float] = (0.25, 0.45)  # CC 11 at loudness 0 (of 127)
    expression_gamma: tuple[float, float] = (0.6, 1.1)
    slur_velocity_drop: tuple[int, int] = (8, 20)  # a slurred note change attacks softer
    level_db: tuple[float, float] = (-3.0, 3.0)  # around target_rms
    # RMS of the sounding part of a seeded rendering: the fonts' own levels differ by ~8 dB,
    # a recording's level is set by whoever records it. None: fluidsynth's level as it comes.
    target_rms: float | None = 0.05


@dataclass(frozen=True)
class FluidVariation:
    """One seed's draw from a FluidConfig's ranges (everything stays within the written music:
    the same program, pitch, onsets and dynamics)."""

    velocity_soft: int
    velocity_loud: int
    velocity_gamma: float
    expression_floor: float
    expression_gamma: float
    slur_velocity_drop: int
    level_db: float


def draw_variation(rng: np.random.Generator, config: FluidConfig | None = None
                   ) -> FluidVariation:
    cfg = config or FluidConfig()
    return FluidVariation(
        velocity_soft=int(rng.integers(cfg.velocity_soft[0], cfg.velocity_soft[1] + 1)),
        velocity_loud=int(rng.integers(cfg.velocity_loud[0], cfg.velocity_loud[1] + 1)),
        velocity_gamma=float(rng.uniform(*cfg.velocity_gamma)),
        expression_floor=float(rng.uniform(*cfg.expression_floor)),
        expression_gamma=float(rng.uniform(*cfg.expression_gamma)),
        slur_velocity_drop=int(rng.integers(cfg.slur_velocity_drop[0],
                                            cfg.slur_velocity_drop[1] + 1)),
        level_db=float(rng.uniform(*cfg.level_db)))


def available_soundfonts() -> dict[str, Path]:
    """Registered fonts installed here (training fonts only where their hash matches)."""
    found = {name: installed_soundfont(name) for name in SOUNDFONTS}
    return {name: path for name, path in found.items() if path is not None}


def soundfont_path(soundfont: str) -> Path:
    """The file of a registry name ("timgm6mb", "sf:fluidr3") or of a path; VoiceUnavailable
    where it is not installed."""
    name = soundfont[len(SF_PREFIX):] if soundfont.startswith(SF_PREFIX) else soundfont
    if name in SOUNDFONTS:
        path = installed_soundfont(name)
        if path is None:
            where = ", ".join(SOUNDFONTS[name].locations)
            raise VoiceUnavailable(f"soundfont {name!r} is not installed (Debian package "
                                   f"{_INSTALL_HINT.get(name, name)}; looked in {where})")
        return path
    path = Path(name).expanduser()
    if not path.is_file():
        raise VoiceUnavailable(f"soundfont {name!r}: no such file, and not one of "
                               f"{', '.join(SOUNDFONTS)}")
    return path


def fluidsynth_setup() -> tuple[str, str] | None:
    """(binary, soundfont file) of the plain "fluidsynth" voice when both exist, else None:
    ELGAR_SOUNDFONT, else a training font, else an evaluation font."""
    binary = shutil.which("fluidsynth")
    font = default_soundfont()
    if not binary or font is None:
        return None
    try:
        return binary, str(soundfont_path(font))
    except VoiceUnavailable:
        return None


def _var_len(value: int) -> bytes:
    out = [value & 0x7F]
    value >>= 7
    while value:
        out.append(0x80 | (value & 0x7F))
        value >>= 7
    return bytes(reversed(out))


def _smf(events: list[tuple[int, bytes]]) -> bytes:
    """A format-0 standard MIDI file from (tick, message) pairs (stable-sorted by tick)."""
    track = bytearray(b"\x00\xff\x51\x03" + TEMPO_US.to_bytes(3, "big"))
    last = 0
    for tick, message in sorted(events, key=lambda e: e[0]):
        track += _var_len(tick - last) + message
        last = tick
    track += b"\x00\xff\x2f\x00"
    header = b"MThd" + struct.pack(">IHHH", 6, 0, 1, TICKS_PER_BEAT)
    return header + b"MTrk" + struct.pack(">I", len(track)) + bytes(track)


def _plain_midi(controls) -> bytes:
    """Frame-rate MIDI at the GM bend range, fixed velocity: no expression model."""
    ticks_per_frame = TICKS_PER_BEAT * 1e6 / TEMPO_US / controls.fps
    events: list[tuple[int, bytes]] = [(0, bytes([0xC0, CELLO_PROGRAM]))]
    sounding = controls.sounding
    key = None
    midi_pitch = 69 + 12 * np.log2(np.where(sounding, controls.f0_hz, 440.0) / 440.0)
    for t in range(len(controls)):
        tick = int(round(t * ticks_per_frame))
        midi = midi_pitch[t]
        new_note = sounding[t] and (key is None or controls.note_on[t]
                                    or abs(midi - key) > BEND_RANGE_SEMITONES - 0.5)
        if key is not None and (not sounding[t] or new_note):
            events.append((tick, bytes([0x80, key, 0])))
            key = None
        if not sounding[t]:
            continue
        if new_note:
            key = int(np.clip(round(midi), 0, 127))
        bend = int(np.clip(8192 + (midi - key) / BEND_RANGE_SEMITONES * 8192, 0, 16383))
        events.append((tick, bytes([0xE0, bend & 0x7F, bend >> 7])))
        events.append((tick, bytes([0xB0, 11, int(np.clip(controls.loudness[t], 0, 1) * 127)])))
        if new_note:
            events.append((tick, bytes([0x90, key, 96])))
    if key is not None:
        events.append((int(round(len(controls) * ticks_per_frame)), bytes([0x80, key, 0])))
    return _smf(events)


def _note_spans(controls) -> list[tuple[int, int, bool]]:
    """(start frame, end frame exclusive, slurred) of every sounding note: a note starts at a
    note_on or where sound begins, and ends at the next start or where sound stops. Slurred:
    it follows a sounding note in the same bow direction."""
    sounding = controls.sounding
    spans: list[tuple[int, int, bool]] = []
    start = None
    for t in range(len(controls) + 1):
        on = t < len(controls) and sounding[t]
        begins = on and (start is None or controls.note_on[t])
        if start is not None and (not on or begins):
            spans.append((start, t, False))
            start = None
        if begins:
            start = t
    out = []
    for k, (a, e, _) in enumerate(spans):
        prev = spans[k - 1] if k else None
        slurred = bool(prev is not None and prev[1] == a and np.sign(controls.bow_speed[a])
                       == np.sign(controls.bow_speed[a - 1]) != 0)
        out.append((a, e, slurred))
    return out


def controls_to_midi(controls, variation: FluidVariation | None = None, seed: int = 0,
                     config: FluidConfig | None = None) -> bytes:
    """A standard MIDI file (format 0) for `controls` (a SoundControls).

    Without a variation: frame-rate bends and CC 11, velocity 96 (a literal reading). With one:
    the expression model's pitch (vibrato, attack inflection, slides; drawn from `seed`) as
    bends at `config.bend_rate_hz`, and the variation's velocity and expression curves.
    """
    if variation is None:
        return _plain_midi(controls)
    from elgar_phys.synth.expression import ExpressionConfig, performance_curves

    cfg = config or FluidConfig()
    fps = controls.fps
    ticks_per_s = TICKS_PER_BEAT * 1e6 / TEMPO_US
    # Onsets as the numpy voices place them: frame t is centred at t / fps.
    def tick_of_frame(t: float) -> int:
        return int(round(max(t - 0.5, 0.0) / fps * ticks_per_s))

    rate = 2000
    curves = performance_curves(controls, rate * 8, np.random.default_rng(seed),
                                ExpressionConfig())  # control rate 2 kHz
    curve_hz = curves.f0_hz
    curve_t = np.arange(curve_hz.size) / rate
    r = cfg.bend_range_semitones
    events: list[tuple[int, bytes]] = [
        (0, bytes([0xC0, CELLO_PROGRAM])),
        (0, bytes([0xB0, 101, 0])), (0, bytes([0xB0, 100, 0])),  # RPN 0: bend range
        (0, bytes([0xB0, 6, r])), (0, bytes([0xB0, 38, 0])),
        (0, bytes([0xB0, 101, 127])), (0, bytes([0xB0, 100, 127])),
        (0, bytes([0xB0, 91, 0])), (0, bytes([0xB0, 93, 0])),  # no reverb or chorus send
        (0, bytes([0xB0, 7, 100]))]
    v = variation

    def velocity(loud: float) -> int:
        return int(np.clip(round(v.velocity_soft + (v.velocity_loud - v.velocity_soft)
                                 * loud ** v.velocity_gamma), 1, 127))

    def expression(loud: float) -> int:
        return int(np.clip(round(127 * (v.expression_floor + (1 - v.expression_floor)
                                        * loud ** v.expression_gamma)), 0, 127))

    step = 1.0 / cfg.bend_rate_hz
    for a, e, slurred in _note_spans(controls):
        written = 69 + 12 * np.log2(np.median(controls.f0_hz[a:e]) / 440.0)
        key = int(np.clip(round(written), 0, 127))
        on, off = tick_of_frame(a), tick_of_frame(e)
        t0, t1 = on / ticks_per_s, off / ticks_per_s
        times = np.arange(t0, max(t1, t0 + 1e-6), step)
        hz = np.interp(times, curve_t, curve_hz)
        semis = 69 + 12 * np.log2(np.maximum(hz, 1e-3) / 440.0) - key
        bends = np.clip(np.round(8192 + semis / r * 8192), 0, 16383).astype(int)
        loud = np.interp(times * fps, np.arange(len(controls)), controls.loudness)
        last_bend = last_cc = None
        for k, (tt, b, lo) in enumerate(zip(times, bends, loud, strict=True)):
            tick = on if k == 0 else int(round(tt * ticks_per_s))
            if b != last_bend:
                events.append((tick, bytes([0xE0, b & 0x7F, b >> 7])))
                last_bend = b
            cc = expression(float(lo))
            if cc != last_cc:
                events.append((tick, bytes([0xB0, 11, cc])))
                last_cc = cc
        vel = velocity(float(controls.loudness[a]))
        if slurred:
            vel = max(1, vel - v.slur_velocity_drop)
        events.append((on, bytes([0x90, key, vel])))
        events.append((max(off, on + 1), bytes([0x80, key, 0])))
    # Offs before ons at one tick, bends and CC first: a stable sort on (tick, kind).
    order = {0x80: 0, 0xE0: 1, 0xB0: 1, 0xC0: 1, 0x90: 2}
    events.sort(key=lambda ev: (ev[0], order[ev[1][0] & 0xF0]))
    return _smf(events)


def render_fluidsynth(controls, sr: int, soundfont: str | None = None, seed: int | None = None,
                      config: FluidConfig | None = None) -> np.ndarray:
    """Render `controls` with the cello of `soundfont` (registry name, "sf:<name>" or a file;
    None: the plain "fluidsynth" voice's font); float64 mono samples, len(controls) / fps s.

    With a seed, the performance varies by `draw_variation` and carries the expression model's
    vibrato; without one it is the literal frame-rate reading."""
    cfg = config or FluidConfig()
    binary = shutil.which("fluidsynth")
    if binary is None:
        raise VoiceUnavailable("the sampled-cello voices need the fluidsynth program "
                               "(Debian package fluidsynth)")
    if soundfont is None:
        setup = fluidsynth_setup()
        if setup is None:
            raise VoiceUnavailable("voice 'fluidsynth' needs a General MIDI soundfont (e.g. "
                                   "Debian package timgm6mb-soundfont, or set ELGAR_SOUNDFONT)")
        font = Path(setup[1])
    else:
        font = soundfont_path(soundfont)
    from elgar_phys.audio.decode import load_audio

    variation = None if seed is None else draw_variation(np.random.default_rng([seed, 7]), cfg)
    midi = controls_to_midi(controls, variation, 0 if seed is None else seed, cfg)
    level = 1.0 if variation is None else 10 ** (variation.level_db / 20)
    with tempfile.TemporaryDirectory() as tmp:
        midi_path, wav_path = Path(tmp, "in.mid"), Path(tmp, "out.wav")
        midi_path.write_bytes(midi)
        # Dynamic sample loading: an .sf3 font decodes only the samples the cello uses.
        subprocess.run([binary, "-ni", "-q", "-R", "0", "-C", "0", "-g", f"{cfg.gain:g}",
                        "-o", "synth.dynamic-sample-loading=1",
                        "-r", str(int(sr)), "-F", str(wav_path), str(font), str(midi_path)],
                       check=True, capture_output=True)
        samples, _ = load_audio(wav_path, sr)
    n = int(round(len(controls) * sr / controls.fps))
    samples = np.asarray(samples, dtype=np.float64)[:n]
    samples = np.pad(samples, (0, max(0, n - samples.size)))
    if variation is not None and cfg.target_rms is not None:
        frame = np.minimum((np.arange(n) * controls.fps / sr).astype(np.int64),
                           len(controls) - 1)
        gate = controls.sounding[frame]
        rms = float(np.sqrt(np.mean(samples[gate] ** 2))) if gate.any() else 0.0
        if rms > 0:
            samples *= cfg.target_rms / rms
    return samples * level
