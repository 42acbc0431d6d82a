"""Fixed test pieces: short written études that cover what cello music asks of a player.

Each étude is one hand-written `Score` (10-20 s) with a single job: a register, a bowing, an
articulation. Benchmarks render them with voices the model never heard and compare the motion
against the notes written here, so these scores never enter a training set; they are fixed
(no randomness) so that every figure measured on them is reproducible.

Pitches are MIDI numbers (C2 36 is the open C string, A5 81 the top of thumb position).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

from elgar_phys.synth.score import DYNAMICS, Score, ScoreNote

# Open strings C2 G2 D3 A3.
C2, G2, D3, A3 = 36, 43, 50, 57


class _Line:
    """Appends notes and rests one after another (times in beats)."""

    def __init__(self) -> None:
        self.notes: list[ScoreNote] = []
        self.t = 0.0
        self._slur = 0

    def note(self, pitch: int, beats: float, dynamic: str | float = "mf",
             dynamic_end: str | float | None = None, slur: int = -1) -> None:
        start = _level(dynamic)
        end = None if dynamic_end is None else _level(dynamic_end)
        self.notes.append(ScoreNote(pitch, self.t, beats, start, end, slur))
        self.t += beats

    def new_slur(self) -> int:
        """A slur group id not used yet."""
        self._slur += 1
        return self._slur - 1

    def rest(self, beats: float) -> None:
        self.notes.append(ScoreNote(None, self.t, beats, 0.0))
        self.t += beats

    def run(self, pitches: Sequence[int], beats: float | Sequence[float],
            dynamic: str | float = "mf", slur: int = 1) -> None:
        """Notes in order; `slur` notes to a bow (1: separate bows)."""
        durs = [beats] * len(pitches) if isinstance(beats, (int, float)) else list(beats)
        for i, (p, d) in enumerate(zip(pitches, durs, strict=True)):
            group = -1
            if slur > 1:
                first = i - i % slur
                size = min(slur, len(pitches) - first)
                group = self._slur + first // slur if size > 1 else -1
            self.note(p, d, dynamic, slur=group)
        if slur > 1:
            self._slur += (len(pitches) + slur - 1) // slur

    def score(self, tempo_bpm: float, beats_per_bar: int = 4) -> Score:
        return Score(tuple(self.notes), tempo_bpm, beats_per_bar)


def _level(mark: str | float) -> float:
    return DYNAMICS[mark] if isinstance(mark, str) else float(mark)


def _d_major(lo: int, hi: int) -> list[int]:
    return [p for p in range(lo, hi + 1) if (p - 2) % 12 in (0, 2, 4, 6, 7, 9, 11)]


# ---- the études ------------------------------------------------------------------------------

def registers_to_thumb() -> Score:
    """D major from the open D string's octave below (D2) up to A5 and back, two notes to a
    bow: every register from first position into thumb position."""
    line = _Line()
    up = _d_major(38, 81)
    line.run(up + up[-2::-1], 0.5, "mf", slur=2)
    return line.score(96)


def slow_legato() -> Score:
    """A slow singing melody in the middle register (G2-E4), long slurs, hairpins."""
    line = _Line()
    melody = [(50, 2), (54, 1), (57, 1), (59, 2), (57, 2), (55, 1), (54, 1), (52, 2),
              (50, 2), (55, 1.5), (59, 0.5), (62, 2), (64, 1), (62, 1), (57, 4)]
    group = 0
    for i, (p, d) in enumerate(melody):
        line.note(p, d, "p" if i < 7 else "mf", slur=group)
        if i % 2 == 1:
            group += 1
    return line.score(80)


def fast_detache() -> Score:
    """Sixteenths in separate bows at a brisk tempo: scale and broken-thirds figures in the
    first positions (D3-D4)."""
    line = _Line()
    scale = _d_major(50, 62)
    thirds = [p for a, b in zip(scale[:-2], scale[2:], strict=True) for p in (a, b)]
    for _ in range(3):
        line.run(scale + scale[-2::-1], 0.25, "f")
        line.run(thirds, 0.25, "mf")
    line.note(50, 1.0, "f")
    return line.score(100)


def string_crossings() -> Score:
    """Bariolage-like patterns across neighbouring and skipped strings (mostly open-string
    pitches with stopped notes between), separate bows and slurred pairs."""
    line = _Line()
    line.run([G2, D3, A3, D3] * 4, 0.5, "mf")
    line.run([C2, G2, D3, A3, D3, G2] * 2, 0.5, "f", slur=2)
    line.run([55, A3, 62, A3] * 3, 0.5, "mf")
    line.run([48, 55, 52, 59] * 2, 0.5, "mf", slur=4)
    line.note(C2, 2.0, "f")
    return line.score(108)


def repeated_notes() -> Score:
    """Each pitch four times in separate bows, then a pitch repeated inside slurs (portato-like
    re-articulations without a bow change)."""
    line = _Line()
    for p in (50, 54, 57, 62, 59, 55):
        line.run([p] * 4, 0.5, "mf")
    for p in (45, 52):
        line.run([p] * 4, 0.5, "p", slur=4)
    line.note(50, 2.0, "mf")
    return line.score(100)


def rests() -> Score:
    """Short phrases separated by rests of different lengths: the bow lifts and the hand
    travels between them."""
    line = _Line()
    phrases = [([50, 52, 54], 1.0), ([57, 59, 61, 62], 0.5), ([64, 62, 57], 1.0),
               ([43, 47, 50], 0.5), ([67, 66, 64], 1.0), ([45, 50], 1.5)]
    gaps = (1.0, 2.0, 0.5, 1.5, 1.0, 0.0)
    for (pitches, beats), gap in zip(phrases, gaps, strict=True):
        line.run(pitches, beats, "mf")
        if gap:
            line.rest(gap)
    return line.score(90)


def open_strings() -> Score:
    """Long open strings, whole bows, each string down and up: C, G, D, A and back (the A
    reached from a stopped E on its own string, so that the fingering keeps it open)."""
    line = _Line()
    for p in (C2, G2, D3):
        line.note(p, 2.0, "mf")
    line.note(64, 1.0, "mf")
    for p in (A3, D3, G2, C2, G2):
        line.note(p, 2.0, "mf")
    return line.score(60)


def vibrato() -> Score:
    """Long stopped notes (where a player vibrates), mid to high register, with swells."""
    line = _Line()
    for p, mark, end in ((52, "p", "f"), (54, "mf", "p"), (59, "p", "f"), (61, "f", "mf"),
                         (64, "mf", "f"), (66, "f", "p"), (62, "mp", "mf")):
        line.note(p, 2.0, mark, end)
    return line.score(60)


def high_melody() -> Score:
    """A lyrical melody between F#4 and G5 (upper positions and thumb position)."""
    line = _Line()
    melody = [(66, 1), (69, 1), (71, 2), (74, 1), (73, 1), (71, 1), (69, 1), (74, 2),
              (76, 1), (78, 1), (79, 2), (78, 1), (76, 1), (74, 1), (71, 1), (69, 1), (66, 3)]
    group = 0
    for i, (p, d) in enumerate(melody):
        line.note(p, d, "mf", slur=group)
        if i % 2 == 1:
            group += 1
    return line.score(84)


