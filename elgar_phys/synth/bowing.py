"""Right-hand plan: bow strokes, their direction, how much hair each takes, and where the bow
meets the string.

A stroke is one note or one slur (long slurs are divided). A phrase (the start, or after a
rest) begins down-bow when it starts on a bar line and up-bow when it is a pickup; strokes then
alternate. How much bow each stroke uses follows its duration and dynamics (a preferred bow
speed per loudness); where the strokes lie along the hair is chosen by dynamic programming over
the stroke boundaries, so that no stroke runs off the hair: strokes give up some of their
preferred speed, loud strokes lean to the frog and soft ones to the tip, and where nothing else
works the bow is lifted and set down again (a retake; free during a rest). Slower bows than
preferred play nearer the bridge, as do loud and high notes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from elgar_phys.geometry.bow import BowGeometry
from elgar_phys.synth.fingering import FingeredNote
from elgar_phys.synth.score import Score

DOWN, UP = 1, -1


@dataclass(frozen=True)
class BowingConfig:
    """Bow speeds (m/s), hair range and the costs of the stroke layout."""

    margin: float = 0.03  # hair used from this fraction of the bow to 1 - this
    speed_pp: float = 0.10  # preferred bow speed at pp ...
    speed_ff: float = 0.60  # ... and at ff (log-interpolated between)
    min_speed: float = 0.02  # slower bows (or faster than max_speed) cost heavily
    max_speed: float = 1.5
    grid: int = 49  # candidate stroke boundaries along the hair
    speed_weight: float = 1.0  # squared log ratio of planned to preferred speed
    region_weight: float = 2.0  # distance of a stroke's middle from its dynamic's region
    retake: float = 3.0  # lifting and resetting the bow between connected strokes
    lift_s: float = 0.1  # a retake lifts the bow this long before the next stroke
    max_stroke_s: float = 6.0  # longer slurs change bow between notes (divided slurs)
    sounding_far_m: float = 0.06  # sounding point of a pp open string at its preferred speed
    sounding_near_m: float = 0.02  # nearest the bridge
    sounding_ff_m: float = 0.03  # of an ff open string at its preferred speed
    # Hair a stroke may use on each string (C, G, D, A), within the margins. The outer strings'
    # tilt puts the far end of the bow low: an A-string bow near the frog has its tip in the
    # left thigh and its stick against the right hip, a C-string bow near the tip its frog at
    # the player's right side. A keeps to (0.25, 0.85) so the performer's strokes stay clear of
    # the legs, at the cost of ff strokes on the A string leaning less to the frog.
    string_range: tuple[tuple[float, float], ...] = ((0.0, 1.0),) * 3 + ((0.25, 0.85),)


@dataclass(frozen=True)
class BowedNote:
    """The bowing of one pitched note."""

    score_index: int
    string: int
    stroke: int  # index of its stroke
    direction: int  # +1 down-bow (toward the tip), -1 up-bow
    start_position: float  # hair contact at the note's start, 0 frog .. 1 tip
    end_position: float  # ... and at its end (at the lift, when the bow lifts after it)
    speed_m_s: float  # signed, + down-bow
    sounding_point_m: float  # distance from the bridge
    lift_after: bool  # a retake lifts the bow in the last `lift_s` of this note


@dataclass(frozen=True)
class BowStroke:
    notes: tuple[int, ...]  # indices into the bowed-note list
    direction: int
    start_position: float
    end_position: float
    retake_before: bool  # the bow was lifted and set down again (rest or retake) before it


def preferred_speed(loudness: float | np.ndarray, cfg: BowingConfig) -> np.ndarray:
    """Bow speed (m/s) a cellist would use at a loudness: faster bows play louder."""
    t = np.clip((np.asarray(loudness, dtype=np.float64) - 0.2) / 0.8, 0.0, 1.0)
    return cfg.speed_pp * (cfg.speed_ff / cfg.speed_pp) ** t


def sounding_point(loudness: float, stop_fraction: float, speed_ratio: float,
                   cfg: BowingConfig) -> float:
    """Contact distance from the bridge: nearer for loud notes, short (high) vibrating lengths
    and bows slower than preferred (the Schelleng trade of speed against position)."""
    t = float(np.clip((loudness - 0.2) / 0.8, 0.0, 1.0))
    base = cfg.sounding_far_m + (cfg.sounding_ff_m - cfg.sounding_far_m) * t
    d = base * np.sqrt(stop_fraction) * np.clip(speed_ratio, 0.25, 2.0) ** 0.35
    return float(np.clip(d, cfg.sounding_near_m, cfg.sounding_far_m))


def _region(loudness: float) -> float:
    """Where along the hair a stroke of this loudness sits best: loud near the frog (arm
    weight), soft toward the tip."""
    return float(0.65 - 0.35 * np.clip((loudness - 0.2) / 0.8, 0.0, 1.0))


def _strokes(score: Score, fingered: list[FingeredNote], max_stroke_s: float
             ) -> tuple[list[list[int]], list[bool]]:
    """Group the notes into strokes (a slur, else one note; a slur longer than `max_stroke_s`
    is divided between notes); mark strokes after a rest."""
    groups: list[list[int]] = []
    after_rest: list[bool] = []
    beats = 0.0  # length of the current stroke
    limit = max_stroke_s / score.seconds_per_beat
    for k, f in enumerate(fingered):
        note = score.notes[f.score_index]
        rest_before = k == 0 or fingered[k - 1].score_index != f.score_index - 1
        prev_slur = score.notes[fingered[k - 1].score_index].slur if k else -1
        if not rest_before and note.slur >= 0 and note.slur == prev_slur \
                and beats + note.duration <= limit:
            groups[-1].append(k)
            beats += note.duration
        else:
            groups.append([k])
            after_rest.append(rest_before)
            beats = note.duration
    return groups, after_rest


def _directions(score: Score, fingered: list[FingeredNote], groups: list[list[int]],
                after_rest: list[bool]) -> list[int]:
    out: list[int] = []
    bar = score.beats_per_bar
    for g, rest in zip(groups, after_rest, strict=True):
        asked = score.notes[fingered[g[0]].score_index].bow
        if asked in (DOWN, UP) and (rest or asked == -out[-1]):
            out.append(asked)
        elif rest:
            start = score.notes[fingered[g[0]].score_index].start
            phase = start % bar
            on_bar = min(phase, bar - phase) < 1e-6
            out.append(DOWN if on_bar else UP)
        else:
            out.append(-out[-1])
    return out


def plan_bowing(score: Score, fingered: list[FingeredNote], config: BowingConfig | None = None,
                bow: BowGeometry | None = None) -> tuple[list[BowedNote], list[BowStroke]]:
    """Strokes and per-note bowing for the pitched notes of `score` (fingered in order)."""
    cfg = config or BowingConfig()
    length = (bow or BowGeometry()).length
    if not fingered:
        return [], []
    beat = score.seconds_per_beat
    groups, after_rest = _strokes(score, fingered, cfg.max_stroke_s)
    dirs = _directions(score, fingered, groups, after_rest)
    notes = [score.notes[f.score_index] for f in fingered]
    dur = np.array([n.duration * beat for n in notes])
    loud = np.array([0.5 * (n.dynamic + n.loudness_end) for n in notes])
    want = preferred_speed(loud, cfg)
    grid = np.linspace(cfg.margin, 1.0 - cfg.margin, cfg.grid)
    K = len(groups)
    # Stroke k's cost from start p to end e (G x G), and whether a retake may precede it.
    stroke_cost, can_retake = [], []
    for k, g in enumerate(groups):
        T = dur[g].sum()
        v_want = float((dur[g] * want[g]).sum() / T)
        travel = dirs[k] * (grid[None, :] - grid[:, None])
        v = np.maximum(travel, 1e-9) * length / T
        cost = cfg.speed_weight * np.log(v / v_want) ** 2
        cost += 50.0 * (np.log(np.maximum(cfg.min_speed / v, 1.0)) ** 2
                        + np.log(np.maximum(v / cfg.max_speed, 1.0)) ** 2)
        mid = 0.5 * (grid[None, :] + grid[:, None])
        lo = float((dur[g] * loud[g]).sum() / T)
        cost += cfg.region_weight * (mid - _region(lo)) ** 2
        # Start and end within the hair every string of the stroke allows (so is all between).
        lo_hair = max(cfg.string_range[fingered[i].string][0] for i in g)
        hi_hair = min(cfg.string_range[fingered[i].string][1] for i in g)
        inside = (grid >= lo_hair - 1e-9) & (grid <= hi_hair + 1e-9)
        if inside.sum() >= 2:
            cost = np.where(inside[:, None] & inside[None, :], cost, np.inf)
        stroke_cost.append(np.where(travel > 0, cost, np.inf))
        prev_last = groups[k - 1][-1] if k else None
        can_retake.append(k > 0 and (after_rest[k] or dur[prev_last] >= 2.5 * cfg.lift_s))
    # Forward pass over stroke starts; a stroke after a rest may start anywhere for free.
    acc = np.zeros(len(grid))
    from_start, from_prev_end = [], []
    for k in range(K):
        total = acc[:, None] + stroke_cost[k]
        best_start = np.argmin(total, axis=0)
        end_cost = total[best_start, np.arange(len(grid))]
        from_start.append(best_start)
        if k + 1 < K:
            jump = 0.0 if after_rest[k + 1] else cfg.retake
            j = int(np.argmin(end_cost))
            if can_retake[k + 1]:
                cont = np.inf if after_rest[k + 1] else 0.0
                stay = end_cost + cont
                lifted = end_cost[j] + jump
                acc = np.minimum(stay, lifted)
                from_prev_end.append((np.where(stay <= lifted, np.arange(len(grid)), j),
                                      stay > lifted))
            else:
                acc = end_cost
                from_prev_end.append((np.arange(len(grid)), np.zeros(len(grid), dtype=bool)))
        else:
            acc = end_cost
    # Backtrack: the end of the last stroke, then each stroke's start and previous end.
    ends = np.zeros(K, dtype=np.int64)
    starts = np.zeros(K, dtype=np.int64)
    lifted_before = np.zeros(K, dtype=bool)
    ends[-1] = int(np.argmin(acc))
    for k in range(K - 1, -1, -1):
        starts[k] = from_start[k][ends[k]]
        if k > 0:
            prev_end, lift = from_prev_end[k - 1]
            ends[k - 1] = prev_end[starts[k]]
            lifted_before[k] = bool(lift[starts[k]]) or after_rest[k]
    lifted_before[0] = True
    bowed: list[BowedNote] = []
    strokes: list[BowStroke] = []
    for k, g in enumerate(groups):
        p, e = grid[starts[k]], grid[ends[k]]
        share = dur[g] * want[g]
        edges = p + (e - p) * np.concatenate([[0.0], np.cumsum(share) / share.sum()])
        lift_after = k + 1 < K and lifted_before[k + 1] and not after_rest[k + 1]
        for j, i in enumerate(g):
            speed = (edges[j + 1] - edges[j]) * length / dur[i]
            f = fingered[i]
            sp = sounding_point(loud[i], f.stop_fraction, abs(speed) / want[i], cfg)
            bowed.append(BowedNote(f.score_index, f.string, k, dirs[k], float(edges[j]),
                                   float(edges[j + 1]), float(speed), sp,
                                   bool(lift_after and j == len(g) - 1)))
        strokes.append(BowStroke(tuple(g), dirs[k], float(p), float(e), bool(lifted_before[k])))
    return bowed, strokes
