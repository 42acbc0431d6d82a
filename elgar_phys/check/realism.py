"""How a performance moves, as numbers to set synthetic motion beside real motion.

Pure numpy functions of positions (metres, frames at `fps`): bow speed and bow changes, where
the left hand stops the strings, elbow and wrist angles, torso sway, and how joint motion
spreads over frequency bands. `motion_statistics` gathers them for a list of motions.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from elgar_phys.check import metrics

# Velocity bands (Hz) for the spectra: posture drift, phrasing, bowing and fingering, tremor
# and noise (30 fps puts Nyquist at 15 Hz).
DEFAULT_BANDS_HZ: tuple[tuple[float, float], ...] = ((0.0, 1.0), (1.0, 3.0), (3.0, 6.0),
                                                     (6.0, 15.0))


def bow_position(frog: np.ndarray, bow_dir: np.ndarray, anchor: np.ndarray) -> np.ndarray:
    """(T,) how far along the hair (m) a fixed point of the strings lies from the frog.

    It grows on a down-bow (the frog drawn away from the strings) and shrinks on an up-bow;
    its rate is the bow speed.
    """
    b = np.asarray(bow_dir, dtype=np.float64)
    b = b / np.linalg.norm(b, axis=-1, keepdims=True)
    return np.sum((np.asarray(anchor, dtype=np.float64) - np.asarray(frog)) * b, axis=-1)


def bow_speed(position: np.ndarray, fps: float) -> np.ndarray:
    """(T,) |d position / dt| (m/s) by central differences (one-sided at the ends)."""
    p = np.asarray(position, dtype=np.float64)
    if len(p) < 2:
        return np.zeros(len(p))
    return np.abs(np.gradient(p) * fps)


def bow_changes(position: np.ndarray, min_travel_m: float = 0.02) -> np.ndarray:
    """Frames where the bow turns: the extremes of `position` between which it travels at least
    `min_travel_m` (a hysteresis, so marker jitter and a trembling arm make no strokes). The
    first stroke's start is not a change."""
    p = np.asarray(position, dtype=np.float64)
    changes: list[int] = []
    direction, hi, lo, ext = 0, 0, 0, 0
    for i in range(1, len(p)):
        if direction == 0:  # until the first stroke has travelled far enough
            hi = i if p[i] > p[hi] else hi
            lo = i if p[i] < p[lo] else lo
            if p[hi] - p[lo] >= min_travel_m:
                direction = 1 if hi > lo else -1
                ext = hi if direction > 0 else lo
        elif direction * (p[i] - p[ext]) >= 0:
            ext = i
        elif direction * (p[ext] - p[i]) >= min_travel_m:
            changes.append(ext)
            direction, ext = -direction, i
    return np.asarray(changes, dtype=np.int64)


def stop_distance_from_nut(left_fingertips: np.ndarray, nut: np.ndarray, bridge: np.ndarray,
                           open_pitch_hz: np.ndarray, touch_threshold_m: float = 0.008
                           ) -> np.ndarray:
    """(T,) distance (m) from the nut of the stop the left hand makes (the implied pitch's
    stopping point), NaN where no fingertip touches a string."""
    pitch, string = metrics.implied_pitch(left_fingertips, nut, bridge, open_pitch_hz,
                                          touch_threshold_m)
    s = np.maximum(string, 0)
    length = np.linalg.norm(np.asarray(nut) - np.asarray(bridge), axis=-1)[s]
    frac = np.asarray(open_pitch_hz)[s] / np.where(string >= 0, pitch, 1.0)
    return np.where(string >= 0, (1.0 - frac) * length, np.nan)


