"""`check`: the physics-checked verdict on a cello performance motion.

Two layers. `position_metrics` needs only positions (left fingertips, frog, tip, joints), so it
applies equally to a motion file and to raw motion-capture keypoints. `check_motion` adds the
physics: the motion is posed in the MuJoCo scene and its primitives are queried against the
exact cello meshes, per pair class.
"""

from __future__ import annotations

import os
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import torch

from elgar_phys.audio.targets import MIN_VOICED_SHARE, PlayingTargets
from elgar_phys.check import metrics
from elgar_phys.core import pitch
from elgar_phys.core.threads import torch_threads
from elgar_phys.geometry.bow import BowGeometry
from elgar_phys.geometry.cello import CelloGeometry, default_cello
from elgar_phys.geometry.kinematics import BodyModel
from elgar_phys.motion.file import Motion
from elgar_phys.motion.positions import (
    CHUNK_FRAMES,
    PerformancePositions,
    chunked_positions,
    frame_chunks,
    motion_positions,
)

if TYPE_CHECKING:
    from elgar_phys.scene.primitives import PrimitiveLayout

A_STRING = metrics.A_STRING


@dataclass
class CheckConfig:
    # A fingertip within this of a string's axis presses it (implied pitch; SPD-GEN's rule).
    touch_threshold_m: float = 0.008
    # The playing fingertip is in contact when within this of the played string's axis.
    fingertip_contact_m: float = 0.003
    # The bow is on the string nearest its hair line when closer than this...
    bow_string_threshold_m: float = 0.012
    # ...and in contact with it when closer than string radius + hair half-thickness + this.
    bow_contact_tolerance_m: float = 0.0015
    # Depths at or below this are touching, not penetrating (mesh and capsule tolerance).
    penetration_tolerance_m: float = 0.0005
    bow_change_tolerance_frames: int = 3
    # A pitch this close to an open string's (either side) is that open string: no real stop
    # lies nearer the nut than the half position a semitone up, and bowed open strings sound
    # a few cents sharp at the attack.
    open_string_cents: float = 30.0
    with_mujoco: bool = True
    # Frames posed, queried and replayed at once. A long recording's working set stays that of
    # this many frames (about 60 KB a frame); only the per-frame results grow with its length.
    chunk_frames: int = CHUNK_FRAMES
    # CPU threads: the mesh queries split their frames over them and the MuJoCo replay runs
    # beside them (both release the GIL). None: one per available core; 1: all in sequence.
    threads: int | None = None
    # Where the warp mesh and segment queries run: "cpu", "cuda" or "cuda:N". FK and the
    # metrics stay on the CPU in float64, and MuJoCo is a CPU library, so the replay does too.
    device: str = "cpu"

    def resolved_threads(self) -> int:
        if self.threads is not None:
            return max(1, int(self.threads))
        if hasattr(os, "sched_getaffinity"):
            return max(1, len(os.sched_getaffinity(0)))
        return os.cpu_count() or 1


@dataclass
class Thresholds:
    """What a motion must meet to pass (exit 0). Any field can be set from a JSON file."""

    penetration_max_mm: float = 2.0
    penetration_frame_ratio: float = 0.01
    fcd_mm: float = 10.0
    bsd_mm: float = 4.0
    implied_pitch_accuracy: float = 0.85
    string_agreement: float = 0.85
    foot_float_mm: float = 30.0

    @classmethod
    def refined(cls) -> Thresholds:
        """What a refined motion is held to: the same penetration limits, and the contact, bow
        and pitch that the refinement makes possible (FCD ≤ 5 mm, BSD ≤ 2 mm, implied pitch
        ≥ 95 %) where a generated motion is held to the model's."""
        return cls(fcd_mm=5.0, bsd_mm=2.0, implied_pitch_accuracy=0.95)

    @classmethod
    def from_json(cls, path: str | Path, base: Thresholds | None = None) -> Thresholds:
        """The fields a JSON object sets, the others from `base` (default: the check's)."""
        from elgar_phys.core.inputs import LIMITS, InputError, read_json

        try:
            data = read_json(path, "thresholds file", LIMITS.max_small_json_bytes)
        except InputError as err:
            raise ValueError(f"unreadable thresholds: {err}") from None
        if not isinstance(data, dict):
            raise ValueError(f"{path}: thresholds must be a JSON object")
        known = {f.name for f in fields(cls)}
        unknown = set(data) - known
        if unknown:
            raise ValueError(f"{path}: unknown thresholds {sorted(unknown)}; "
                             f"known: {sorted(known)}")
        # NaN or a negative limit would switch a test off, so only finite numbers >= 0 count.
        bad = [k for k, v in data.items() if isinstance(v, bool) or not isinstance(v, int | float)
               or not 0 <= v < float("inf")]
        if bad:
            raise ValueError(f"{path}: thresholds must be numbers, finite and >= 0: "
                             f"{sorted(bad)}")
        return replace(base or cls(), **{k: float(v) for k, v in data.items()})


