"""Left-hand fingering of a cello line by dynamic programming.

Each note may be played on any string that reaches it, open (finger 0) or stopped by a finger
1 (index) .. 4 (pinky) in a hand position. Positions are counted by where the hand frame stands:
`position` is the number of semitones above the open string

- of the index finger in the neck positions (1 half position, 2 first, 3 second, 5 third,
  7 fourth ... 12 seventh): fingers 1-4 a semitone apart, so 1-4 spans a minor third; the index
  may reach a semitone back (an extension: a whole tone between 1 and 2, 1-4 a major third);
- of the thumb in thumb position (from about the octave up): the thumb lies across the strings
  and fingers 1-3 stand a semitone or a whole tone apart above it (the pinky is not used).

The plan minimises what cellists avoid: shifts (by the distance the hand travels, more inside a
slur where they would be heard, less while an open string or a rest frees the hand), string
crossings (more when they skip a string), extensions, high positions on low strings, the pinky
high on the neck, and the neck positions above the octave, where thumb position is the norm.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from elgar_phys.geometry.cello import CelloGeometry, default_cello
from elgar_phys.synth.score import Score

NECK_POSITIONS = tuple(range(1, 13))  # index finger 1 (half position) .. 12 (seventh)
THUMB_POSITIONS = tuple(range(9, 20))  # thumb on the string, 9 .. 19 semitones up
POSITION_NAMES = {1: "half", 2: "1st", 3: "2nd", 4: "upper 2nd", 5: "3rd", 6: "upper 3rd",
                  7: "4th", 8: "5th", 9: "upper 5th", 10: "6th", 11: "upper 6th", 12: "7th"}
# Where fingers 1-3 may stand above the thumb in thumb position (semitones), and what the less
# natural places cost: the natural frame is thumb, whole tone, semitone, whole tone
# (e.g. thumb A, 1 B, 2 C, 3 D on the A string).
_THUMB_OFFSETS = {1: {2: 0.0, 1: 0.3}, 2: {3: 0.0, 4: 0.1, 2: 0.5}, 3: {5: 0.0, 4: 0.2, 3: 0.8}}
_INF = 1e9


@dataclass(frozen=True)
class FingeringConfig:
    """Costs of the fingering plan (arbitrary units: one plain shift costs `shift`)."""

    shift: float = 2.0  # any change of hand position
    shift_per_cm: float = 0.35  # ... plus this per cm the hand travels
    shift_in_slur: float = 1.5  # factor for a shift between slurred notes (audible)
    shift_free_hand: float = 0.25  # factor when an open string or a rest frees the hand
    fast_note_s: float = 0.1  # shifts after a note of d seconds cost (1 + this / d) as much
    thumb_change: float = 1.0  # entering or leaving thumb position
    crossing: float = 0.3  # per string crossed
    skip_string: float = 1.0  # per string skipped over
    same_finger_crossing: float = 0.7  # one finger hopping to another string
    extension: float = 1.0
    half_position: float = 0.5
    height: float = 0.12  # per semitone above first position
    high_on_low_string: float = 0.3  # per semitone above fourth position, per string below A
    pinky_high: float = 1.0  # pinky in the positions above the neck's heel
    neck_above_octave: float = 2.0  # per semitone a neck-position note lies above the octave
    thumb: float = 0.5  # thumb position at all
    thumb_low: float = 0.6  # per semitone its thumb lies below the octave
    open_long_s: float = 1.0  # open strings cost a little on notes longer than this ...
    open_long: float = 0.3  # ... per second (no vibrato on an open string)


@dataclass(frozen=True)
class FingeredNote:
    """Where and how one pitched note of the score is played."""

    score_index: int  # index into Score.notes
    pitch: int
    string: int  # 0 C .. 3 A
    finger: int  # 0 open, 1 index .. 4 pinky
    position: int  # semitones above the open string of the index (neck) or thumb (thumb pos.)
    thumb: bool  # thumb position
    extended: bool  # index finger stretched a semitone back
    stop_fraction: float  # f_open / f; 1.0 on an open string

    @property
    def position_name(self) -> str:
        return "thumb" if self.thumb else POSITION_NAMES[self.position]

    @property
    def semitones(self) -> int:
        """Semitones above the open string."""
        return int(round(-12.0 * np.log2(self.stop_fraction)))


def open_string_pitches(geom: CelloGeometry | None = None) -> np.ndarray:
    """(4,) MIDI pitches of the open strings, from the cello's tuning."""
    g = geom or default_cello()
    return np.round(69.0 + 12.0 * np.log2(g.open_pitch_hz / 440.0)).astype(np.int64)


