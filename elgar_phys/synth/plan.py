"""A score turned into what the performer and the synthesiser need, frame by frame.

`plan_performance` fingers the score, plans its bowing and samples both at the frame rate:
the performer's `PerformerTargets` (stopped string, fraction and finger; bowed string, hair
contact and sounding point) and the synthesiser's `SoundControls` (pitch, string, loudness,
signed bow speed, note starts), which sound exactly what the targets play.

Transitions: a shift slides the old finger along its string over the last 2-3 frames of the
note it leaves, toward where the hand is going (an audible slide, as it is on a real cello); the
bowed string changes at the note boundary; during rests the bow is lifted and travels to where
the next stroke starts, and the left hand prepares the next stopped note (optionally also while an
open string sounds, when that note lies on another string).
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields

import numpy as np

from elgar_phys.geometry.bow import BowGeometry
from elgar_phys.geometry.cello import CelloGeometry, default_cello
from elgar_phys.synth.bowing import BowedNote, BowingConfig, BowStroke, plan_bowing
from elgar_phys.synth.fingering import FingeredNote, FingeringConfig, plan_fingering
from elgar_phys.synth.performer import PerformerTargets, hand_place
from elgar_phys.synth.score import Score
from elgar_phys.synth.sound import SoundControls


@dataclass(frozen=True)
class PlanConfig:
    fingering: FingeringConfig = field(default_factory=FingeringConfig)
    bowing: BowingConfig = field(default_factory=BowingConfig)
    bow: BowGeometry = field(default_factory=BowGeometry)
    slide_frames: int = 2  # a shift slides over this many frames ...
    long_slide_frames: int = 3  # ... or this many when the hand travels further than
    long_slide_semitones: int = 4  # this
    sounding_smooth_frames: int = 5  # the sounding point moves smoothly between notes
    # Place the next note's finger on its string while an open string still sounds. Cellists
    # do, but a finger down on another string reads as the wrong string to the check's
    # implied-pitch and string-agreement metrics, so it is off unless asked for.
    prepare_on_open_strings: bool = False
    # A note before a rest ends with the bow still on the string, damping it, for this long
    # (at most half the rest) before the bow lifts; the finger stays down meanwhile. A lifted
    # bow would let the string ring on for a third of a second, heard but no longer played.
    damp_s: float = 0.2
    # After the damping the lifted hand travels to the next note's place in this long (a fast
    # shift's time), rather than in one frame: a hand that leaves a high A-string note for
    # first position would otherwise cross 15-20 cm between two frames.
    rest_travel_s: float = 0.2


@dataclass(frozen=True)
class PlannedNote(FingeredNote):
    """One pitched note: its fingering (the fields it inherits), frames and bowing."""

    start_frame: int
    end_frame: int  # exclusive
    bowing: BowedNote

    @classmethod
    def of(cls, f: FingeredNote, start_frame: int, end_frame: int, bowing: BowedNote
           ) -> PlannedNote:
        return cls(**{x.name: getattr(f, x.name) for x in fields(FingeredNote)},
                   start_frame=start_frame, end_frame=end_frame, bowing=bowing)


@dataclass
class PlannedPerformance:
    score: Score
    fps: float
    notes: list[PlannedNote]
    strokes: list[BowStroke]
    targets: PerformerTargets
    controls: SoundControls
    note_index: np.ndarray  # (T,) index into `notes` of the note being played, -1 in rests
    shift: np.ndarray  # (T,) bool: the finger slides to a new position in this frame
    stroke_index: np.ndarray  # (T,) stroke being played, -1 with the bow lifted

    @property
    def num_frames(self) -> int:
        return self.targets.num_frames


def _frame_edges(score: Score, fps: float) -> np.ndarray:
    """(N + 1,) first frame of every score note and the end; every note gets a frame."""
    beat = score.seconds_per_beat
    edges = [int(np.floor(n.start * beat * fps + 0.5)) for n in score.notes]
    for i in range(1, len(edges)):
        edges[i] = max(edges[i], edges[i - 1] + 1)
    edges.append(max(int(np.floor(score.duration_s * fps + 0.5)), edges[-1] + 1))
    return np.array(edges)


def _anchor(f: FingeredNote) -> int:
    """Semitone of the index finger's natural place (how far up the hand stands)."""
    return f.position + (2 if f.thumb else 0)


def _is_shift(a: FingeredNote, b: FingeredNote) -> bool:
    if a.finger == 0 or b.finger == 0:
        return False
    if (a.position, a.thumb) != (b.position, b.thumb):
        return True
    return a.finger == b.finger and a.string == b.string and a.semitones != b.semitones


