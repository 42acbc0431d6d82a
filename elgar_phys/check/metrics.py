"""Metrics of a cello performance motion, as pure numpy functions of positions.

Paper metrics (ELGAR): finger-contact distance (FCD), bow-string distance (BSD), bowing F1
(BF1) and bowing cosine similarity (BCS). Physics metrics: penetration statistics, contact
ratio, foot skate and float, jerk. Musical correctness: implied and played pitch against f0,
string agreement.

Conventions: positions in metres in the world frame (z up, floor at z = 0); frames at `fps`
(30 by default); the cello's strings are given as `nut (4, 3)` and `bridge (4, 3)` end points
and `open_pitch_hz (4,)`, ordered C, G, D, A (string index 0..3, −1 means none). Results whose
name ends in `_mm` are millimetres. A mean over an empty set of frames is NaN.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from elgar_phys.core.pitch import within_cents
from elgar_phys.geometry.distance import (
    point_segment_distance,
    point_segment_param,
    segment_segment_distance,
)

FPS = 30
A_STRING = 3
_EPS = 1e-12


# --------------------------------------------------------------------------------------------
# Geometry
# --------------------------------------------------------------------------------------------


def _mean_or_nan(x: np.ndarray) -> float:
    return float(np.mean(x)) if x.size else float("nan")


# --------------------------------------------------------------------------------------------
# Paper metrics: FCD, BSD, BF1, BCS
# --------------------------------------------------------------------------------------------

class FCDResult(NamedTuple):
    mean_mm: float  # mean over frames with at least one candidate; NaN if there is none
    per_frame_mm: np.ndarray  # (T,) NaN where the frame has no candidate
    chosen_string: np.ndarray  # (T,) int, the string of the nearest candidate, −1 where none
    chosen_point: np.ndarray  # (T, 3) the nearest candidate, NaN where none


def fcd(fingertips: np.ndarray, candidates: np.ndarray, candidate_mask: np.ndarray) -> FCDResult:
    """Finger-contact distance (mm): nearest left fingertip to nearest contact candidate.

    fingertips (T, F, 3) left-hand fingertips; candidates (T, 4, 3) per-string contact points
    of the audio's pitch; candidate_mask (T, 4) which strings can play it. The candidate that
    attains the minimum over fingertips × candidates is the motion's "intent" and chooses the
    string (used by BSD). NaN fingertips or candidates are ignored.
    """
    tips = np.asarray(fingertips, dtype=np.float64)
    cand = np.asarray(candidates, dtype=np.float64)
    mask = np.asarray(candidate_mask, dtype=bool) & np.all(np.isfinite(cand), axis=-1)
    d = np.linalg.norm(tips[:, :, None, :] - cand[:, None, :, :], axis=-1)  # (T, F, 4)
    d = np.where(mask[:, None, :] & ~np.isnan(d), d, np.inf)
    per_string = d.min(axis=1)  # (T, 4)
    has = np.isfinite(per_string).any(axis=1)  # a candidate and a finite fingertip
    string = np.where(has, per_string.argmin(axis=1), -1)
    per_frame = np.where(has, per_string.min(axis=1), np.nan) * 1000.0
    point = np.full((len(cand), 3), np.nan)
    rows = np.flatnonzero(has)
    point[rows] = cand[rows, string[rows]]
    return FCDResult(_mean_or_nan(per_frame[has]), per_frame, string.astype(int), point)


class BSDResult(NamedTuple):
    mean_mm: float  # mean over frames with a string; NaN if there is none
    per_frame_mm: np.ndarray  # (T,) NaN where string < 0


def bsd(frog: np.ndarray, tip: np.ndarray, nut: np.ndarray, bridge: np.ndarray,
        string: np.ndarray) -> BSDResult:
    """Bow-string distance (mm): bow hair segment frog→tip to the string segment nut→bridge.

    frog, tip (T, 3); string (T,) int, the string to be bowed (FCD's choice), −1 for none.
    """
    frog, tip = np.asarray(frog, dtype=np.float64), np.asarray(tip, dtype=np.float64)
    nut, bridge = np.asarray(nut, dtype=np.float64), np.asarray(bridge, dtype=np.float64)
    string = np.asarray(string, dtype=int)
    has = string >= 0
    s = np.where(has, string, 0)
    d = segment_segment_distance(frog, tip, nut[s], bridge[s]) * 1000.0
    per_frame = np.where(has, d, np.nan)
    return BSDResult(_mean_or_nan(per_frame[has]), per_frame)


class BowChanges(NamedTuple):
    indices: np.ndarray  # (N,) int frame of each change
    directions: np.ndarray  # (N,) int, +1 into a down-bow, −1 into an up-bow


def frog_bridge_distance(frog: np.ndarray, bridge_a: np.ndarray) -> np.ndarray:
    """(T,) distance (m) from the frog to the A string's bridge point."""
    return np.linalg.norm(np.asarray(frog, dtype=np.float64) - np.asarray(bridge_a), axis=-1)


def _moving_average(x: np.ndarray, window: int) -> np.ndarray:
    """Centred moving average over `window` frames, edges padded with the end values."""
    if window <= 1 or len(x) == 0:
        return x
    left = (window - 1) // 2
    padded = np.pad(x, (left, window - 1 - left), mode="edge")
    return np.convolve(padded, np.ones(window) / window, mode="valid")


def bow_changes(frog: np.ndarray, bridge_a: np.ndarray, smooth: int = 0,
                eps_m: float = 1e-7) -> BowChanges:
    """Bow changes: sign flips of the per-frame change of ‖frog − bridge_A‖.

    The distance grows while the frog is drawn away from the strings (a down-bow) and shrinks
    on an up-bow. With v[t] = d[t+1] − d[t], a change at frame t means v[t] has the opposite
    sign of the last nonzero v before it, i.e. t is the frame where the new stroke begins (the
    extremum of d, or the last frame of a plateau). Label +1: the distance starts to grow (into
    a down-bow); −1: it starts to shrink (into an up-bow). Steps with |v| ≤ eps_m (m/frame)
    are plateaus and carry the last nonzero sign; the first stroke is not a change. `smooth`
    > 1 averages d over that many frames first.
    """
    d = _moving_average(frog_bridge_distance(frog, bridge_a), int(smooth))
    v = np.diff(d)
    sign = np.where(v > eps_m, 1, np.where(v < -eps_m, -1, 0))
    moving = np.flatnonzero(sign)
    if moving.size < 2:
        return BowChanges(np.zeros(0, dtype=int), np.zeros(0, dtype=int))
    signs = sign[moving]
    flips = np.flatnonzero(signs[1:] != signs[:-1]) + 1
    return BowChanges(moving[flips].astype(int), signs[flips].astype(int))


class BF1Result(NamedTuple):
    precision: float
    recall: float
    f1: float
    tp: int


def _match_changes(pred: Sequence[np.ndarray], ref: Sequence[np.ndarray], tol: int) -> int:
    """Number of one-to-one matches, same direction and |Δframe| ≤ tol, greedy by distance."""
    p_idx, p_dir = (np.asarray(x, dtype=int) for x in pred[:2])
    r_idx, r_dir = (np.asarray(x, dtype=int) for x in ref[:2])
    gap = np.abs(p_idx[:, None] - r_idx[None, :])
    ok = (gap <= tol) & (p_dir[:, None] == r_dir[None, :])
    pairs = np.argwhere(ok)
    order = np.lexsort((pairs[:, 1], pairs[:, 0], gap[ok]))  # by gap, then pred, then ref
    used_p, used_r, tp = set(), set(), 0
    for i, j in pairs[order]:
        if i not in used_p and j not in used_r:
            used_p.add(i)
            used_r.add(j)
            tp += 1
    return tp


def _prf(tp: int, n_pred: int, n_ref: int) -> BF1Result:
    """Precision, recall, F1 from counts; both sets empty is a perfect score, else 0/0 → 0."""
    if n_pred == 0 and n_ref == 0:
        return BF1Result(1.0, 1.0, 1.0, 0)
    precision = tp / n_pred if n_pred else 0.0
    recall = tp / n_ref if n_ref else 0.0
    f1 = 2 * precision * recall / (precision + recall) if precision + recall else 0.0
    return BF1Result(precision, recall, f1, tp)


def bf1(pred: Sequence[np.ndarray], ref: Sequence[np.ndarray], tol: int = 3) -> BF1Result:
    """Bowing F1 of one clip: predicted vs reference bow changes, tolerance ±tol frames.

    pred, ref: (indices, directions), e.g. `BowChanges`. A prediction within ±tol frames of a
    reference change of the same direction is a true positive; each change matches at most once.
    """
    tp = _match_changes(pred, ref, tol)
    return _prf(tp, len(pred[0]), len(ref[0]))


def bf1_pooled(pairs: Sequence[tuple[Sequence[np.ndarray], Sequence[np.ndarray]]],
               tol: int = 3) -> BF1Result:
    """Bowing F1 pooled over clips: TP, FP and FN summed over (pred, ref) pairs, then F1."""
    tp = n_pred = n_ref = 0
    for pred, ref in pairs:
        tp += _match_changes(pred, ref, tol)
        n_pred += len(pred[0])
        n_ref += len(ref[0])
    return _prf(tp, n_pred, n_ref)


def bow_relative_position(frog: np.ndarray, bridge_a: np.ndarray,
                          bow_length: float) -> np.ndarray:
    """(T,) ‖frog − bridge_A‖ − bow_length / 2 (m): < 0 lower half on the string, > 0 upper."""
    return frog_bridge_distance(frog, bridge_a) - bow_length / 2.0


def cosine_similarity(x: np.ndarray, y: np.ndarray) -> float:
    """Cosine of the angle between flattened x and y; 0 if either is all zero."""
    x = np.ravel(np.asarray(x, dtype=np.float64))
    y = np.ravel(np.asarray(y, dtype=np.float64))
    nx, ny = np.linalg.norm(x), np.linalg.norm(y)
    if nx <= _EPS or ny <= _EPS:
        return 0.0
    return float(np.dot(x, y) / (nx * ny))


def bcs(frog_pred: np.ndarray, frog_ref: np.ndarray, bridge_a: np.ndarray,
        bow_length: float) -> float:
    """Bowing cosine similarity in [−1, 1] of the bow's relative position over time."""
    r_pred = bow_relative_position(frog_pred, bridge_a, bow_length)
    r_ref = bow_relative_position(frog_ref, bridge_a, bow_length)
    if r_pred.shape != r_ref.shape:
        raise ValueError(f"motion and reference differ in length: {r_pred.shape} vs {r_ref.shape}")
    return cosine_similarity(r_pred, r_ref)


# --------------------------------------------------------------------------------------------
# Physics metrics
# --------------------------------------------------------------------------------------------

def frame_runs(flags: np.ndarray) -> list[tuple[int, int]]:
    """Contiguous runs of True as (start, stop) frame pairs, stop exclusive."""
    f = np.concatenate([[False], np.asarray(flags, dtype=bool), [False]]).astype(np.int8)
    edges = np.flatnonzero(np.diff(f))
    return [(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2], strict=True)]