def midi_to_hz(pitch: float | np.ndarray) -> np.ndarray:
    """Equal-tempered frequency of a MIDI pitch (A4 = 440 Hz)."""
    return 440.0 * 2.0 ** ((np.asarray(pitch, dtype=np.float64) - 69.0) / 12.0)


@dataclass
class _States:
    """Every way to play one note, as parallel arrays."""

    string: np.ndarray
    finger: np.ndarray
    position: np.ndarray
    thumb: np.ndarray
    offset: np.ndarray  # semitones of the stopping finger above `position` (0 when open)
    extended: np.ndarray
    cost: np.ndarray  # cost of the note on its own

    @property
    def anchor(self) -> np.ndarray:
        """Semitone of the index finger's natural place: how far up the hand stands."""
        return self.position + np.where(self.thumb, 2, 0)


def _note_states(pitch: int, duration_s: float, open_midi: np.ndarray, max_semis: np.ndarray,
                 cfg: FingeringConfig) -> _States:
    rows: list[tuple] = []  # (string, finger, position, thumb, offset, extended, cost)
    for s in range(len(open_midi)):
        n = pitch - int(open_midi[s])
        if n < 0 or n > max_semis[s]:
            continue
        if n == 0:
            cost = cfg.open_long * max(0.0, duration_s - cfg.open_long_s)
            rows += [(s, 0, h, False, 0, False, cost) for h in NECK_POSITIONS]
            rows += [(s, 0, t, True, 0, False, cost) for t in THUMB_POSITIONS]
            continue
        low_string = 3 - s
        for f in range(1, 5):
            for h, ext in ((n - (f - 1), False), (n + 1, True)):
                if ext and (f != 1 or h < 2):
                    continue
                if h not in NECK_POSITIONS:
                    continue
                cost = (cfg.height * max(0, h - 2) + cfg.half_position * (h == 1)
                        + cfg.extension * ext + cfg.pinky_high * (f == 4 and h >= 8)
                        + cfg.neck_above_octave * max(0, n - 12)
                        + cfg.high_on_low_string * max(0, h - 7) * low_string)
                rows.append((s, f, h, False, n - h, ext, cost))
        for f, offsets in _THUMB_OFFSETS.items():
            for o, extra in offsets.items():
                t = n - o
                if t not in THUMB_POSITIONS:
                    continue
                cost = (extra + cfg.thumb + cfg.height * (t - 2) + cfg.thumb_low * max(0, 12 - t)
                        + cfg.high_on_low_string * max(0, t - 7) * low_string)
                rows.append((s, f, t, True, o, False, cost))
    if not rows:
        raise ValueError(f"MIDI pitch {pitch} is outside the cello's range")
    cols = list(zip(*rows, strict=True))
    return _States(*(np.array(c) for c in cols[:4]), np.array(cols[4]), np.array(cols[5]),
                   np.array(cols[6], dtype=np.float64))


