"""Scores for the synthetic cellist: a monophonic line of notes and rests, generated or read
from MIDI.

Times are in beats at one tempo; a note carries its MIDI pitch (None for a rest), its loudness
at start and end (hairpins interpolate between them) and a slur group: consecutive notes with the
same group id (>= 0) are played in one bow stroke.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from elgar_phys.errors import UsageError

LOWEST_PITCH = 36  # C2, the open C string
HIGHEST_PITCH = 81  # A5, two octaves above the open A string (thumb position)

# Loudness 0..1 of the dynamic marks (pp ~0.2, mf ~0.55, ff 1.0 as the sound controls read it).
DYNAMICS: dict[str, float] = {"pp": 0.2, "p": 0.33, "mp": 0.45, "mf": 0.55, "f": 0.75, "ff": 1.0}
# MIDI velocities of the same marks, as notation programs commonly write them.
_MARK_VELOCITY = (33, 49, 64, 80, 96, 112)


def velocity_to_loudness(velocity: float | np.ndarray) -> np.ndarray:
    """MIDI velocity 1..127 -> loudness 0..1, piecewise linear through the dynamic marks."""
    return np.interp(velocity, (1,) + _MARK_VELOCITY + (127,),
                     (0.1,) + tuple(DYNAMICS.values()) + (1.0,))


def loudness_to_velocity(loudness: float | np.ndarray) -> np.ndarray:
    """Inverse of `velocity_to_loudness` (rounded to whole velocities)."""
    v = np.interp(loudness, (0.1,) + tuple(DYNAMICS.values()),
                  (1,) + _MARK_VELOCITY)
    return np.clip(np.round(v), 1, 127).astype(np.int64)


def dynamic_name(loudness: float) -> str:
    """The dynamic mark nearest a loudness."""
    return min(DYNAMICS, key=lambda k: abs(DYNAMICS[k] - loudness))


@dataclass(frozen=True)
class ScoreNote:
    """One note or rest; times in beats."""

    pitch: int | None  # MIDI pitch; None for a rest
    start: float
    duration: float
    dynamic: float = DYNAMICS["mf"]  # loudness 0..1 at the note's start
    dynamic_end: float | None = None  # loudness at its end (hairpins); None: as at the start
    slur: int = -1  # slur group; -1 = a bow of its own
    # The stroke this note starts goes down (1) or up (-1); 0: the bowing planner chooses. A
    # direction that would make two strokes in one direction without a rest between is ignored.
    bow: int = 0

    @property
    def is_rest(self) -> bool:
        return self.pitch is None

    @property
    def end(self) -> float:
        return self.start + self.duration

    @property
    def loudness_end(self) -> float:
        return self.dynamic if self.dynamic_end is None else self.dynamic_end


@dataclass(frozen=True)
class Score:
    """A monophonic cello line at one tempo; notes are sorted and do not overlap."""

    notes: tuple[ScoreNote, ...]
    tempo_bpm: float = 90.0
    beats_per_bar: int = 4

    def __post_init__(self) -> None:
        object.__setattr__(self, "notes", tuple(self.notes))
        if not self.notes:
            raise ValueError("a score needs at least one note")
        if not (np.isfinite(self.tempo_bpm) and self.tempo_bpm > 0):
            raise ValueError("tempo_bpm must be positive")
        for a, b in zip(self.notes[:-1], self.notes[1:], strict=True):
            if b.start < a.end - 1e-6:
                raise ValueError("score notes must be sorted and must not overlap")
        for n in self.notes:
            if not n.duration > 0:
                raise ValueError("note durations must be positive")
            if n.is_rest and n.slur >= 0:
                raise ValueError("a rest cannot be slurred")

    @property
    def seconds_per_beat(self) -> float:
        return 60.0 / self.tempo_bpm

    @property
    def duration_beats(self) -> float:
        return self.notes[-1].end

    @property
    def duration_s(self) -> float:
        return self.duration_beats * self.seconds_per_beat

    @property
    def pitches(self) -> list[int]:
        return [n.pitch for n in self.notes if n.pitch is not None]


# ---- generation ------------------------------------------------------------------------------

_MODES = {
    "major": (0, 2, 4, 5, 7, 9, 11),
    "minor": (0, 2, 3, 5, 7, 8, 10),
    "harmonic minor": (0, 2, 3, 5, 7, 8, 11),
}


@dataclass(frozen=True)
class ScoreConfig:
    """What `generate_score` writes: length, tempo range, register and the passage mix."""

    duration_s: float = 20.0
    tempo_bpm: tuple[float, float] = (50.0, 160.0)
    lowest: int = LOWEST_PITCH
    highest: int = HIGHEST_PITCH
    beats_per_bar: int = 4
    # Relative weights of scale runs, arpeggios and melodies.
    passage_weights: dict[str, float] = field(
        default_factory=lambda: {"scale": 0.35, "arpeggio": 0.25, "melody": 0.4})
    high_register_prob: float = 0.15  # a passage reaching the thumb-position register
    slur_prob: float = 0.55  # a passage played with slurs
    rest_prob: float = 0.55  # a rest after a passage
    hairpin_prob: float = 0.5  # a crescendo or diminuendo over a passage
    min_note_s: float = 0.15  # shortest note written (fast passages are still playable)
    max_slur_s: float = 3.5  # longest slur, so that one bow can hold it

    def __post_init__(self) -> None:
        if self.duration_s <= 0:
            raise ValueError("duration_s must be positive")
        if not LOWEST_PITCH <= self.lowest < self.highest <= HIGHEST_PITCH:
            raise ValueError(f"register must lie within {LOWEST_PITCH}..{HIGHEST_PITCH}")
        if self.highest - self.lowest < 12:
            raise ValueError("register must span at least an octave")


class _Writer:
    """Appends passages to a growing note list (times in beats)."""

    def __init__(self, rng: np.random.Generator, cfg: ScoreConfig, tempo: float):
        self.rng, self.cfg, self.tempo = rng, cfg, tempo
        self.notes: list[ScoreNote] = []
        self.t = 0.0
        self.slur_id = 0
        tonic = int(rng.integers(12))
        mode = _MODES[str(rng.choice(list(_MODES)))]
        self.scale = np.array([p for p in range(cfg.lowest, cfg.highest + 1)
                               if (p - tonic) % 12 in mode])
        self.tonic_degrees = np.array([i for i, p in enumerate(self.scale)
                                       if (p - tonic) % 12 == 0])
        # The rhythmic unit of the piece: as short as the tempo allows a note to be.
        beat_s = 60.0 / tempo
        units = [u for u in (0.25, 0.5, 1.0) if u * beat_s >= cfg.min_note_s]
        self.unit = float(units[min(int(rng.integers(2)), len(units) - 1)])

    # -- pitches (as indices into the scale) --

    def _start_degree(self, span: int) -> int:
        """A starting degree that leaves room for `span` degrees above it; high passages reach
        the top of the register, the rest stay below ~E4 where most cello writing lies."""
        n = len(self.scale)
        top = n - 1 - span
        if top <= 0:
            return 0
        if self.rng.random() < self.cfg.high_register_prob:
            lo = max(0, int(np.searchsorted(self.scale, 64)) - span // 2)
            return int(self.rng.integers(min(lo, top), top + 1))
        cap = min(top, max(0, int(np.searchsorted(self.scale, 64)) - span // 2))
        return int(self.rng.integers(0, cap + 1))

    def _scale_run(self) -> list[int]:
        length = int(self.rng.choice([8, 8, 15]))
        start = self._start_degree(length)
        near = self.tonic_degrees[np.argmin(np.abs(self.tonic_degrees - start))]
        start = int(near) if near + length < len(self.scale) else start
        up = list(range(start, start + length))
        kind = self.rng.integers(3)
        return up if kind == 0 else up[::-1] if kind == 1 else up + up[-2::-1]

    def _arpeggio(self) -> list[int]:
        root = int(self.rng.choice([0, 3, 4, 5]))  # I, IV, V, vi
        octaves = int(self.rng.integers(1, 3))
        span = 7 * octaves
        start = self._start_degree(span)
        start = start - (start % 7) + root if start - (start % 7) + root + span < len(
            self.scale) else start
        degs = [start + o * 7 + d for o in range(octaves) for d in (0, 2, 4)] + [start + span]
        degs = [d for d in degs if 0 <= d < len(self.scale)]
        return degs if self.rng.random() < 0.5 else degs[::-1]

    def _melody(self) -> list[int]:
        length = int(self.rng.integers(6, 17))
        d = self._start_degree(8) + int(self.rng.integers(0, 4))
        degs = [d]
        pending = 0  # direction owed after a leap
        for _ in range(length - 1):
            r = self.rng.random()
            if pending:
                step = pending
                pending = 0
            elif r < 0.6:
                step = int(self.rng.choice([-1, 1]))
            elif r < 0.65:
                step = 0
            elif r < 0.95:
                step = int(self.rng.choice([-4, -3, -2, 2, 3, 4]))
                pending = -int(np.sign(step))  # a leap is answered by a step back
            else:
                step = int(self.rng.choice([-7, 7]))
                pending = -int(np.sign(step))
            d = degs[-1] + step
            if not 0 <= d < len(self.scale):
                d = degs[-1] - step
            degs.append(int(np.clip(d, 0, len(self.scale) - 1)))
        return degs

    # -- rhythm, slurs, dynamics --

    def _rhythm(self, kind: str, count: int) -> list[float]:
        u = self.unit
        if kind == "melody":
            durs = [float(self.rng.choice([u, u, 2 * u, 2 * u, 3 * u, 4 * u]))
                    for _ in range(count)]
        else:
            durs = [u] * count
        durs[-1] = max(durs[-1], float(self.rng.choice([2 * u, 3 * u, 4 * u])), 0.5)
        return durs

    def _slurs(self, kind: str, durs: list[float]) -> list[int]:
        groups = [-1] * len(durs)
        if self.rng.random() >= self.cfg.slur_prob:
            return groups
        sizes = {"scale": [2, 4, 4], "arpeggio": [3, 4], "melody": [1, 2, 2, 3]}[kind]
        beat_s = 60.0 / self.tempo
        i = 0
        while i < len(durs):
            size = int(self.rng.choice(sizes))
            j = i
            total = 0.0
            while j < min(i + size, len(durs)) and (total + durs[j]) * beat_s <= \
                    self.cfg.max_slur_s:
                total += durs[j]
                j += 1
            if j - i >= 2:
                for k in range(i, j):
                    groups[k] = self.slur_id
                self.slur_id += 1
            i = max(j, i + 1)
        return groups

    def _dynamics(self, count: int) -> tuple[np.ndarray, np.ndarray]:
        levels = list(DYNAMICS.values())
        k = int(self.rng.integers(len(levels)))
        start = end = levels[k]
        if self.rng.random() < self.cfg.hairpin_prob:
            move = int(self.rng.choice([-2, -1, 1, 2]))
            end = levels[int(np.clip(k + move, 0, len(levels) - 1))]
        ramp = np.linspace(start, end, count + 1)
        return ramp[:-1], ramp[1:]

    def passage(self) -> None:
        kinds = list(self.cfg.passage_weights)
        w = np.array([self.cfg.passage_weights[k] for k in kinds], dtype=np.float64)
        kind = str(self.rng.choice(kinds, p=w / w.sum()))
        degs = {"scale": self._scale_run, "arpeggio": self._arpeggio,
                "melody": self._melody}[kind]()
        durs = self._rhythm(kind, len(degs))
        slurs = self._slurs(kind, durs)
        dyn, dyn_end = self._dynamics(len(degs))
        for d, dur, s, a, b in zip(degs, durs, slurs, dyn, dyn_end, strict=True):
            self.notes.append(ScoreNote(int(self.scale[d]), self.t, dur, float(a),
                                        float(b) if abs(b - a) > 1e-9 else None, s))
            self.t += dur

    def rest(self) -> None:
        if self.rng.random() >= self.cfg.rest_prob:
            return
        bar = self.cfg.beats_per_bar
        to_bar = (-self.t) % bar
        if 0 < to_bar <= 2 and self.rng.random() < 0.6:
            dur = to_bar  # the next passage starts on a downbeat
        else:
            dur = float(self.rng.choice([0.5, 1.0, 1.0, 2.0]))
        dur = max(dur, self.cfg.min_note_s * self.tempo / 60.0)
        self.notes.append(ScoreNote(None, self.t, dur, 0.0))
        self.t += dur


def generate_score(rng: np.random.Generator, config: ScoreConfig | None = None) -> Score:
    """A cello piece of `config.duration_s` seconds: scale runs, arpeggios and melodies (steps
    and answered leaps) in one key, with slurs, rests and dynamics; deterministic for `rng`."""
    cfg = config or ScoreConfig()
    lo, hi = cfg.tempo_bpm
    tempo = float(np.round(rng.uniform(lo, hi)))
    w = _Writer(rng, cfg, tempo)
    limit = cfg.duration_s * tempo / 60.0
    while w.t < limit:
        w.passage()
        w.rest()
    return Score(_cut(w.notes, limit, cfg.min_note_s * tempo / 60.0), tempo, cfg.beats_per_bar)


def _cut(notes: list[ScoreNote], limit: float, min_beats: float) -> tuple[ScoreNote, ...]:
    """Notes up to `limit` beats, the last one shortened to end there (or dropped if it would be
    too short, its predecessor lengthened instead)."""
    kept = [n for n in notes if n.start < limit - 1e-9]
    if len(kept) > 1 and limit - kept[-1].start < min_beats:
        kept.pop()
    last = kept[-1]
    kept[-1] = replace(last, duration=limit - last.start)
    if len(kept) < 2 or kept[-2].slur != last.slur:  # a slur cut down to one note
        kept[-1] = replace(kept[-1], slur=-1)
    return tuple(kept)


# ---- MIDI ------------------------------------------------------------------------------------

_PERCUSSION_CHANNEL = 9
_CHORD_S = 0.03  # notes starting this close together are one chord: the highest is kept
_LEGATO_TAIL_S = 0.25  # a note still sounding this long into the next one is held, not legato
_MIN_NOTE_S = 0.03  # shorter notes (grace-note noise) are dropped
_MIN_REST_S = 0.1  # shorter gaps are closed by lengthening the note before them


@dataclass
class _MidiNote:
    pitch: int
    start: float  # seconds
    end: float
    velocity: int
    legato_from_previous: bool = False


def _read_midi_notes(path: Path) -> tuple[list[_MidiNote], float, int, float]:
    """Every note of every track in seconds, the first tempo (bpm), beats per bar and the end
    of the file (s)."""
    import mido

    try:
        midi = mido.MidiFile(str(path))
        merged = mido.merge_tracks(midi.tracks)
    except EOFError:
        raise UsageError(f"{path}: not a readable MIDI file (it ends early)") from None
    except (OSError, ValueError, KeyError, IndexError, TypeError) as err:
        raise UsageError(f"{path}: not a readable MIDI file ({err or type(err).__name__})"
                         ) from None
    if midi.type == 2:
        raise UsageError(f"{path}: MIDI type 2 (independent sequences) is not supported")
    tempo_us, first_tempo, beats_per_bar = 500000, None, 4
    now, notes = 0.0, []
    sounding: dict[tuple[int, int], list[tuple[float, int]]] = {}
    tpb = midi.ticks_per_beat or 480
    for msg in merged:
        now += mido.tick2second(msg.time, tpb, tempo_us)
        if msg.type == "set_tempo" and msg.tempo > 0:
            tempo_us = msg.tempo
            first_tempo = first_tempo or mido.tempo2bpm(msg.tempo)
        elif msg.type == "time_signature" and not notes and not sounding:
            beats_per_bar = int(msg.numerator)
        elif msg.type in ("note_on", "note_off") and msg.channel != _PERCUSSION_CHANNEL:
            key = (msg.channel, msg.note)
            if msg.type == "note_on" and msg.velocity > 0:
                sounding.setdefault(key, []).append((now, msg.velocity))
            elif sounding.get(key):
                start, vel = sounding[key].pop(0)
                notes.append(_MidiNote(msg.note, start, now, vel))
    for (_, pitch), started in sounding.items():  # notes never released end with the file
        notes += [_MidiNote(pitch, s, now, v) for s, v in started]
    return notes, float(first_tempo or 120.0), beats_per_bar, now


def _monophonic(notes: list[_MidiNote]) -> tuple[list[_MidiNote], list[_MidiNote]]:
    """(the top line, the notes left out of it): of a chord the highest note; a note entering
    while the previous one still sounds either cuts it (legato, or a higher voice) or lies
    under it and is left out."""
    line: list[_MidiNote] = []
    dropped: list[_MidiNote] = []
    for n in sorted(notes, key=lambda n: (n.start, -n.pitch)):
        if n.end - n.start < _MIN_NOTE_S:
            continue
        if line and n.start < line[-1].end - 1e-6:
            prev = line[-1]
            if n.start - prev.start < _CHORD_S:
                dropped.append(n)
                continue
            tail = prev.end - n.start
            if n.pitch < prev.pitch and tail > min(_LEGATO_TAIL_S, 0.5 * (n.end - n.start)):
                dropped.append(n)
                continue
            prev.end = n.start
            n.legato_from_previous = True
        line.append(n)
    return line, dropped


def note_name(pitch: int) -> str:
    """MIDI number -> scientific pitch name (36 -> "C2")."""
    names = ("C", "C#", "D", "D#", "E", "F", "F#", "G", "G#", "A", "A#", "B")
    return f"{names[pitch % 12]}{pitch // 12 - 1}"


def _into_range(pitch: int) -> int:
    while pitch < LOWEST_PITCH:
        pitch += 12
    while pitch > HIGHEST_PITCH:
        pitch -= 12
    return pitch


def score_from_midi(path: str | Path) -> Score:
    """A monophonic line from a MIDI file: the highest note where notes overlap (the others
    named in a warning), tempo from the
    file (the first tempo; later changes are kept in the note times), velocity as dynamic,
    legato overlaps as slurs. Notes outside C2..A5 move by octaves into it, with a warning.
    Unreadable files raise `UsageError`."""
    path = Path(path)
    if not path.is_file():
        raise UsageError(f"{path}: no such MIDI file")
    raw, bpm, beats_per_bar, file_end = _read_midi_notes(path)
    line, dropped = _monophonic(raw)
    if not line:
        raise UsageError(f"{path}: no notes in the MIDI file")
    if dropped:  # double stops are not played: the performer bows one string at a time
        shown = ", ".join(f"{note_name(n.pitch)} at {n.start:.2f} s" for n in dropped[:8])
        more = f" and {len(dropped) - 8} more" if len(dropped) > 8 else ""
        warnings.warn(f"{path}: {len(dropped)} note(s) under the top line of chords or "
                      f"overlapping voices left out (one string at a time): {shown}{more}",
                      stacklevel=2)
    moved = sum(_into_range(n.pitch) != n.pitch for n in line)
    if moved:
        warnings.warn(f"{path}: {moved} note(s) outside C2..A5 moved by octaves into range",
                      stacklevel=2)
    beat = 60.0 / bpm
    out: list[ScoreNote] = []
    slur, group = -1, 0
    t = 0.0
    for n in line:
        gap = n.start - t
        if gap >= _MIN_REST_S:
            out.append(ScoreNote(None, t / beat, gap / beat, 0.0))
        elif gap > 0 and out and not out[-1].is_rest:  # close small gaps
            out[-1] = replace(out[-1], duration=(n.start / beat) - out[-1].start)
        if n.legato_from_previous and out and not out[-1].is_rest:
            if slur < 0:
                slur, group = group, group + 1
                out[-1] = replace(out[-1], slur=slur)
        else:
            slur = -1
        start = n.start / beat if out or gap >= _MIN_REST_S else 0.0
        start = max(start, out[-1].end if out else 0.0)
        dur = n.end / beat - start
        if dur <= 0:
            continue
        out.append(ScoreNote(_into_range(n.pitch), start, dur,
                             float(velocity_to_loudness(n.velocity)), None, slur))
        t = n.end
    if file_end - t >= _MIN_REST_S:  # a closing rest up to the end of the track
        out.append(ScoreNote(None, out[-1].end, file_end / beat - out[-1].end, 0.0))
    try:
        return Score(tuple(out), bpm, max(1, beats_per_bar))
    except ValueError as err:
        raise UsageError(f"{path}: {err}") from None


def write_midi(score: Score, path: str | Path, ticks_per_beat: int = 480) -> Path:
    """Write a score as a one-track MIDI file that `score_from_midi` reads back: slurred notes
    overlap their successor by 1/32 beat, velocity from the start dynamic."""
    import mido

    overlap = max(1, ticks_per_beat // 32)
    events: list[tuple[int, int, mido.Message]] = []  # (tick, order, message); offs first
    notes = score.notes
    for i, n in enumerate(notes):
        if n.is_rest:
            continue
        on = round(n.start * ticks_per_beat)
        off = round(n.end * ticks_per_beat)
        nxt = notes[i + 1] if i + 1 < len(notes) else None
        if nxt is not None and n.slur >= 0 and nxt.slur == n.slur:
            off += overlap
        vel = int(loudness_to_velocity(n.dynamic))
        events.append((on, 1, mido.Message("note_on", note=n.pitch, velocity=vel)))
        events.append((off, 0, mido.Message("note_off", note=n.pitch, velocity=0)))
    track = mido.MidiTrack()
    track.append(mido.MetaMessage("set_tempo", tempo=mido.bpm2tempo(score.tempo_bpm)))
    track.append(mido.MetaMessage("time_signature", numerator=score.beats_per_bar,
                                  denominator=4))
    now = 0
    for tick, _, msg in sorted(events, key=lambda e: (e[0], e[1])):
        track.append(msg.copy(time=tick - now))
        now = tick
    end = round(score.duration_beats * ticks_per_beat)
    track.append(mido.MetaMessage("end_of_track", time=max(end - now, 0)))
    midi = mido.MidiFile(ticks_per_beat=ticks_per_beat)
    midi.tracks.append(track)
    path = Path(path)
    midi.save(str(path))
    return path