def penetration_stats(depth_m: np.ndarray, threshold_m: float = 0.0) -> dict:
    """Penetration depth statistics of one pair class.

    depth_m (T,) or (T, K): penetration depth (m), positive inside; NaN counts as none. A
    frame penetrates when its deepest point exceeds threshold_m. Returns max_mm (deepest over
    the clip, 0 if none), mean_mm (mean over penetrating frames of the per-frame deepest, 0 if
    none), frame_ratio (share of penetrating frames), frames (int indices) and ranges
    ((start, stop) runs of penetrating frames, stop exclusive).
    """
    depth = np.asarray(depth_m, dtype=np.float64)
    if depth.ndim == 1:
        depth = depth[:, None]
    per_frame = np.max(np.where(np.isnan(depth), -np.inf, depth), axis=1, initial=-np.inf)
    pen = per_frame > threshold_m
    deepest = per_frame[pen]
    return {
        "max_mm": float(deepest.max() * 1000.0) if deepest.size else 0.0,
        "mean_mm": float(deepest.mean() * 1000.0) if deepest.size else 0.0,
        "frame_ratio": float(pen.mean()) if pen.size else 0.0,
        "frames": np.flatnonzero(pen),
        "ranges": frame_runs(pen),
    }


def contact_ratio(distance_m: np.ndarray, active: np.ndarray, threshold_m: float) -> float:
    """Share of active frames whose distance (m) is ≤ threshold_m; NaN without active frames."""
    d = np.asarray(distance_m, dtype=np.float64)
    active = np.asarray(active, dtype=bool)
    if not active.any():
        return float("nan")
    return float(np.mean(d[active] <= threshold_m))


