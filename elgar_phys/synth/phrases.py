"""Small hand-made and random phrases as SoundControls, for checking and timing the voices.

Not a score generator: notes are given (or drawn) directly as pitch, duration, dynamic and bow
direction, on the string a cellist would most likely use.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from elgar_phys.synth.expression import open_string_hz
from elgar_phys.synth.sound import SoundControls

C2_HZ = 65.406
A5_HZ = 880.0


@dataclass(frozen=True)
class PhraseNote:
    f0_hz: float  # 0 for a rest
    seconds: float
    loudness: float = 0.55
    bow: int = 1  # +1 down-bow, -1 up-bow
    slur: bool = False  # continues the previous note's bow (no bow change; note_on still set)
    string: int | None = None  # None: the highest string whose open pitch is at or below f0


def default_string(f0_hz: float) -> int:
    """The highest string that can play f0 (its open pitch at or a little below it)."""
    open_hz = open_string_hz()
    return int(np.flatnonzero(open_hz <= f0_hz * 1.003)[-1]) if f0_hz >= open_hz[0] / 1.003 \
        else 0


def controls_from_notes(notes: Sequence[PhraseNote], fps: float = 30.0) -> SoundControls:
    """Frames for the notes in order; a note's bow speed follows its dynamic and direction."""
    f0, string, loud, speed, note_on = [], [], [], [], []
    for note in notes:
        frames = max(1, int(round(note.seconds * fps)))
        rest = note.f0_hz <= 0
        f0 += [0.0 if rest else note.f0_hz] * frames
        string += [-1 if rest else (default_string(note.f0_hz) if note.string is None
                                    else note.string)] * frames
        loud += [0.0 if rest else note.loudness] * frames
        speed += [0.0 if rest else note.bow * (0.12 + 0.5 * note.loudness)] * frames
        note_on += [not rest] + [False] * (frames - 1)  # slurred notes start too
    return SoundControls(fps=fps, f0_hz=np.array(f0), string=np.array(string),
                         loudness=np.array(loud), bow_speed=np.array(speed),
                         note_on=np.array(note_on))


def random_notes(rng: np.random.Generator, count: int, lo_hz: float = C2_HZ,
                 hi_hz: float = A5_HZ, open_share: float = 0.15) -> list[PhraseNote]:
    """A random melody: stepwise and leaping semitones in [lo_hz, hi_hz], mixed durations,
    dynamics, bowings, slurs, some rests and open strings."""
    lo = int(np.ceil(12 * np.log2(lo_hz / 440.0) - 1e-6))
    hi = int(np.floor(12 * np.log2(hi_hz / 440.0) + 1e-6))
    key = int(rng.integers(lo, hi + 1))
    bow = 1
    notes: list[PhraseNote] = []
    open_hz = open_string_hz()
    for _ in range(count):
        if rng.random() < 0.08:
            notes.append(PhraseNote(0.0, float(rng.uniform(0.15, 0.5))))
        step = int(rng.choice([-12, -7, -5, -3, -2, -1, 1, 2, 3, 5, 7, 12]))
        key = key + step if lo <= key + step <= hi else key - step
        f0 = 440.0 * 2 ** (key / 12)
        if rng.random() < open_share:
            f0 = float(rng.choice(open_hz[(open_hz >= lo_hz / 1.01) & (open_hz <= hi_hz)]))
            key = int(round(12 * np.log2(f0 / 440.0)))
        slur = bool(notes) and notes[-1].f0_hz > 0 and rng.random() < 0.3
        bow = bow if slur else -bow
        notes.append(PhraseNote(f0, float(rng.choice([0.2, 0.3, 0.5, 0.8, 1.2, 1.8])),
                                float(rng.uniform(0.15, 1.0)), bow, slur))
    return notes


def steady_frames(controls: SoundControls, margin: int = 1) -> np.ndarray:
    """(T,) bool: sounding frames at least `margin` frames away from any note start, pitch
    change or silence boundary (where a frame's analysis window straddles two notes)."""
    sounding = controls.sounding
    f0 = np.where(sounding, controls.f0_hz, 0.0)
    edge = controls.note_on | (np.diff(f0, prepend=0.0) != 0) | (np.diff(
        sounding.astype(np.int8), prepend=0) != 0)
    edge |= np.diff(sounding.astype(np.int8), append=0) != 0  # last sounding frame
    near = np.convolve(edge.astype(float), np.ones(2 * margin + 1), "same") > 0
    return sounding & ~near


def f0_recovery(controls: SoundControls, samples: np.ndarray, sr: int, pitch_config=None,
                tolerance_cents: float = 50.0, margin: int = 1) -> dict[str, float]:
    """How well a pitch tracker recovers the controls' pitch from rendered audio.

    "steady": share of steady_frames(controls, margin) tracked voiced and within tolerance;
    "sounding": the same over all sounding frames; "silent_voiced": share of silent frames
    (f0 = 0, at least `margin` frames from sound) the tracker calls voiced.
    """
    from elgar_phys.audio.f0 import PitchConfig, estimate_f0
    from elgar_phys.core.pitch import within_cents

    config = pitch_config or PitchConfig(model="tiny", fps=controls.fps)
    track = estimate_f0(np.asarray(samples, dtype=np.float32), sr, config)
    count = min(len(track), len(controls))
    f0 = track.f0_hz[:count]
    ok = track.voiced[:count] & within_cents(f0, controls.f0_hz[:count], tolerance_cents)
    steady = steady_frames(controls, margin)[:count]
    sounding = controls.sounding[:count]
    silent = ~(np.convolve(sounding.astype(float), np.ones(2 * margin + 1), "same") > 0)
    return {"steady": float(ok[steady].mean()) if steady.any() else float("nan"),
            "sounding": float(ok[sounding].mean()) if sounding.any() else float("nan"),
            "silent_voiced": float(track.voiced[:count][silent].mean()) if silent.any()
            else float("nan"),
            "steady_frames": int(steady.sum())}