@dataclass
class CheckReport:
    name: str
    num_frames: int
    fps: float
    summary: dict[str, float | int | str | None]
    classes: dict[str, dict] = field(default_factory=dict)
    series: dict[str, np.ndarray] = field(default_factory=dict)
    # Musical faults as frame runs [start, stop): pitch_error, string_mismatch, bow_off_string.
    events: dict[str, list[tuple[int, int]]] = field(default_factory=dict)
    failures: list[str] = field(default_factory=list)

    @property
    def passed(self) -> bool:
        return not self.failures

    def to_json(self) -> dict:
        def clean(v):
            if isinstance(v, np.ndarray):
                return [clean(x) for x in v.tolist()]
            if isinstance(v, list | tuple):
                return [clean(x) for x in v]
            if isinstance(v, dict):
                return {k: clean(x) for k, x in v.items()}
            if isinstance(v, float | np.floating):
                return None if not np.isfinite(v) else round(float(v), 6)
            if isinstance(v, np.integer):
                return int(v)
            return v

        return clean({"name": self.name, "num_frames": self.num_frames, "fps": self.fps,
                      "passed": self.passed, "failures": self.failures,
                      "summary": self.summary, "classes": self.classes,
                      "events": self.events, "series": self.series})


def _nanmean(x: np.ndarray) -> float:
    x = np.asarray(x, dtype=np.float64)
    x = x[np.isfinite(x)]
    return float(x.mean()) if x.size else float("nan")


def contact_strings(left_fingertips: np.ndarray, targets: PlayingTargets,
                    config: CheckConfig | None = None
                    ) -> tuple[np.ndarray, metrics.FCDResult, np.ndarray]:
    """The string each frame of (T, F, 3) fingertips is measured against: (string or -1, the
    FCD it comes from, open-string frames).

    A pitch an open string sounds needs no finger (ELGAR measures the note-playing finger), so
    those frames leave FCD and take that open string; the others take FCD's choice, the
    candidate stop nearest the fingertips.
    """
    config = config or CheckConfig()
    cand, mask, frac = targets.candidates_on(len(left_fingertips))
    near_open = mask & (frac >= 2.0 ** (-config.open_string_cents / 1200.0))
    is_open = near_open.any(axis=1)
    fcd = metrics.fcd(left_fingertips, cand, mask & ~is_open[:, None])
    return np.where(is_open, near_open.argmax(axis=1), fcd.chosen_string), fcd, is_open