def plan_performance(score: Score, fps: float = 30.0, config: PlanConfig | None = None,
                     geom: CelloGeometry | None = None) -> PlannedPerformance:
    """Finger, bow and sample `score` at `fps`."""
    cfg = config or PlanConfig()
    g = geom or default_cello()
    fingered = plan_fingering(score, cfg.fingering, g)
    bowed, strokes = plan_bowing(score, fingered, cfg.bowing, cfg.bow)
    edges = _frame_edges(score, fps)
    T = int(edges[-1])
    stop_string = np.full(T, -1)
    fraction = np.ones(T)
    finger = np.zeros(T, dtype=np.int64)
    bow_string = np.full(T, -1)
    position = np.full(T, np.nan)
    sounding = np.full(T, np.nan)
    speed = np.zeros(T)
    loudness = np.zeros(T)
    note_on = np.zeros(T, dtype=bool)
    shift = np.zeros(T, dtype=bool)
    note_index = np.full(T, -1)
    stroke_index = np.full(T, -1)
    length = cfg.bow.length
    lift_frames = max(1, int(round(cfg.bowing.lift_s * fps)))
    planned: list[PlannedNote] = []
    for k, (f, b) in enumerate(zip(fingered, bowed, strict=True)):
        a, e = int(edges[f.score_index]), int(edges[f.score_index + 1])
        planned.append(PlannedNote.of(f, a, e, b))
        note = score.notes[f.score_index]
        note_index[a:e] = k
        if f.finger > 0:
            stop_string[a:e], fraction[a:e], finger[a:e] = f.string, f.stop_fraction, f.finger
        n_lift = min(lift_frames, (e - a) // 2) if b.lift_after else 0
        s = e - n_lift  # the bow sounds in [a, s)
        steps = np.arange(s - a) / (s - a)
        position[a:s] = b.start_position + (b.end_position - b.start_position) * steps
        speed[a:s] = (b.end_position - b.start_position) * length * fps / (s - a)
        bow_string[a:s] = f.string
        sounding[a:s] = b.sounding_point_m
        stroke_index[a:s] = b.stroke
        loudness[a:s] = np.interp(np.arange(a, s), [a, e], [note.dynamic, note.loudness_end])
        note_on[a] = True
    _slides(fingered, edges, cfg, fraction, stop_string, finger, shift, g)
    _prepare(fingered, edges, stop_string, fraction, finger, cfg.prepare_on_open_strings)
    damped = _damp_before_rests(fingered, bowed, edges, int(round(cfg.damp_s * fps)),
                                stop_string, fraction, finger, bow_string, position, sounding)
    _travel_through_rests(note_index, damped, stop_string, fraction, finger,
                          max(1, int(round(cfg.rest_travel_s * fps))))
    bowed_frames = bow_string >= 0
    idx = np.flatnonzero(bowed_frames)
    frames = np.arange(T)
    if idx.size:
        position = np.interp(frames, idx, position[idx])  # the lifted bow travels
        sounding = np.interp(frames, idx, sounding[idx])
    else:
        position = np.full(T, 0.5)
        sounding = np.full(T, 0.5 * (cfg.bowing.sounding_far_m + cfg.bowing.sounding_near_m))
    sounding = _smooth(sounding, cfg.sounding_smooth_frames)
    targets = PerformerTargets(stop_string, fraction, finger, bow_string,
                             np.clip(position, 0.0, 1.0), sounding)
    cs, _, f0 = targets.sounding(g)
    played = bowed_frames & ~damped
    controls = SoundControls(fps=float(fps), f0_hz=np.where(damped, 0.0, f0),
                             string=np.where(damped, -1, cs),
                             loudness=np.where(played, loudness, 0.0),
                             bow_speed=np.where(played, speed, 0.0), note_on=note_on,
                             damped=damped)
    return PlannedPerformance(score, float(fps), planned, strokes, targets, controls,
                              note_index, shift, stroke_index)


def _slides(fingered: list[FingeredNote], edges: np.ndarray, cfg: PlanConfig,
            fraction: np.ndarray, stop_string: np.ndarray, finger: np.ndarray,
            shift: np.ndarray, geom: CelloGeometry) -> None:
    """The old finger slides toward the new hand position at the end of the note it leaves."""
    lowest = geom.fingerboard_end_fraction
    for a, b in zip(fingered[:-1], fingered[1:], strict=True):
        if b.score_index != a.score_index + 1 or not _is_shift(a, b):
            continue
        move = b.semitones - a.semitones if (a.string == b.string and a.finger == b.finger) \
            else _anchor(b) - _anchor(a)
        if move == 0:
            continue
        n = cfg.long_slide_frames if abs(move) > cfg.long_slide_semitones else cfg.slide_frames
        start, end = int(edges[a.score_index]), int(edges[a.score_index + 1])
        n = min(n, end - start - 1)
        if n <= 0:
            continue
        target = a.semitones + move
        steps = np.arange(1, n + 1) / (n + 1)
        semis = a.semitones + (target - a.semitones) * steps
        frames = slice(end - n, end)
        fraction[frames] = np.maximum(2.0 ** (-semis / 12.0), lowest[a.string])
        stop_string[frames], finger[frames] = a.string, a.finger
        shift[frames] = True


def _prepare(fingered: list[FingeredNote], edges: np.ndarray, stop_string: np.ndarray,
             fraction: np.ndarray, finger: np.ndarray, on_open_strings: bool) -> None:
    """Place the next stopped note's finger during a rest, and (`on_open_strings`) in the
    second half of an open string when it stops another string (it cannot change the open
    string's pitch)."""
    for k, nxt in enumerate(fingered):
        if nxt.finger == 0:
            continue
        first = int(edges[nxt.score_index])
        prev_end = int(edges[fingered[k - 1].score_index + 1]) if k else 0
        if first > prev_end:  # a rest (or the start) before it
            sl = slice(prev_end, first)
            stop_string[sl], fraction[sl], finger[sl] = nxt.string, nxt.stop_fraction, nxt.finger
        if on_open_strings and k and fingered[k - 1].finger == 0 \
                and fingered[k - 1].string != nxt.string \
                and fingered[k - 1].score_index == nxt.score_index - 1:
            a = int(edges[fingered[k - 1].score_index])
            sl = slice(a + (first - a) // 2, first)
            stop_string[sl], fraction[sl], finger[sl] = nxt.string, nxt.stop_fraction, nxt.finger


def _damp_before_rests(fingered: list[FingeredNote], bowed: list[BowedNote], edges: np.ndarray,
                       frames: int, stop_string: np.ndarray, fraction: np.ndarray,
                       finger: np.ndarray, bow_string: np.ndarray, position: np.ndarray,
                       sounding: np.ndarray) -> np.ndarray:
    """Hold each note that a rest follows for `frames` into the rest (at most half of it): the
    bow still on its string at the stroke's end, the finger on its stop. (T,) bool of those
    frames."""
    T = len(bow_string)
    damped = np.zeros(T, dtype=bool)
    if frames <= 0:
        return damped
    starts = [int(edges[f.score_index]) for f in fingered] + [T]
    for k, (f, b) in enumerate(zip(fingered, bowed, strict=True)):
        end, nxt = int(edges[f.score_index + 1]), starts[k + 1]
        n = min(frames, (nxt - end) // 2)
        if n <= 0:
            continue
        sl = slice(end, end + n)
        bow_string[sl], position[sl], sounding[sl] = f.string, b.end_position, b.sounding_point_m
        if f.finger > 0:
            stop_string[sl], fraction[sl], finger[sl] = f.string, f.stop_fraction, f.finger
        else:  # an open string: no finger is prepared on it meanwhile
            stop_string[sl], fraction[sl], finger[sl] = -1, 1.0, 0
        damped[sl] = True
    return damped


def _travel_through_rests(note_index: np.ndarray, damped: np.ndarray, stop_string: np.ndarray,
                          fraction: np.ndarray, finger: np.ndarray, frames: int) -> None:
    """Where a rest lies between two stopped notes, move the hand from the one to the other
    over the first `frames` frames after the damping. The hand's place (`hand_place`, as the
    performer stands the hand) is blended linearly; the next note's finger marks it from the
    start, on the old string for the first half."""
    free = (note_index < 0) & ~damped
    edges = np.flatnonzero(np.diff(np.r_[0, free.astype(np.int8), 0]))
    place = hand_place(fraction, finger)
    for a, b in zip(edges[::2], edges[1::2], strict=True):
        if a == 0 or b >= len(free) or stop_string[a - 1] < 0 or stop_string[b] < 0:
            continue  # no stopped note on one side: nothing to travel between
        start, end, new_finger = place[a - 1], place[b], finger[b]
        n = min(frames, b - a)
        w = np.arange(1, n + 1) / (n + 1)
        semis = start + w * (end - start) + (new_finger - 1)
        sl = slice(a, a + n)
        fraction[sl] = np.clip(2.0 ** (-semis / 12.0), 1e-3, 1.0 - 1e-6)
        finger[sl] = new_finger
        stop_string[sl] = np.where(w < 0.5, stop_string[a - 1], stop_string[b])


def _smooth(x: np.ndarray, width: int) -> np.ndarray:
    if width <= 1 or len(x) < 2:
        return x
    pad = width // 2
    kernel = np.ones(width) / width
    return np.convolve(np.pad(x, pad, mode="edge"), kernel, mode="valid")[:len(x)]