def foot_skate(foot_pos: np.ndarray, fps: float = FPS, contact_height_m: float = 0.05) -> float:
    """Mean horizontal speed (m/s) of foot points while in floor contact; NaN if never.

    foot_pos (T, K, 3). A point is in contact over the step t → t+1 when its height above the
    floor (z = 0) is ≤ contact_height_m at both frames.
    """
    p = np.asarray(foot_pos, dtype=np.float64)
    speed = np.linalg.norm(np.diff(p[..., :2], axis=0), axis=-1) * fps  # (T−1, K)
    low = p[..., 2] <= contact_height_m
    contact = low[1:] & low[:-1]
    return _mean_or_nan(speed[contact])


def foot_float(foot_pos: np.ndarray) -> float:
    """Mean height (mm) of the lowest foot point per frame above the floor (z = 0).

    foot_pos (T, K, 3). Frames whose lowest point is below the floor count as 0 (that is
    penetration, measured by `penetration_stats`).
    """
    p = np.asarray(foot_pos, dtype=np.float64)
    lowest = p[..., 2].min(axis=1)
    return _mean_or_nan(np.maximum(lowest, 0.0)) * 1000.0


def jerk(positions: np.ndarray, fps: float = FPS) -> float:
    """Mean magnitude (m/s³) of the third finite difference of positions (T, J, 3); NaN if T < 4."""
    p = np.asarray(positions, dtype=np.float64)
    if len(p) < 4:
        return float("nan")
    j = np.diff(p, n=3, axis=0) * fps**3
    return float(np.linalg.norm(j, axis=-1).mean())