def position_metrics(pos: PerformancePositions, targets: PlayingTargets | None,
                     geom: CelloGeometry | None = None, config: CheckConfig | None = None,
                     reference: PerformancePositions | None = None
                     ) -> tuple[dict, dict[str, np.ndarray]]:
    """Paper metrics and musical correctness from positions alone: (summary, per-frame series)."""
    geom = geom or default_cello()
    config = config or CheckConfig()
    t = pos.num_frames
    summary: dict[str, float | int | str | None] = {}
    series: dict[str, np.ndarray] = {}
    nut, bridge, open_hz = geom.nut, geom.bridge, geom.open_pitch_hz

    bow_string = np.full(t, -1)
    hair_dist = None
    if pos.frog is not None and pos.tip is not None:
        bow_string, hair_dist = metrics.bow_string(pos.frog, pos.tip, nut, bridge,
                                                   config.bow_string_threshold_m)
        series["bow_string"] = bow_string
        series["bow_string_distance_mm"] = hair_dist.min(axis=1) * 1e3
    stop_pitch, stop_string = metrics.implied_pitch(pos.left_fingertips, nut, bridge, open_hz,
                                                    config.touch_threshold_m)
    series["stop_string"] = stop_string
    # With no finger down, the bowed string sounds open.
    open_bowed = np.where(bow_string >= 0, open_hz[np.maximum(bow_string, 0)], np.nan)
    implied = np.where(np.isfinite(stop_pitch), stop_pitch, open_bowed)
    series["implied_pitch_hz"] = implied

    if targets is not None:
        n = min(t, targets.num_frames)
        voiced = np.zeros(t, dtype=bool)
        voiced[:n] = targets.voiced[:n]
        f0 = np.zeros(t)
        f0[:n] = targets.f0_hz[:n]
        series["f0_hz"] = f0
        summary["voiced_frames"] = int(voiced.sum())
        summary["pitch_source"] = targets.source
        if targets.unsure is not None:
            unsure = np.zeros(t, dtype=bool)
            unsure[:n] = targets.unsure[:n]
            summary["pitch_unsure_frames"] = int(unsure.sum())
            series["pitch_unsure"] = unsure
        target_string, fcd, is_open = contact_strings(pos.left_fingertips, targets, config)
        summary["fcd_mm"] = fcd.mean_mm
        summary["open_string_frames"] = int(is_open.sum())
        series["fcd_mm"] = fcd.per_frame_mm
        series["target_string"] = target_string
        if pos.frog is not None:
            bsd = metrics.bsd(pos.frog, pos.tip, nut, bridge, target_string)
            summary["bsd_mm"] = bsd.mean_mm
            series["bsd_mm"] = bsd.per_frame_mm
        summary["implied_pitch_accuracy"] = metrics.pitch_accuracy(implied, f0, voiced)
        series["pitch_error"] = voiced & ~pitch.within_cents(implied, f0)
        if pos.frog is not None:
            played = metrics.played_pitch(pos.left_fingertips, bow_string, nut, bridge, open_hz,
                                          config.touch_threshold_m)
            series["played_pitch_hz"] = played
            summary["played_pitch_accuracy"] = metrics.pitch_accuracy(played, f0, voiced)
            summary["string_agreement"] = metrics.string_agreement(bow_string, stop_string,
                                                                   voiced)
            series["string_mismatch"] = (voiced & (bow_string >= 0) & (stop_string >= 0)
                                         & (bow_string != stop_string))
        # Contact of the playing fingertip (stopped notes) and of the hair (all voiced notes).
        rows = np.arange(t)
        stopped = fcd.chosen_string >= 0
        has = target_string >= 0
        s = np.maximum(target_string, 0)
        tip_to_string = geom.distance_to_string(pos.left_fingertips)[rows, :, s].min(axis=1)
        summary["fingertip_contact_ratio"] = metrics.contact_ratio(
            tip_to_string, stopped, config.fingertip_contact_m)
        if hair_dist is not None:
            hair_half = BowGeometry().hair_thickness / 2
            limit = np.asarray(geom.string_radius)[s] + hair_half + config.bow_contact_tolerance_m
            summary["bow_contact_ratio"] = metrics.contact_ratio(
                hair_dist[rows, s] - limit, has, 0.0)
            series["bow_off_string"] = has & (hair_dist[rows, s] > limit)
    if pos.joints is not None and t >= 4:
        summary["jerk_m_s3"] = metrics.jerk(pos.joints, pos.fps)
    if reference is not None and pos.frog is not None and reference.frog is not None:
        n = min(t, reference.num_frames)
        bridge_a = bridge[A_STRING]
        pred = metrics.bow_changes(pos.frog[:n], bridge_a)
        ref = metrics.bow_changes(reference.frog[:n], bridge_a)
        bf = metrics.bf1(pred, ref, config.bow_change_tolerance_frames)
        summary["bf1"] = bf.f1
        summary["bcs"] = metrics.bcs(pos.frog[:n], reference.frog[:n], bridge_a,
                                     BowGeometry().length)
    return summary, series


def _class_stats(depth: np.ndarray, tol: float) -> dict:
    stats = metrics.penetration_stats(np.where(depth > tol, depth, 0.0), threshold_m=0.0)
    return {k: v for k, v in stats.items() if k != "frames"}


def check_motion(motion: Motion, targets: PlayingTargets | None = None,
                 reference: Motion | None = None, config: CheckConfig | None = None,
                 thresholds: Thresholds | None = None, geom: CelloGeometry | None = None,
                 name: str = "motion") -> CheckReport:
    """Replay + kernels + metrics for one motion; the report says what failed and where."""
    with torch_threads(1), torch.no_grad():
        return _check_motion(motion, targets, reference, config, thresholds, geom, name)