def joint_angle(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """(T,) angle (degrees) at b between the segments b→a and b→c: 180 for a straight limb."""
    u = np.asarray(a, dtype=np.float64) - b
    v = np.asarray(c, dtype=np.float64) - b
    cos = np.sum(u * v, -1) / (np.linalg.norm(u, axis=-1) * np.linalg.norm(v, axis=-1))
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


def sway_amplitude(points: np.ndarray) -> float:
    """RMS distance (m) of a point (T, 3) from its mean position over the clip."""
    p = np.asarray(points, dtype=np.float64)
    return float(np.sqrt(np.mean(np.sum((p - p.mean(0)) ** 2, axis=-1))))


def velocity_power(positions: np.ndarray, fps: float) -> tuple[np.ndarray, np.ndarray]:
    """(frequencies (F,), power (F,)) of the joint velocities (T, J, 3), summed over joints and
    axes: |rfft|² of each velocity signal after removing its mean."""
    p = np.asarray(positions, dtype=np.float64)
    v = np.diff(p, axis=0) * fps
    v = v - v.mean(0)
    spec = np.abs(np.fft.rfft(v, axis=0)) ** 2
    return np.fft.rfftfreq(len(v), 1.0 / fps), spec.reshape(len(spec), -1).sum(-1)


def band_shares(freq: np.ndarray, power: np.ndarray,
                bands: Sequence[tuple[float, float]] = DEFAULT_BANDS_HZ) -> np.ndarray:
    """(B,) share of the power in each [lo, hi) band (the last band includes its top)."""
    freq, power = np.asarray(freq), np.asarray(power, dtype=np.float64)
    out = []
    for i, (lo, hi) in enumerate(bands):
        top = freq <= hi if i == len(bands) - 1 else freq < hi
        out.append(power[(freq >= lo) & top].sum())
    out = np.asarray(out)
    total = out.sum()
    return out / total if total > 0 else np.full(len(out), np.nan)


# ---- a whole motion --------------------------------------------------------------------------


@dataclass
class ClipSignals:
    """The per-frame signals of one clip that the statistics pool."""

    fps: float
    bow_speed: np.ndarray  # (T,) m/s on frames with the bow on a string
    bow_changes: int
    stops: np.ndarray  # (K,) m from the nut, frames with a stop
    angles: dict[str, np.ndarray]  # name → (T,) degrees
    sway_m: float
    power: dict[str, tuple[np.ndarray, np.ndarray]]  # group → (freq, power)
    duration_s: float


ARM_ANGLES = {"left elbow": ("left_shoulder", "left_elbow", "left_wrist"),
              "right elbow": ("right_shoulder", "right_elbow", "right_wrist"),
              "left wrist": ("left_elbow", "left_wrist", "left_middle1"),
              "right wrist": ("right_elbow", "right_wrist", "right_middle1")}


def clip_signals(motion, geom=None, bow_string_threshold_m: float = 0.012,
                 min_travel_m: float = 0.02) -> ClipSignals:
    """FK of a motion (with a bow) into the signals the realism statistics pool."""
    from elgar_phys.geometry import skeleton
    from elgar_phys.geometry.cello import default_cello
    from elgar_phys.motion.positions import motion_positions

    geom = geom or default_cello()
    pos, _ = motion_positions(motion)
    J, ix = pos.joints, skeleton.JOINT_INDEX
    if motion.bow_dir is None:
        raise ValueError("realism statistics need a bow direction")
    along = bow_position(pos.frog, motion.bow_dir, geom.string_origin)
    on, _ = metrics.bow_string(pos.frog, pos.tip, geom.nut, geom.bridge, bow_string_threshold_m)
    speed = bow_speed(along, motion.fps)
    stops = stop_distance_from_nut(pos.left_fingertips, geom.nut, geom.bridge,
                                   geom.open_pitch_hz)
    angles = {name: joint_angle(J[:, ix[a]], J[:, ix[b]], J[:, ix[c]])
              for name, (a, b, c) in ARM_ANGLES.items()}
    hands = list(skeleton.LEFT_HAND_JOINTS + skeleton.RIGHT_HAND_JOINTS)
    body = [j for j in skeleton.BODY_JOINTS if j not in hands]
    power = {"body joints": velocity_power(J[:, body], motion.fps),
             "finger joints": velocity_power(J[:, hands], motion.fps)}
    return ClipSignals(motion.fps, speed[on >= 0] if (on >= 0).any() else speed,
                       len(bow_changes(along, min_travel_m)), stops[np.isfinite(stops)],
                       angles, sway_amplitude(J[:, ix["neck"]]), power, motion.duration_s)


def _pooled_shares(clips: Sequence[ClipSignals], group: str,
                   bands: Sequence[tuple[float, float]]) -> np.ndarray:
    """Band shares of the clips' power, each clip weighted by its length (clips of different
    lengths have different frequency grids, so shares are pooled, not spectra)."""
    shares = np.stack([band_shares(*c.power[group], bands) for c in clips])
    w = np.array([c.duration_s for c in clips])
    ok = np.all(np.isfinite(shares), axis=1)
    if not ok.any():
        return np.full(len(bands), np.nan)
    return (shares[ok] * w[ok, None]).sum(0) / w[ok].sum()


def motion_statistics(clips: Sequence[ClipSignals],
                      bands: Sequence[tuple[float, float]] = DEFAULT_BANDS_HZ
                      ) -> dict[str, float]:
    """Named scalar statistics pooled over clips (units in the names)."""
    out: dict[str, float] = {}
    speed = np.concatenate([c.bow_speed for c in clips])
    for q in (10, 50, 90):
        out[f"bow speed p{q} (m/s)"] = float(np.percentile(speed, q)) if speed.size else np.nan
    duration = sum(c.duration_s for c in clips)
    out["bow changes per second"] = sum(c.bow_changes for c in clips) / duration
    stops = np.concatenate([c.stops for c in clips])
    out["stops: share of frames"] = stops.size / sum(round(c.duration_s * c.fps) for c in clips)
    for name, fn in (("min", np.min), ("max", np.max)):
        out[f"stop from the nut {name} (mm)"] = float(fn(stops)) * 1e3 if stops.size else np.nan
    for name in ARM_ANGLES:
        a = np.concatenate([c.angles[name] for c in clips])
        lo, hi = np.percentile(a, [5, 95])
        out[f"{name} angle p5 (deg)"] = float(lo)
        out[f"{name} angle p95 (deg)"] = float(hi)
    w = np.array([c.duration_s for c in clips])
    out["torso sway, neck RMS (mm)"] = float(np.average([c.sway_m for c in clips], weights=w)) \
        * 1e3
    for group in clips[0].power:
        for (lo, hi), share in zip(bands, _pooled_shares(clips, group, bands), strict=True):
            out[f"{group} velocity {lo:g}-{hi:g} Hz share"] = float(share)
    return out


def ratio_flags(synthetic: dict[str, float], real: dict[str, float], factor: float = 1.5
                ) -> dict[str, tuple[float, bool]]:
    """Per statistic: synthetic / real and whether it lies outside [1/factor, factor] (NaN and
    not flagged where the real value is zero or either is missing)."""
    out = {}
    for k, r in real.items():
        s = synthetic.get(k, np.nan)
        ratio = s / r if np.isfinite(s) and np.isfinite(r) and r != 0 else np.nan
        out[k] = (ratio, bool(np.isfinite(ratio) and not 1 / factor <= ratio <= factor))
    return out