def _transition(a: _States, b: _States, dur_a: float, slurred: bool, rest_between: bool,
                string_length: float, cfg: FingeringConfig) -> np.ndarray:
    """(len(a), len(b)) cost of playing b's states after a's."""
    A = {k: getattr(a, k)[:, None] for k in ("string", "finger", "position", "thumb", "offset")}
    B = {k: getattr(b, k)[None, :] for k in ("string", "finger", "position", "thumb", "offset")}
    stopped_a, stopped_b = A["finger"] > 0, B["finger"] > 0
    same_hand = (A["position"] == B["position"]) & (A["thumb"] == B["thumb"])
    # Hand travel between the index finger's places, in cm along the string.
    ua, ub = a.anchor[:, None], b.anchor[None, :]
    travel_cm = 100.0 * string_length * np.abs(2.0 ** (-ua / 12.0) - 2.0 ** (-ub / 12.0))
    # The same finger moving within one hand frame is a small shift too.
    slide = same_hand & stopped_a & stopped_b & (A["finger"] == B["finger"]) & (
        A["offset"] != B["offset"])
    pa = A["position"] + A["offset"]
    pb = B["position"] + B["offset"]
    slide_cm = 100.0 * string_length * np.abs(2.0 ** (-pa / 12.0) - 2.0 ** (-pb / 12.0))
    shifting = ~same_hand | slide
    cm = np.where(same_hand, slide_cm, travel_cm)
    factor = 1.0 + cfg.fast_note_s / max(dur_a, 0.05)
    if rest_between:
        factor *= cfg.shift_free_hand
    else:
        free = ~stopped_a | ~stopped_b
        factor = np.where(free, factor * cfg.shift_free_hand,
                          factor * (cfg.shift_in_slur if slurred else 1.0))
    cost = np.where(shifting, factor * (cfg.shift + cfg.shift_per_cm * cm), 0.0)
    cost = cost + cfg.thumb_change * (A["thumb"] != B["thumb"])
    crossed = np.abs(A["string"] - B["string"])
    if not rest_between:
        cost = cost + cfg.crossing * crossed + cfg.skip_string * np.maximum(crossed - 1, 0)
        hop = stopped_a & (A["finger"] == B["finger"]) & (crossed > 0) & same_hand
        cost = cost + cfg.same_finger_crossing * (1.0 + cfg.fast_note_s / max(dur_a, 0.05)) * hop
    # Within one hand frame the fingers keep their order, at most a whole tone apart each.
    df = B["finger"] - A["finger"]
    do = B["offset"] - A["offset"]
    frame = same_hand & stopped_a & stopped_b & (df != 0)
    bad = frame & ((df * do <= 0) | (np.abs(do) > 2 * np.abs(df)))
    return np.where(bad, _INF, cost)


def plan_fingering(score: Score, config: FingeringConfig | None = None,
                   geom: CelloGeometry | None = None) -> list[FingeredNote]:
    """The cheapest fingering of every pitched note of `score` (rests are skipped)."""
    cfg = config or FingeringConfig()
    g = geom or default_cello()
    open_midi = open_string_pitches(g)
    max_semis = np.floor(-12.0 * np.log2(g.fingerboard_end_fraction)).astype(np.int64)
    length = float(np.mean(g.string_length))
    beat = score.seconds_per_beat
    idx = [i for i, n in enumerate(score.notes) if not n.is_rest]
    if not idx:
        return []
    notes = [score.notes[i] for i in idx]
    states = [_note_states(n.pitch, n.duration * beat, open_midi, max_semis, cfg) for n in notes]
    acc = states[0].cost.copy()
    back: list[np.ndarray] = []
    for k in range(1, len(notes)):
        prev, cur = notes[k - 1], notes[k]
        slurred = prev.slur >= 0 and prev.slur == cur.slur
        rest_between = idx[k] != idx[k - 1] + 1
        trans = _transition(states[k - 1], states[k], prev.duration * beat, slurred,
                            rest_between, length, cfg)
        total = acc[:, None] + trans
        best = np.argmin(total, axis=0)
        back.append(best)
        acc = total[best, np.arange(total.shape[1])] + states[k].cost
    choice = [int(np.argmin(acc))]
    for best in reversed(back):
        choice.append(int(best[choice[-1]]))
    choice.reverse()
    out = []
    for i, note, st, c in zip(idx, notes, states, choice, strict=True):
        s, f = int(st.string[c]), int(st.finger[c])
        frac = 1.0 if f == 0 else float(g.stop_fraction(s, midi_to_hz(note.pitch)))
        out.append(FingeredNote(i, int(note.pitch), s, f, int(st.position[c]),
                                bool(st.thumb[c]), bool(st.extended[c]), frac))
    return out