def _check_motion(motion: Motion, targets: PlayingTargets | None = None,
                  reference: Motion | None = None, config: CheckConfig | None = None,
                  thresholds: Thresholds | None = None, geom: CelloGeometry | None = None,
                  name: str = "motion") -> CheckReport:
    from elgar_phys.scene.primitives import primitive_layout
    from elgar_phys.scene.queries import PAIR_CLASSES
    from elgar_phys.scene.replay import WARP_ONLY

    config = config or CheckConfig()
    thresholds = thresholds or Thresholds()
    geom = geom or default_cello()
    body = BodyModel.from_betas(motion.betas, dtype=torch.float64)
    pos = chunked_positions(motion, body, config.chunk_frames)
    ref_pos = None if reference is None else chunked_positions(reference,
                                                              chunk_frames=config.chunk_frames)
    summary, series = position_metrics(pos, targets, geom, config, ref_pos)
    played = series.get("bow_string", np.full(motion.num_frames, -1))
    played = np.where(played >= 0, played, series.get("target_string", played))
    # With the bow off the strings (a rest) the hand keeps or prepares a stop: the string
    # it stops is its own, not another.
    played = np.where(played >= 0, played, series["stop_string"])
    layout = primitive_layout(body)
    depths, mj, sole = _physics(motion, body, layout, played, geom, config)
    classes: dict[str, dict] = {}
    tol = config.penetration_tolerance_m
    for cls in PAIR_CLASSES:
        if cls == "body-chair":
            if mj is None:
                continue
            depth, worst = -mj.seat_distance, "pelvis/thighs"
        elif cls in depths:
            d = depths[cls]
            depth = d.depth
            worst = d.parts[int(d.part[int(np.argmax(depth))])]
        else:
            continue
        stats = _class_stats(depth, tol)
        stats["worst_part"] = worst
        stats["worst_frame"] = int(np.argmax(depth))
        if mj is not None and cls in WARP_ONLY:
            stats["mujoco"] = "warp only: " + WARP_ONLY[cls]
        elif mj is not None and cls in mj.depth and cls != "body-chair":
            stats["mujoco_max_mm"] = float(mj.depth[cls].max() * 1e3)
        classes[cls] = stats
        series[f"depth_mm/{cls}"] = np.maximum(depth, 0.0) * 1e3

    summary["foot_float_mm"] = metrics.foot_float(sole)
    summary["foot_skate_m_s"] = metrics.foot_skate(sole, motion.fps)

    events = {k: metrics.frame_runs(np.asarray(series.pop(k)))
              for k in ("pitch_error", "string_mismatch", "bow_off_string") if k in series}
    report = CheckReport(name, motion.num_frames, motion.fps, summary, classes, series, events)
    report.failures = verdict(report, thresholds)
    return report


def _physics(motion: Motion, body: BodyModel, layout: PrimitiveLayout,
             played: np.ndarray, geom: CelloGeometry, config: CheckConfig):
    """Mesh depths per pair class, MuJoCo replay (or None) and sole points, block by block."""
    from elgar_phys.scene.primitives import pose_primitives
    from elgar_phys.scene.queries import ClassDepth, penetration_by_class
    from elgar_phys.scene.replay import ReplayResult

    threads = config.resolved_threads()
    feet = layout.capsules(groups=("foot",))
    sole_drop = np.concatenate([layout.capsule_radius[feet]] * 2)
    depth_parts, replays, soles = [], [], []
    with ThreadPoolExecutor(1) as pool:
        for start, stop in frame_chunks(motion.num_frames, config.chunk_frames):
            sub = motion.slice(start, stop)
            # FK again (chunked_positions ran it for the metrics): holding the whole motion's
            # FK is what the blocks avoid, and it is a small part of a block's cost.
            _, fk = motion_positions(sub, body)
            mj_future: Future | None = None
            if config.with_mujoco and threads > 1:  # replay beside the mesh queries
                mj_future = pool.submit(_mujoco_replay, sub, body, geom, fk, played[start:stop])
            bow = None if sub.bow_dir is None else torch.as_tensor(sub.bow_dir)
            posed = pose_primitives(fk, layout, bow, geom.bow_stick_side)
            depth_parts.append(penetration_by_class(posed, layout, played[start:stop], geom,
                                                    threads=threads, device=config.device))
            sole = np.concatenate([posed.capsule_a[:, feet].numpy(),
                                   posed.capsule_b[:, feet].numpy()], axis=1)
            sole[..., 2] -= sole_drop
            soles.append(sole)
            if mj_future is not None:
                replays.append(mj_future.result())
            elif config.with_mujoco:
                replays.append(_mujoco_replay(sub, body, geom, fk, played[start:stop]))
            del fk, posed
    depths = {cls: ClassDepth.concatenate([d[cls] for d in depth_parts])
              for cls in depth_parts[0]}
    mj = ReplayResult.concatenate(replays) if replays else None
    return depths, mj, np.concatenate(soles)