# --------------------------------------------------------------------------------------------
# Musical correctness: pitch and strings
# --------------------------------------------------------------------------------------------


def string_geometry(points: np.ndarray, nut: np.ndarray,
                     bridge: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distance (m) of points (T, F, 3) to each string and stop fraction, both (T, F, 4).

    The stop fraction is |bridge → projection| / string length, the projection clamped to the
    string and the fraction to [1e-3, 1].
    """
    p = np.asarray(points, dtype=np.float64)[:, :, None, :]
    nut, bridge = np.asarray(nut, dtype=np.float64), np.asarray(bridge, dtype=np.float64)
    dist = point_segment_distance(p, bridge, nut)
    frac = np.clip(point_segment_param(p, bridge, nut), 1e-3, 1.0)
    return dist, frac


def implied_pitch(fingertip_points: np.ndarray, nut: np.ndarray, bridge: np.ndarray,
                  open_pitch_hz: np.ndarray,
                  touch_threshold_m: float = 0.008) -> tuple[np.ndarray, np.ndarray]:
    """Pitch (Hz) the string under the playing fingertip would sound, and that string.

    A fingertip touches a string within touch_threshold_m of it. The string under the playing
    fingertip is the one whose touching fingertip lies nearest to it; it vibrates from the
    bridge to the touching fingertip nearest the bridge, so f = f_open / fraction and a lower
    finger left down nearer the nut does not change the pitch. Returns pitch_hz (T,) and
    string (T,) int, NaN and −1 where no fingertip touches a string.
    """
    dist, frac = string_geometry(fingertip_points, nut, bridge)
    touch = dist <= touch_threshold_m
    nearest = np.where(touch, dist, np.inf).min(axis=1)  # (T, 4)
    stop = np.where(touch, frac, np.inf).min(axis=1)  # (T, 4)
    has = np.isfinite(nearest).any(axis=1)
    string = np.where(has, nearest.argmin(axis=1), -1)
    s = np.maximum(string, 0)
    rows = np.arange(len(string))
    pitch = np.asarray(open_pitch_hz, dtype=np.float64)[s] / np.where(has, stop[rows, s], 1.0)
    return np.where(has, pitch, np.nan), string.astype(int)


def played_pitch(fingertip_points: np.ndarray, bow_string: np.ndarray, nut: np.ndarray,
                 bridge: np.ndarray, open_pitch_hz: np.ndarray,
                 touch_threshold_m: float = 0.008) -> np.ndarray:
    """(T,) pitch (Hz) sounded by the bowed string, NaN where the bow is on no string.

    The string bow_string (T,) vibrates from the bridge to the fingertip touching it (within
    touch_threshold_m) nearest the bridge, or open when none touches it.
    """
    dist, frac = string_geometry(fingertip_points, nut, bridge)
    bow_string = np.asarray(bow_string, dtype=int)
    has = bow_string >= 0
    s = np.maximum(bow_string, 0)
    rows = np.arange(len(s))
    touch = dist[rows, :, s] <= touch_threshold_m  # (T, F)
    stop = np.where(touch, frac[rows, :, s], 1.0).min(axis=1, initial=1.0)
    pitch = np.asarray(open_pitch_hz, dtype=np.float64)[s] / stop
    return np.where(has, pitch, np.nan)


def pitch_accuracy(pitch_hz: np.ndarray, f0_hz: np.ndarray, voiced: np.ndarray,
                   tol_cents: float = 50.0) -> float:
    """Share of voiced frames (with a valid f0) whose pitch is within ±tol_cents of f0.

    A NaN pitch counts as wrong; NaN when there is no voiced frame.
    """
    f0 = np.asarray(f0_hz, dtype=np.float64)
    frames = np.asarray(voiced, dtype=bool) & np.isfinite(f0) & (f0 > 0)
    if not frames.any():
        return float("nan")
    return float(np.mean(within_cents(np.asarray(pitch_hz)[frames], f0[frames], tol_cents)))


def string_agreement(bow_string: np.ndarray, stop_string: np.ndarray,
                     voiced: np.ndarray) -> float:
    """Share of voiced, stopped frames (stop_string ≥ 0) whose bowed string is the stopped one.

    NaN when no voiced frame has a stopped string (open-string notes are judged by
    `played_pitch` instead).
    """
    bow_string = np.asarray(bow_string, dtype=int)
    stop_string = np.asarray(stop_string, dtype=int)
    frames = np.asarray(voiced, dtype=bool) & (stop_string >= 0)
    if not frames.any():
        return float("nan")
    return float(np.mean(bow_string[frames] == stop_string[frames]))


def bow_string(frog: np.ndarray, tip: np.ndarray, nut: np.ndarray, bridge: np.ndarray,
               threshold_m: float) -> tuple[np.ndarray, np.ndarray]:
    """The string nearest the bow hair frog→tip, −1 if farther than threshold_m.

    frog, tip (T, 3). Returns string (T,) int and distance (T, 4) in m to every string.
    """
    frog = np.asarray(frog, dtype=np.float64)[:, None, :]
    tip = np.asarray(tip, dtype=np.float64)[:, None, :]
    nut, bridge = np.asarray(nut, dtype=np.float64), np.asarray(bridge, dtype=np.float64)
    dist = segment_segment_distance(frog, tip, nut, bridge)  # (T, 4)
    nearest = dist.argmin(axis=1)
    close = dist[np.arange(len(dist)), nearest] <= threshold_m
    return np.where(close, nearest, -1).astype(int), dist