def low_passages() -> Score:
    """Passages at the bottom of the range, C2-F2 on the C string, in separate bows and
    slurs, with open C."""
    line = _Line()
    line.run([36, 38, 40, 41, 40, 38] * 2, 0.5, "f")
    line.run([41, 40, 38, 36] * 2, 0.5, "mf", slur=2)
    line.run([36, 37, 38, 39, 40, 41], 0.5, "mf", slur=3)
    line.run([41, 39, 38, 36], 1.0, "f")
    line.note(36, 2.0, "f")
    return line.score(96)


def arpeggios() -> Score:
    """D major arpeggios over the whole instrument, D2 to A5 and down, first slurred three
    to a bow, then détaché."""
    line = _Line()
    up = [p for p in range(38, 82) if (p - 2) % 12 in (0, 4, 7)]
    line.run(up + up[-2::-1], 0.5, "mf", slur=3)
    line.run(up + up[-2::-1], 0.25, "f")
    line.note(38, 1.0, "f")
    return line.score(104)


def shifts() -> Score:
    """Large shifts along one string and slides between positions (A3-A4-E5 on the A
    string, D3-D4 on the D string), slurred so that the slides are heard."""
    line = _Line()
    for a, b in ((57, 69), (69, 76), (76, 64), (62, 74), (50, 62), (64, 71)):
        group = line.new_slur()
        line.note(a, 1.0, "mf", slur=group)
        line.note(b, 1.5, "mf", slur=group)
        line.note(b - 2, 1.0, "mf")
    return line.score(80)


def dynamics() -> Score:
    """One phrase from pp to ff and back: hairpins on held notes and loud and soft détaché."""
    line = _Line()
    for p, a, b in ((55, "pp", "mf"), (59, "mf", "ff"), (62, "ff", "mf"), (57, "mf", "pp")):
        line.note(p, 2.0, a, b)
    line.run([50, 52, 54, 55, 57, 55, 54, 52], 0.5, "ff")
    line.run([50, 52, 54, 55, 57, 55, 54, 52], 0.5, "pp")
    line.note(50, 2.0, "p", "pp")
    return line.score(84)


def thumb_position() -> Score:
    """Scales and broken figures in thumb position (A4-A5 on the A and D strings)."""
    line = _Line()
    scale = _d_major(69, 81)
    line.run(scale + scale[-2::-1], 0.5, "f", slur=4)
    line.run([69, 74, 78, 81, 78, 74] * 2, 0.5, "mf")
    line.note(74, 2.0, "mf")
    return line.score(92)


@dataclass(frozen=True)
class Etude:
    name: str
    build: Callable[[], Score]

    @property
    def description(self) -> str:
        return (self.build.__doc__ or "").split("\n\n")[0].replace("\n", " ").strip()


_ETUDES = {e.name: e for e in (
    Etude("registers_to_thumb", registers_to_thumb),
    Etude("slow_legato", slow_legato),
    Etude("fast_detache", fast_detache),
    Etude("string_crossings", string_crossings),
    Etude("repeated_notes", repeated_notes),
    Etude("rests", rests),
    Etude("open_strings", open_strings),
    Etude("vibrato", vibrato),
    Etude("high_melody", high_melody),
    Etude("low_passages", low_passages),
    Etude("arpeggios", arpeggios),
    Etude("shifts", shifts),
    Etude("dynamics", dynamics),
    Etude("thumb_position", thumb_position),
)}


def etude_names() -> tuple[str, ...]:
    """Every étude, in a fixed order."""
    return tuple(_ETUDES)


def etude_score(name: str) -> Score:
    """The score of one étude; an unknown name raises KeyError naming the known ones."""
    try:
        return _ETUDES[name].build()
    except KeyError:
        raise KeyError(f"unknown etude {name!r}; choose one of {', '.join(_ETUDES)}") from None


def etude_description(name: str) -> str:
    """One sentence on what the étude tests."""
    etude_score(name)  # the same error for an unknown name
    return _ETUDES[name].description