def _mujoco_replay(motion: Motion, body: BodyModel, geom: CelloGeometry, fk,
                   played: np.ndarray | None = None):
    """Contacts and chair distance of every frame in the MuJoCo scene."""
    from elgar_phys.scene.pose import motion_qpos, scene_model
    from elgar_phys.scene.replay import replay

    with torch.no_grad():
        model = scene_model(motion.betas)
        return replay(model, motion_qpos(motion, model, body=body, cello=geom, fk=fk),
                      played_string=played)


# The figures that need the recording's pitch: without it they are not measured.
PITCH_FIGURES = ("fcd_mm", "bsd_mm", "implied_pitch_accuracy", "played_pitch_accuracy",
                 "string_agreement", "fingertip_contact_ratio", "bow_contact_ratio")


def pitch_unmeasured(summary: dict, num_frames: int) -> bool:
    """Whether the targets come from a recording with no playable pitch in it."""
    source = str(summary.get("pitch_source") or "")
    voiced = summary.get("voiced_frames") or 0
    return source.startswith("audio") and voiced < MIN_VOICED_SHARE * max(num_frames, 1)


def verdict(report: CheckReport, th: Thresholds) -> list[str]:
    """Human-readable reasons the report fails its thresholds (empty = pass). A check against
    a recording with no playable pitch fails: its pitch figures were never measured."""
    fails = []
    if pitch_unmeasured(report.summary, report.num_frames):
        fails.append(f"no pitch measured: {report.summary.get('voiced_frames') or 0} voiced "
                     "frames in the recording, so the pitch figures are not measured")
    for cls, s in report.classes.items():
        if s["max_mm"] > th.penetration_max_mm:
            runs = ", ".join(f"{a}-{b - 1}" for a, b in s["ranges"][:3])
            fails.append(f"{cls}: penetration {s['max_mm']:.1f} mm > {th.penetration_max_mm:g} "
                         f"mm ({s['worst_part']}, frames {runs})")
        elif s["frame_ratio"] > th.penetration_frame_ratio:
            fails.append(f"{cls}: penetrating in {100 * s['frame_ratio']:.1f} % of frames")
    sm = report.summary

    def low(key: str, limit: float, unit: str, fmt: str = ".1f") -> None:
        v = sm.get(key)
        if v is not None and np.isfinite(v) and v < limit:
            fails.append(f"{key} {v:{fmt}}{unit} < {limit:g}{unit}")

    def high(key: str, limit: float, unit: str) -> None:
        v = sm.get(key)
        if v is not None and np.isfinite(v) and v > limit:
            fails.append(f"{key} {v:.1f} {unit} > {limit:g} {unit}")

    high("fcd_mm", th.fcd_mm, "mm")
    high("bsd_mm", th.bsd_mm, "mm")
    high("foot_float_mm", th.foot_float_mm, "mm")
    low("implied_pitch_accuracy", th.implied_pitch_accuracy, "", ".3f")
    low("string_agreement", th.string_agreement, "", ".3f")
    for key, event in (("implied_pitch_accuracy", "pitch_error"),
                       ("string_agreement", "string_mismatch")):
        runs = report.events.get(event, [])
        for i, f in enumerate(fails):
            if f.startswith(key) and runs:
                fails[i] = f + " (frames " + ", ".join(f"{a}-{b - 1}" for a, b in runs[:3]) + (
                    ", …)" if len(runs) > 3 else ")")
    return fails


def asdict_config(config: CheckConfig) -> dict:
    return asdict(config)
