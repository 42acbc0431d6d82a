"""The IK performer: per-frame playing targets in, a physically placed whole-body motion out.

All frames are solved in one batch: 6D rotation deltas of the torso, head, arm and hand joints on
top of the seated rest pose, plus the bow direction, optimised with Adam against contact targets
(playing fingertip on the stop point, bow hair on the string at the sounding point), collision
terms (cello meshes through a linearised warp SDF, strings and torso analytically), smoothness
over time and closeness to the rest pose. Legs, pelvis and feet keep the rest pose.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from functools import lru_cache
from typing import NamedTuple

import numpy as np
import torch

from elgar_phys.geometry import skeleton
from elgar_phys.geometry.bow import BowGeometry, bow_plane_at, bow_segments
from elgar_phys.geometry.cello import CelloGeometry, default_cello
from elgar_phys.geometry.distance import point_segment_distance_torch
from elgar_phys.geometry.kinematics import BodyModel, FKResult
from elgar_phys.geometry.rotations import axis_angle_to_matrix, matrix_to_axis_angle
from elgar_phys.motion.file import Motion
from elgar_phys.physics import ik
from elgar_phys.scene.primitives import bow_rotation
from elgar_phys.synth.seated_pose import (
    SeatedPoseConfig,
    left_knuckles,
    neck_back_profile,
    seated_rest_pose,
)

JI = skeleton.JOINT_INDEX
MM = 1000.0  # distances enter the costs in mm
# Left-hand fingers by the violinist's numbering (1 index .. 4 pinky), as FINGERTIP_NAMES rows.
FINGER_NAMES = ("index", "middle", "ring", "pinky")
_LEFT_TIP = tuple(skeleton.FINGERTIP_NAMES.index(f"left_{f}_tip") for f in FINGER_NAMES)
_LEFT_THUMB_TIP = skeleton.FINGERTIP_NAMES.index("left_thumb_tip")
_LEFT_DIP = tuple(skeleton.finger_joint("left", f, 3) for f in FINGER_NAMES)
_LEFT_MCP = tuple(skeleton.finger_joint("left", f, 1) for f in FINGER_NAMES)
_LEFT_THUMB_JOINTS = (skeleton.finger_joint("left", "thumb", 2),
                      skeleton.finger_joint("left", "thumb", 3))

# Joints the performer moves; the rest keep the seated pose.
_TORSO = ("spine1", "spine2", "spine3", "neck", "head")
_ARMS = tuple(f"{s}_{j}" for s in ("left", "right") for j in ("collar", "shoulder", "elbow",
                                                             "wrist"))
PERFORMER_JOINTS: tuple[int, ...] = (
    tuple(JI[n] for n in _TORSO + _ARMS)
    + skeleton.LEFT_HAND_JOINTS + skeleton.RIGHT_HAND_JOINTS
)


# ---- targets ---------------------------------------------------------------------------------


@dataclass
class PerformerTargets:
    """What to play, frame by frame (T frames at the performer's frame rate)."""

    stop_string: np.ndarray  # (T,) int, -1 = open / no stop, 0 C .. 3 A
    stop_fraction: np.ndarray  # (T,) vibrating fraction f_open / f of the stopped string
    finger: np.ndarray  # (T,) int, 1 index .. 4 pinky, 0 = open string
    bow_string: np.ndarray  # (T,) int, -1 = bow off the string
    bow_position: np.ndarray  # (T,) contact point along the hair, 0 frog .. 1 tip
    sounding_point_m: np.ndarray  # (T,) contact distance from the bridge along the string

    def __post_init__(self) -> None:
        self.stop_string = np.asarray(self.stop_string, dtype=np.int64).reshape(-1)
        t = len(self.stop_string)
        for name, dtype in (("stop_fraction", np.float64), ("finger", np.int64),
                            ("bow_string", np.int64), ("bow_position", np.float64),
                            ("sounding_point_m", np.float64)):
            a = np.broadcast_to(np.asarray(getattr(self, name), dtype=dtype), (t,)).copy()
            setattr(self, name, a)
        if t == 0:
            raise ValueError("targets have no frames")
        for name in ("stop_string", "bow_string"):
            a = getattr(self, name)
            if np.any((a < -1) | (a > 3)):
                raise ValueError(f"{name} must be -1 or 0..3 (C, G, D, A)")
        if np.any((self.finger < 0) | (self.finger > 4)):
            raise ValueError("finger must be 0 (open) or 1..4 (index..pinky)")
        stopped = self.stopped
        if np.any((self.stop_fraction[stopped] <= 0) | (self.stop_fraction[stopped] > 1)):
            raise ValueError("stop_fraction must lie in (0, 1] on stopped frames")
        if np.any((self.bow_position < 0) | (self.bow_position > 1)):
            raise ValueError("bow_position must lie in [0, 1]")
        if not np.all(np.isfinite(self.sounding_point_m)):
            raise ValueError("sounding_point_m must be finite")

    @property
    def num_frames(self) -> int:
        return len(self.stop_string)

    @property
    def stopped(self) -> np.ndarray:
        """(T,) frames where a finger stops a string."""
        return (self.stop_string >= 0) & (self.finger >= 1)

    def sounding(self, geom: CelloGeometry) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(contact_string, contact_fraction, f0) of the bowed string, -1 / 1 / 0 when silent."""
        bowed = self.bow_string >= 0
        frac = np.where(self.stopped & (self.stop_string == self.bow_string),
                        self.stop_fraction, 1.0)
        f0 = np.where(bowed, geom.open_pitch_hz[np.maximum(self.bow_string, 0)] / frac, 0.0)
        return np.where(bowed, self.bow_string, -1), np.where(bowed, frac, 1.0), f0


class Note(NamedTuple):
    """One note of a hand-written passage: `semitones` above the open `string` (0 = open,
    `string` -1 = a rest with the bow lifted), stopped by `finger` (1 index .. 4 pinky)."""

    string: int
    semitones: int
    finger: int
    frames: int
    slur: bool = False  # continue the previous note's bow stroke


def passage_targets(notes: Sequence[Note], bow_range: tuple[float, float] = (0.2, 0.8),
                    bow_speed_m_s: float = 0.35, sounding_point_m: float = 0.05,
                    fps: float = 30.0, bow: BowGeometry | None = None,
                    start_position: float = 0.35) -> PerformerTargets:
    """Targets for a note list: strokes alternate down (toward the tip) and up; slurred notes
    share a stroke, whose length follows the bow speed, kept within `bow_range`; during a rest
    the lifted bow stays where it was."""
    length = (bow or BowGeometry()).length
    strokes: list[list[Note]] = []
    for n in notes:
        if n.slur and strokes and strokes[-1][-1].string >= 0 and n.string >= 0:
            strokes[-1].append(n)
        else:
            strokes.append([n])
    stop, frac, finger, bstring, pos = [], [], [], [], []
    p, down = start_position, True
    lo, hi = bow_range
    for stroke in strokes:
        frames = sum(n.frames for n in stroke)
        if stroke[0].string < 0:
            pos.extend([p] * frames)
            stop += [-1] * frames
            frac += [1.0] * frames
            finger += [0] * frames
            bstring += [-1] * frames
            continue
        travel = bow_speed_m_s * frames / fps / length
        end = min(p + travel, hi) if down else max(p - travel, lo)
        pos.extend(p + (end - p) * (np.arange(frames) + 0.5) / frames)
        for n in stroke:
            stopped = n.semitones > 0
            stop += [n.string if stopped else -1] * n.frames
            frac += [2.0 ** (-n.semitones / 12.0)] * n.frames
            finger += [n.finger if stopped else 0] * n.frames
            bstring += [n.string] * n.frames
        p, down = end, not down
    return PerformerTargets(np.array(stop), np.array(frac), np.array(finger), np.array(bstring),
                          np.clip(pos, 0.0, 1.0), np.full(len(stop), sounding_point_m))


# ---- configuration ---------------------------------------------------------------------------


@dataclass(frozen=True)
class PerformerWeights:
    """Cost weights; distances enter in mm, directions as 1 − cos or squared components."""

    stop: float = 20.0
    rest_finger: float = 2.0
    hover_finger: float = 1.0
    thumb: float = 0.3
    knuckles: float = 0.1
    knuckle_line: float = 30.0
    finger_steep: float = 200.0
    bow_contact: float = 20.0
    bow_dir: float = 2e4
    bow_clearance: float = 20.0
    bow_hold: float = 100.0
    palm: float = 30.0
    penetration: float = 50.0
    strings: float = 10.0
    hover_height: float = 50.0
    self_collision: float = 5.0
    velocity: float = 0.02
    acceleration: float = 0.2
    finger_smooth: float = 0.1  # scale of the smoothness weights on finger joints
    smooth_scale_mm: float = 5.0  # accelerations above this cost linearly, not quadratically
    bow_smooth: float = 300.0
    prior: float = 1.0  # scale of `joint_prior_cost`


@dataclass(frozen=True)
class PerformerConfig:
    """Solver settings and the geometry of a cellist's contacts (metres)."""

    fps: float = 30.0
    seated: SeatedPoseConfig = field(default_factory=SeatedPoseConfig)
    bow: BowGeometry = field(default_factory=BowGeometry)
    weights: PerformerWeights = field(default_factory=PerformerWeights)
    iterations: int = 300
    lr: float = 0.02
    lr_final: float = 0.001
    bow_lr_scale: float = 0.1
    sdf_refresh: int = 10
    # Coarse-to-fine: first solve every `coarse_stride`-th frame (`coarse_iterations`, None: as
    # many as `iterations`), then start every frame from that solution interpolated in time.
    # From the rest pose, far reaches (the A string, the frog and tip) need ~150 Adam steps
    # to arrive; the coarse pass buys them for a fraction of a full step's cost. 1: off.
    coarse_stride: int = 4
    coarse_iterations: int | None = None
    # Then low-pass every clip's solution in time (Gaussian, sigma in frames) and polish it with
    # a short low-rate solve: Adam's per-frame steps leave frame-to-frame noise (6-15 Hz) that
    # real players do not have, and a small step puts the contacts back without restoring it.
    smooth_sigma_frames: float = 1.0
    polish_iterations: int = 60
    polish_lr: float = 0.002
    sdf_max_dist: float = 0.06
    # The playing tip sits this far above the string's surface, on the side the fingers and
    # the bow come from (-axis_front: the fingerboard lies at +axis_front), as do lower
    # fingers left down behind it.
    fingertip_pad_m: float = 0.0005
    rest_lower_fingers: bool = True
    # Higher fingers above the string. The check counts a tip within 8 mm as touching, and a
    # model trained on 13-mm hovers let a bridge-side finger sink under that in a third of its
    # stopped frames, which made 82-85 % of its implied-pitch misses (a semitone sharp).
    hover_m: float = 0.020
    hover_slack_m: float = 0.0035  # ... never closer than hover_m minus this
    thumb_pad_m: float = 0.004  # thumb tip behind the neck's back
    thumb_behind_m: float = 0.012  # thumb tip and joints at least this far behind the strings
    finger_steep_deg: float = 50.0  # playing distal phalanx within this of the string normal
    # The hair line touches the string (hair centre a string radius off its axis) and clears
    # the neighbours by at least `bow_clearance_m`; outer strings tilt until `outer_clearance_m`.
    bow_clearance_m: float = 0.0035
    outer_clearance_m: float = 0.0045
    bow_lift_m: float = 0.03  # bow off the string: this far above it
    # Right palm over the stick faces the strings, turned toward the tailpiece by this much
    # (as a share of the string-plane normal), as a cellist's pronated bow hand does.
    palm_tail_tilt: float = 0.6
    collision_margin_m: float = 0.001
    pad_sink_m: float = 0.0015  # pressing fingertip pads may reach this far into the board
    # Arms, torso and head keep a wider berth: reaching pulls them against the instrument.
    thick_margin_m: float = 0.004
    pair_band_m: float = 0.03  # clearance below which a point-segment pair is costed
    dtype: torch.dtype = torch.float32
    device: str = "cpu"
    # Cello distances: "grid" (cached grid SDF, trilinear in torch on the solve's device) or
    # "warp" (exact mesh queries, linearised between refreshes; CPU). "auto" is the grid on
    # every device: both play the references equally well, but into different poses of the
    # redundant joints, and a model fits the one it was trained on (the shipped ones, built on
    # GPUs, the grid): stage 4's diffusion loss on the same five held-out pieces is 0.055 on
    # grid-built motions and 0.167 on warp-built ones (experiments/set_loss.py).
    sdf: str = "auto"
    progress: bool = False

    @property
    def hover_min_m(self) -> float:
        return self.hover_m - self.hover_slack_m


# ---- geometry of the targets -----------------------------------------------------------------


def hand_place(stop_fraction: np.ndarray, finger: np.ndarray) -> np.ndarray:
    """Where a closed hand frame stands (a semitone per finger): the index finger's semitone
    above the open string, `finger - 1` semitones below the stopped note."""
    return -12.0 * np.log2(stop_fraction) - (np.asarray(finger) - 1)


def _fill(values: np.ndarray, valid: np.ndarray, default: float) -> np.ndarray:
    """Hold the last valid value forward, fill the start with the first one (or `default`)."""
    out = np.asarray(values, dtype=np.float64).copy()
    idx = np.where(valid, np.arange(len(out)), -1)
    idx = np.maximum.accumulate(idx)
    first = int(np.argmax(valid)) if valid.any() else -1
    out = np.where(idx >= 0, out[np.maximum(idx, 0)], out[first] if first >= 0 else default)
    return out


@dataclass
class _Targets:
    """Per-frame targets as tensors (T frames)."""

    left_tips: torch.Tensor  # (T, 4, 3) index, middle, ring, pinky
    tip_weight: torch.Tensor  # (T, 4)
    hovering: torch.Tensor  # (T, 4) bool: must keep off every string
    playing: torch.Tensor  # (T, 4) bool
    thumb: torch.Tensor  # (T, 3)
    knuckles: torch.Tensor  # (T, 3) centre of the MCP joints, beyond the A string
    may_touch: torch.Tensor  # (T, 5, 4) bool: left finger (index..pinky, thumb) on string
    front: torch.Tensor  # (3,) string-plane normal toward the body
    contact: torch.Tensor  # (T, 3)
    bow_dir: torch.Tensor  # (T, 3)
    bow_normal: torch.Tensor  # (T, 3)
    palm: torch.Tensor  # (T, 3) right palm normal: toward the strings and the tailpiece
    bowed: torch.Tensor  # (T,) bool
    bow_position: torch.Tensor  # (T,)
    string_dir: torch.Tensor  # (T, 3) of the bowed string
    neighbour: torch.Tensor  # (T, 4) bool: strings the hair must clear


def _left_hand_targets(t: PerformerTargets, geom: CelloGeometry, cfg: PerformerConfig
                       ) -> dict[str, np.ndarray]:
    """Fingertip, thumb and knuckle targets of a closed hand frame (a semitone per finger).

    The hand stands where the stopped note puts it (index finger `finger - 1` semitones below
    the note) and keeps that place through open strings. The playing tip sits on top of its
    string at the stop point, lower fingers rest on the same string behind it (as cellists
    leave them down; the pitch is set by the stop nearest the bridge), higher ones hover.
    """
    T = t.num_frames
    stopped = t.stopped
    base = _fill(hand_place(np.where(stopped, t.stop_fraction, 1.0), t.finger), stopped,
                 cfg.seated.index_semitones)
    bowed = t.bow_string[t.bow_string >= 0]
    default_string = float(bowed[0]) if bowed.size else float(cfg.seated.hand_string)
    string = _fill(t.stop_string, stopped, default_string).astype(np.int64)
    front, w = geom.axis_front, cfg.weights
    tips, weight = np.zeros((T, 4, 3)), np.zeros((T, 4))
    playing, hovering = np.zeros((T, 4), dtype=bool), np.zeros((T, 4), dtype=bool)
    exact = geom.stop_point(np.maximum(t.stop_string, 0), t.stop_fraction)
    exact -= (geom.string_radius[np.maximum(t.stop_string, 0)] + cfg.fingertip_pad_m)[:, None] \
        * front
    for k in range(4):
        on = geom.stop_point(string, 2.0 ** (-(base + k) / 12.0))
        play = stopped & (t.finger == k + 1)
        rest = stopped & (t.finger > k + 1) & cfg.rest_lower_fingers
        lift = np.where(play | rest, cfg.fingertip_pad_m, cfg.hover_m)
        tips[:, k] = np.where(play[:, None], exact,
                              on - (geom.string_radius[string] + lift)[:, None] * front)
        weight[:, k] = np.where(play, w.stop, np.where(rest, w.rest_finger, w.hover_finger))
        playing[:, k], hovering[:, k] = play, ~(play | rest)
    may_touch = np.zeros((T, 5, 4), dtype=bool)  # (finger index..pinky, thumb) x string
    frames, fingers = np.nonzero(~hovering & stopped[:, None])
    may_touch[frames, fingers, t.stop_string[frames]] = True
    fr, pts = neck_back_profile(geom)
    thumb_frac = np.clip(2.0 ** (-(base + 1.0) / 12.0), fr[0], fr[-1])
    thumb = np.stack([np.interp(thumb_frac, fr, pts[:, i]) for i in range(3)], -1)
    sc = cfg.seated
    return dict(left_tips=tips, tip_weight=weight, hovering=hovering, playing=playing,
                thumb=thumb + cfg.thumb_pad_m * front, may_touch=may_touch,
                knuckles=left_knuckles(geom, string, base, sc.knuckle_side_m,
                                       sc.knuckle_lift_m))


def _bow_targets(t: PerformerTargets, geom: CelloGeometry, cfg: PerformerConfig
                 ) -> dict[str, np.ndarray]:
    """Contact point, direction and neighbours of the hair per frame (`bow_plane`); a lifted
    bow keeps the plane of the string it last (or next) played, `bow_lift_m` above it."""
    T = t.num_frames
    bowed = t.bow_string >= 0
    string = _fill(t.bow_string, bowed, float(cfg.seated.hand_string)).astype(np.int64)
    contact, direction, normal = np.zeros((T, 3)), np.zeros((T, 3)), np.zeros((T, 3))
    for i in range(T):
        c, d, n = bow_plane_at(geom, int(string[i]), float(t.sounding_point_m[i]),
                               cfg.outer_clearance_m)
        contact[i] = c if bowed[i] else c + cfg.bow_lift_m * n
        direction[i], normal[i] = d, n
    palm = -normal - cfg.palm_tail_tilt * geom.axis_up
    neighbour = np.ones((T, 4), dtype=bool)
    neighbour[np.arange(T), string] = False
    return dict(contact=contact, bow_dir=direction, bow_normal=normal,
                palm=palm / np.linalg.norm(palm, axis=-1, keepdims=True), bowed=bowed,
                bow_position=t.bow_position, string_dir=geom.string_direction[string],
                neighbour=neighbour & bowed[:, None])


def _frame_targets(clips: Sequence[PerformerTargets], geom: CelloGeometry, cfg: PerformerConfig
                   ) -> _Targets:
    """Targets of every clip, concatenated along time (each clip planned on its own)."""
    per_clip = [{**_left_hand_targets(t, geom, cfg), **_bow_targets(t, geom, cfg)}
                for t in clips]
    arrays = {k: np.concatenate([c[k] for c in per_clip]) for k in per_clip[0]}
    arrays["front"] = geom.axis_front

    def tensor(a: np.ndarray) -> torch.Tensor:
        a = np.array(a)  # a writable copy
        if a.dtype == bool:
            return torch.as_tensor(a, device=cfg.device)
        return torch.as_tensor(a, dtype=cfg.dtype, device=cfg.device)

    return _Targets(**{k: tensor(v) for k, v in arrays.items()})


# ---- the objective ---------------------------------------------------------------------------


class _NearPairs:
    """Point-segment clearances costed only for pairs near contact at the last refresh.

    Almost all body-point/segment pairs are far apart; measuring and differentiating every one
    of them at every step would dominate the solve. Each refresh re-selects the pairs whose
    clearance is below `band` (the points move far less than that between refreshes).
    """

    def __init__(self, band: float):
        self.band = band
        self.index: dict[str, tuple[torch.Tensor, ...]] = {}

    def __call__(self, key: str, p: torch.Tensor, a: torch.Tensor, b: torch.Tensor,
                 offset: torch.Tensor, refresh: bool, mask: torch.Tensor | None = None
                 ) -> torch.Tensor:
        """Clearances (K,) of points p (T, P, 3) to segments a→b ((S, 3) or (T, S, 3)), minus
        `offset` (broadcast to (T, P, S)), for the selected pairs where `mask` holds."""
        T, n = p.shape[:2]
        S = a.shape[-2]
        if refresh or key not in self.index:
            with torch.no_grad():
                aa, bb = (a[:, None], b[:, None]) if a.dim() == 3 else (a, b)
                gap = point_segment_distance_torch(p[:, :, None], aa, bb) - offset
                near = gap < self.band
                if mask is not None:
                    near &= mask
                self.index[key] = near.expand(T, n, S).nonzero(as_tuple=True)
        t, i, k = self.index[key]
        sa, sb = (a[t, k], b[t, k]) if a.dim() == 3 else (a[k], b[k])
        off = offset.expand(T, n, S)[t, i, k]
        return point_segment_distance_torch(p[t, i], sa, sb) - off


def _cos_cost(v: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    v = v / v.norm(dim=-1, keepdim=True).clamp_min(1e-9)
    target = target / target.norm(dim=-1, keepdim=True).clamp_min(1e-9)
    return 1.0 - (v * target).sum(-1)


class _GridDistance:
    """The grid SDF with the interface of `LinearizedSDF` (`refresh` is moot: every query is
    exact on the grid), saturating at `max_dist` as the linearised one does."""

    def __init__(self, grid, max_dist: float):
        self.grid, self.max_dist = grid, max_dist

    def __call__(self, points: torch.Tensor, refresh: bool = False) -> torch.Tensor:
        return self.grid(points).clamp_max(self.max_dist)


def resolve_sdf(cfg: PerformerConfig) -> str:
    """The SDF kind `cfg.sdf` stands for here ("warp" or "grid")."""
    if cfg.sdf not in ("auto", "warp", "grid"):
        raise ValueError(f"sdf must be 'auto', 'warp' or 'grid', not {cfg.sdf!r}")
    return "grid" if cfg.sdf == "auto" else cfg.sdf


def _cello_distance(geom: CelloGeometry, cfg: PerformerConfig, max_dist: float):
    if resolve_sdf(cfg) == "warp":
        return ik.LinearizedSDF.cello(geom, max_dist)
    return _GridDistance(_grid(cfg.device, cfg.dtype), max_dist)


_GRIDS: dict[tuple[str, torch.dtype], object] = {}


def _grid(device: str, dtype: torch.dtype):
    """The cached grid SDF, loaded once per device and dtype."""
    from elgar_phys.physics.grid_sdf import GridSDF

    key = (str(torch.device(device)), dtype)
    if key not in _GRIDS:
        _GRIDS[key] = GridSDF.cached(device=device, dtype=dtype)
    return _GRIDS[key]


def _is_finger(name: str, side: str) -> bool:
    return name.startswith(side + "_") and any(f in name for f in skeleton.FINGERS)


class _Objective:
    """The performer's cost terms over all frames, on FK output and the bow direction."""

    def __init__(self, model: BodyModel, geom: CelloGeometry, cfg: PerformerConfig,
                 targets: _Targets, rest_fk: FKResult):
        self.model, self.geom, self.cfg, self.tg = model, geom, cfg, targets
        dtype, dev = cfg.dtype, torch.device(cfg.device)
        J = model.joints_rest_np
        # The moving parts' samples (legs and pelvis keep the rest pose).
        self.samples = ik.BodySamples.of(
            J, lambda n, g: g in ("hand", "arm", "torso", "head") and n != "pelvis")
        mask = self.samples.mask
        self.rad = torch.as_tensor(self.samples.radius, dtype=dtype, device=dev)
        self.is_left_finger = torch.as_tensor(mask(lambda n: _is_finger(n, "left")), device=dev)
        finger_of = {f: i for i, f in enumerate(FINGER_NAMES + ("thumb",))}
        self.finger_index = torch.as_tensor([
            next((finger_of[f] for f in finger_of if n.startswith(f"left_{f}")), 0)
            for n in self.samples.label], device=dev)
        self.is_left_distal = torch.as_tensor(mask(
            lambda n: n in {f"left_{f}3" for f in FINGER_NAMES}), device=dev)
        self.is_right_hand = torch.as_tensor(mask(
            lambda n: n == "right_palm" or _is_finger(n, "right")), device=dev)
        # Forearms and hands, for self-collision with the torso.
        self.is_arm = torch.as_tensor(mask(
            lambda n: n.startswith(("left_", "right_")) and not n.endswith(("collar",
                                                                            "shoulder"))),
            device=dev)
        # Torso capsules for self-collision (fixed to spine joints, posed each step).
        caps, _ = skeleton.collision_shapes(J)
        self.torso_caps = [c for c in caps if c.name in ("spine1", "spine2", "spine3", "chest")]
        self.leg_caps = [c for c in caps if c.group in ("leg", "foot")]
        # Bow hair and stick sample points in the bow frame.
        segs = {s.name: s for s in bow_segments(cfg.bow)}
        u = torch.linspace(0.0, 1.0, 24, dtype=dtype, device=dev)
        pts, rads = [], []
        for name in ("hair", "stick"):
            s = segs[name]
            a = torch.as_tensor(s.start, dtype=dtype, device=dev)
            b = torch.as_tensor(s.end, dtype=dtype, device=dev)
            pts.append(a + u[:, None] * (b - a))
            rads.append(torch.full((len(u),), s.radius, dtype=dtype, device=dev))
        self.bow_local = torch.cat(pts)
        self.bow_rad = torch.cat(rads)
        # Thin parts (fingers, bow) query a short range, thick ones (arms, torso) a long one:
        # the range must exceed a point's radius for its penetration to be seen.
        self.thin = torch.as_tensor(self.samples.radius <= 0.02, device=dev)
        # The selections as indices (index_select's backward is cheap, a mask's is not).
        self.thin_idx, self.thick_idx = (torch.nonzero(m)[:, 0] for m in (self.thin, ~self.thin))
        self.left_finger_idx, self.right_hand_idx, self.arm_idx = (
            torch.nonzero(m)[:, 0] for m in (self.is_left_finger, self.is_right_hand, self.is_arm))
        self.sdf_thin = _cello_distance(geom, cfg, cfg.sdf_max_dist)
        self.sdf_thick = _cello_distance(geom, cfg, float(self.samples.radius.max()) + 0.05)
        self.sdf_bow = _cello_distance(geom, cfg, cfg.sdf_max_dist)
        self.pairs = _NearPairs(cfg.pair_band_m)
        like = dict(dtype=dtype, device=dev)
        self.nut = torch.as_tensor(np.array(geom.nut), **like)
        self.bridge = torch.as_tensor(np.array(geom.bridge), **like)
        self.string_r = torch.as_tensor(np.array(geom.string_radius), **like)
        self.axis_up = torch.as_tensor(np.array(geom.axis_up), **like)
        self.stick_side = np.array(geom.bow_stick_side)
        self.string_origin = torch.as_tensor(np.array(geom.string_origin), **like)
        leg_a, leg_b = self._segments(rest_fk, self.leg_caps)
        self.leg_a, self.leg_b = leg_a[0], leg_b[0]
        self.leg_r = torch.as_tensor([c.radius for c in self.leg_caps], **like)
        self.torso_r = torch.as_tensor([c.radius for c in self.torso_caps], **like)

    @staticmethod
    def _segments(fk: FKResult, caps: list[skeleton.Capsule]) -> tuple[torch.Tensor, ...]:
        like = dict(dtype=fk.joints.dtype, device=fk.joints.device)
        j = torch.as_tensor([c.body for c in caps], device=fk.joints.device)
        a = torch.as_tensor(np.array([c.start for c in caps]), **like)
        b = torch.as_tensor(np.array([c.end for c in caps]), **like)
        R, P = fk.rotations[..., j, :, :], fk.joints[..., j, :]
        return (P + torch.einsum("...nab,nb->...na", R, a),
                P + torch.einsum("...nab,nb->...na", R, b))

    def bow_points(self, fk: FKResult, bow_dir: torch.Tensor) -> torch.Tensor:
        """(T, N, 3) hair and stick samples in the world, in the bow frame the scene and the
        check pose (`bow_rotation`: the stick off the strings, tilted toward the fingerboard)."""
        R = bow_rotation(bow_dir, self.stick_side)
        return fk.frog[:, None] + torch.einsum("tab,nb->tna", R, self.bow_local)

    def __call__(self, fk: FKResult, bow_dir: torch.Tensor, refresh: bool
                 ) -> dict[str, torch.Tensor]:
        """Cost terms of one step; `refresh` re-queries the SDFs and the near pairs."""
        pts = self.samples.world(fk)
        ta, tb = self._segments(fk, self.torso_caps)
        return {**self._left_hand(fk), **self._contacts(pts, ta, tb, refresh),
                **self._bow(fk, bow_dir, ta, tb, refresh)}

    def _left_hand(self, fk: FKResult) -> dict[str, torch.Tensor]:
        """Fingertips on / above their strings, knuckles beside them, thumb behind the neck."""
        cfg, w, tg = self.cfg, self.cfg.weights, self.tg
        P, tips = fk.joints, fk.fingertips
        terms = {"left_tips": (tg.tip_weight * (((tips[:, _LEFT_TIP] - tg.left_tips) * MM) ** 2
                                                ).sum(-1)).sum()}
        thumb = tips[:, _LEFT_THUMB_TIP]
        # The thumb stays behind the string plane: it may not wrap onto the fingerboard.
        behind = torch.cat([thumb[:, None], P[:, _LEFT_THUMB_JOINTS]], 1)
        depth = ((behind - self.string_origin) * tg.front).sum(-1) - cfg.thumb_behind_m
        terms["thumb"] = (w.thumb * (((thumb - tg.thumb) * MM) ** 2).sum()
                          + w.penetration * ik.hinge_mm(depth).sum())
        mcp = P[:, _LEFT_MCP]
        terms["knuckles"] = (w.knuckles * (((mcp.mean(1) - tg.knuckles) * MM) ** 2).sum()
                             + w.knuckle_line * _cos_cost(mcp[:, 0] - mcp[:, 3],
                                                          self.axis_up).sum())
        distal = tips[:, _LEFT_TIP] - P[:, _LEFT_DIP]
        cos = (distal / distal.norm(dim=-1, keepdim=True) * tg.front).sum(-1)
        steep = torch.relu(np.cos(np.radians(cfg.finger_steep_deg)) - cos) ** 2
        terms["finger_steep"] = w.finger_steep * (steep * tg.playing).sum()
        d_tip = point_segment_distance_torch(tips[:, _LEFT_TIP, None], self.nut, self.bridge)
        terms["hover"] = w.hover_height * (ik.hinge_mm(d_tip - cfg.hover_min_m)
                                           * tg.hovering[..., None]).sum()
        return terms

    def _contacts(self, pts: torch.Tensor, ta: torch.Tensor, tb: torch.Tensor, refresh: bool
                  ) -> dict[str, torch.Tensor]:
        """Body samples against the cello (SDF), the strings and the torso."""
        cfg, w, tg = self.cfg, self.cfg.weights, self.tg
        # Fingertips pressing a string push it down onto the fingerboard: their pads may touch
        # it (a rigid capsule sinks `pad_sink_m` where a real pad flattens).
        down = torch.cat([~tg.hovering, torch.zeros_like(tg.hovering[:, :1])], 1)  # + thumb
        pressing = down[:, self.finger_index] & self.is_left_distal
        margin = torch.where(pressing, -cfg.pad_sink_m, torch.where(
            self.thin, cfg.collision_margin_m, cfg.thick_margin_m))
        pen = pts.new_zeros(())
        for sdf, sel in ((self.sdf_thin, self.thin_idx), (self.sdf_thick, self.thick_idx)):
            dist = sdf(pts.index_select(1, sel), refresh)
            pen = pen + ik.hinge_mm(dist - self.rad[sel] - margin[:, sel]).sum()
        m = cfg.collision_margin_m
        sel = self.left_finger_idx
        allowed = tg.may_touch[:, self.finger_index[sel]]
        left = self.pairs("left_strings", pts.index_select(1, sel), self.nut, self.bridge,
                          self.rad[sel, None] + self.string_r + m, refresh, ~allowed)
        sel = self.right_hand_idx
        right = self.pairs("right_strings", pts.index_select(1, sel), self.nut, self.bridge,
                           self.rad[sel, None] + self.string_r + m, refresh)
        arm = self.pairs("self", pts.index_select(1, self.arm_idx), ta, tb,
                         self.rad[self.arm_idx, None] + self.torso_r, refresh)
        return {"penetration": w.penetration * pen,
                "strings": w.strings * (ik.hinge_mm(left).sum() + ik.hinge_mm(right).sum()),
                "self": w.self_collision * ik.hinge_mm(arm).sum()}

    def _bow(self, fk: FKResult, bow_dir: torch.Tensor, ta: torch.Tensor, tb: torch.Tensor,
             refresh: bool) -> dict[str, torch.Tensor]:
        """Hair on the string at the sounding point, across it, clear of the neighbours and of
        cello and body; the right hand holding it."""
        cfg, w, tg = self.cfg, self.cfg.weights, self.tg
        b = bow_dir / bow_dir.norm(dim=-1, keepdim=True)
        hair = fk.frog + (tg.bow_position * cfg.bow.length)[:, None] * b
        on = torch.where(tg.bowed, 1.0, 0.2)
        terms = {
            "bow_contact": w.bow_contact * (on * (((hair - tg.contact) * MM) ** 2).sum(-1)).sum(),
            "bow_dir": w.bow_dir * (((b - tg.bow_dir) ** 2).sum(-1)
                                    + (b * tg.string_dir).sum(-1) ** 2).sum(),
        }
        # Neighbours lie on the body side of the hair line: signed line-line distance.
        m = torch.cross(b[:, None].expand(-1, 4, -1),
                        (self.nut - self.bridge).expand(b.shape[0], -1, -1), dim=-1)
        m = m / m.norm(dim=-1, keepdim=True)
        m = m * torch.sign((m * tg.front).sum(-1, keepdim=True))
        clear = ((self.bridge - hair[:, None]) * m).sum(-1) - self.string_r - cfg.bow_clearance_m
        terms["bow_clearance"] = w.bow_clearance * (ik.hinge_mm(clear) * tg.neighbour).sum()
        bp = self.bow_points(fk, bow_dir)
        terms["bow_cello"] = w.penetration * ik.hinge_mm(
            self.sdf_bow(bp, refresh) - self.bow_rad - cfg.collision_margin_m).sum()
        legs = self.pairs("bow_legs", bp, self.leg_a, self.leg_b,
                          self.bow_rad[:, None] + self.leg_r, refresh)
        torso = self.pairs("bow_torso", bp, ta, tb, self.bow_rad[:, None] + self.torso_r,
                           refresh)
        terms["bow_body"] = w.penetration * (ik.hinge_mm(legs).sum() + ik.hinge_mm(torso).sum())
        P, R = fk.joints, fk.rotations
        across = P[:, JI["right_index1"]] - P[:, JI["right_pinky1"]]
        # The hand follows the bow, not the other way round.
        terms["bow_hold"] = w.bow_hold * _cos_cost(across, b.detach()).sum()
        palm = -R[:, JI["right_wrist"], :, 1]  # canonical -Y: the palm
        terms["palm"] = w.palm * _cos_cost(palm, tg.palm).sum()
        return terms


@lru_cache(maxsize=4)
def _joint_groups(device: torch.device) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(arm and body joints, finger joints, the joints the performer turns) as indices."""
    hand = sorted(skeleton.LEFT_HAND_JOINTS + skeleton.RIGHT_HAND_JOINTS)
    arm = [j for j in range(skeleton.NUM_JOINTS) if j not in set(hand)]
    return tuple(torch.as_tensor(list(j), device=device) for j in (arm, hand, PERFORMER_JOINTS))


def _smoothness(fk: FKResult, local: torch.Tensor, bow_dir: torch.Tensor,
                w: PerformerWeights, cont: ik.Continuity) -> torch.Tensor:
    """Joint, fingertip and bow motion over time; fingers may move faster than the arm."""
    arm, hand, moved = _joint_groups(local.device)
    P = fk.joints * MM
    sc = w.smooth_scale_mm
    cost = ik.smooth(P.index_select(1, arm), w.velocity, w.acceleration, sc, cont)
    cost = cost + w.finger_smooth * ik.smooth(P.index_select(1, hand), w.velocity,
                                            w.acceleration, sc, cont)
    cost = cost + w.finger_smooth * ik.smooth(fk.fingertips * MM, w.velocity, w.acceleration, sc,
                                            cont)
    rot = local.index_select(1, moved) * 100.0  # mm of travel 10 cm from the joint
    cost = cost + ik.smooth(rot, w.velocity, w.acceleration, sc, cont)
    b = bow_dir / bow_dir.norm(dim=-1, keepdim=True)
    return cost + ik.smooth(b, w.bow_smooth * 0.1, w.bow_smooth, 0.05, cont)


@dataclass
class PerformResult:
    """The motion and how the solve went."""

    motion: Motion
    seconds: float
    terms: dict[str, float]


def perform_detailed(targets: PerformerTargets, config: PerformerConfig | None = None,
                     trace: list[dict[str, float]] | None = None) -> PerformResult:
    """`perform`, plus the solve time and the final cost terms (`trace`: every 25 steps)."""
    motions, seconds, terms = _solve_batch([targets], config or PerformerConfig(), trace)
    return PerformResult(motions[0], seconds, terms)


def perform_batch(clips: Sequence[PerformerTargets], config: PerformerConfig | None = None
                  ) -> list[Motion]:
    """Solve many clips in one batch: their frames are concatenated along time, with no
    smoothness across clip boundaries, so each clip's motion is what `perform` gives it alone
    (up to float rounding). One `Motion` per clip, in order."""
    if not clips:
        return []
    return _solve_batch(list(clips), config or PerformerConfig(), None)[0]


def _solve_batch(clips: list[PerformerTargets], cfg: PerformerConfig,
                 trace: list[dict[str, float]] | None
                 ) -> tuple[list[Motion], float, dict[str, float]]:
    with ik.flush_subnormals():
        return _perform(clips, cfg, trace)


def _subsample(t: PerformerTargets, stride: int) -> PerformerTargets:
    """Every `stride`-th frame of `t` and its last one."""
    idx = _coarse_frames(t.num_frames, stride)
    return PerformerTargets(t.stop_string[idx], t.stop_fraction[idx], t.finger[idx],
                          t.bow_string[idx], t.bow_position[idx], t.sounding_point_m[idx])


def _coarse_frames(n: int, stride: int) -> np.ndarray:
    return np.unique(np.append(np.arange(0, n, stride), n - 1))


def _lowpass(x: torch.Tensor, lengths: Sequence[int], sigma: float) -> torch.Tensor:
    """Gaussian filter along time within each clip of `lengths` frames (edges held), any
    trailing shape."""
    radius = max(1, int(math.ceil(3 * sigma)))
    k = torch.arange(-radius, radius + 1, dtype=x.dtype, device=x.device)
    k = torch.exp(-0.5 * (k / sigma) ** 2)
    k = (k / k.sum()).reshape(1, 1, -1)
    out, t0 = [], 0
    for n in lengths:
        c = x[t0:t0 + n].reshape(n, -1).T[:, None]  # (C, 1, n)
        c = torch.nn.functional.pad(c, (radius, radius), mode="replicate")
        out.append(torch.nn.functional.conv1d(c, k)[:, 0].T.reshape(x[t0:t0 + n].shape))
        t0 += n
    return torch.cat(out)


def _bridge_rests(x: torch.Tensor, clips: Sequence[PerformerTargets], stride: int
                  ) -> torch.Tensor:
    """Per clip, the coarse solution `x` with its lifted-bow frames replaced by a linear blend
    of the nearest bowed frames before and after (held at the clip's ends).

    A lifted bow is only weakly held to its target (`bow_contact` × 0.2), so from the rest pose,
    where the bow lies across the left thigh, those frames stall in the body; the bowed frames
    around a rest are a pose a few centimetres from where the lifted bow belongs."""
    out, c0 = [], 0
    for t in clips:
        idx = _coarse_frames(t.num_frames, stride)
        xc = x[c0:c0 + len(idx)]
        c0 += len(idx)
        is_bowed = t.bow_string[idx] >= 0
        bowed = np.flatnonzero(is_bowed)
        if bowed.size == 0:
            out.append(xc)
            continue
        f = np.arange(len(idx))
        hi = np.clip(np.searchsorted(bowed, f), 0, bowed.size - 1)
        a, b = bowed[np.maximum(hi - 1, 0)], bowed[hi]
        # Before the first bowed frame a == b (held); past the last, w > 1 is clipped (held).
        w = np.clip((f - a) / np.maximum(b - a, 1), 0.0, 1.0)
        wt = torch.as_tensor(w, dtype=x.dtype, device=x.device).reshape(
            -1, *([1] * (x.dim() - 1)))
        keep = torch.as_tensor(is_bowed, device=x.device).reshape(wt.shape)
        out.append(torch.where(keep, xc, xc[a] + wt * (xc[b] - xc[a])))
    return torch.cat(out)


def _upsample(x: torch.Tensor, clips: Sequence[PerformerTargets], stride: int) -> torch.Tensor:
    """Per clip, from its coarse frames to all of its frames: linear in time between coarse
    neighbours that bow the same string as the frame, else the neighbour that does (so that a
    string crossing stays sharp), else the nearer one."""
    out, c0 = [], 0
    for t in clips:
        n = t.num_frames
        idx = _coarse_frames(n, stride)
        xc = x[c0:c0 + len(idx)]
        c0 += len(idx)
        f = np.arange(n)
        hi = np.clip(np.searchsorted(idx, f), 0, len(idx) - 1)
        lo = np.where(idx[hi] == f, hi, np.maximum(hi - 1, 0))
        span = np.maximum(idx[hi] - idx[lo], 1)
        w = np.clip((f - idx[lo]) / span, 0.0, 1.0)
        s = t.bow_string
        lo_same, hi_same = s[idx[lo]] == s, s[idx[hi]] == s
        w = np.where(lo_same & ~hi_same, 0.0, np.where(hi_same & ~lo_same, 1.0, w))
        w = np.where(~lo_same & ~hi_same, np.round(w), w)
        wt = torch.as_tensor(w, dtype=x.dtype, device=x.device).reshape(
            -1, *([1] * (x.dim() - 1)))
        out.append(xc[lo] + wt * (xc[hi] - xc[lo]))
    return torch.cat(out)


def _perform(clips: list[PerformerTargets], cfg: PerformerConfig,
             trace: list[dict[str, float]] | None
             ) -> tuple[list[Motion], float, dict[str, float]]:
    start = time.perf_counter()
    lengths = [t.num_frames for t in clips]
    init = None
    stride = max(1, int(cfg.coarse_stride))
    if stride > 1 and min(lengths) > 2 * stride:
        w = cfg.weights
        # Frames `stride` apart move `stride` times as far: scale the smoothness to match.
        coarse_cfg = replace(
            cfg, coarse_stride=1, iterations=cfg.coarse_iterations or cfg.iterations,
            weights=replace(w, velocity=w.velocity / stride**2,
                            acceleration=w.acceleration / stride**4,
                            bow_smooth=w.bow_smooth / stride**4))
        delta_c, _, bow_c, _ = _optimise([_subsample(t, stride) for t in clips], coarse_cfg,
                                      None, None)
        delta_c, bow_c = (_bridge_rests(v, clips, stride) for v in (delta_c, bow_c))
        init = (_upsample(delta_c, clips, stride), _upsample(bow_c, clips, stride))
    delta, local, bow_dir, terms = _optimise(clips, cfg, init, trace)
    if cfg.smooth_sigma_frames > 0 and cfg.polish_iterations > 0:
        # Across string crossings too: an arm that jumps between string planes within one
        # frame is most of the noise, and the polish brings the bow back onto its string.
        init = (_lowpass(delta, lengths, cfg.smooth_sigma_frames),
                _lowpass(bow_dir, lengths, cfg.smooth_sigma_frames))
        polish_cfg = replace(cfg, iterations=cfg.polish_iterations, lr=cfg.polish_lr,
                             lr_final=cfg.polish_lr * 0.1)
        _, local, bow_dir, terms = _optimise(clips, polish_cfg, init, None)
    geom = default_cello()
    body = cfg.seated.body
    rest = seated_rest_pose(cfg.seated)
    T = sum(lengths)
    with torch.no_grad():
        poses = matrix_to_axis_angle(local.double()).reshape(T, -1).cpu().numpy()
        b = (bow_dir / bow_dir.norm(dim=-1, keepdim=True)).double().cpu().numpy()
    poses[:, :3] = body.root_orient
    motions, t0 = [], 0
    for clip, n in zip(clips, lengths, strict=True):
        cs, cf, f0 = clip.sounding(geom)
        motions.append(Motion(poses=poses[t0:t0 + n], trans=np.repeat(rest.trans[None], n, 0),
                              betas=np.asarray(body.betas), fps=cfg.fps, bow_dir=b[t0:t0 + n],
                              f0=f0, contact_string=cs, contact_fraction=cf))
        t0 += n
    return motions, time.perf_counter() - start, terms


def _optimise(clips: list[PerformerTargets], cfg: PerformerConfig,
              init: tuple[torch.Tensor, torch.Tensor] | None,
              trace: list[dict[str, float]] | None
              ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, dict[str, float]]:
    """Adam over every frame of `clips`, from `init` (6D deltas, bow directions) or the rest
    pose; returns the 6D deltas, the local rotations, the bow directions and the final cost
    terms."""
    dtype, dev = cfg.dtype, torch.device(cfg.device)
    geom = default_cello()
    body = cfg.seated.body
    rest = seated_rest_pose(cfg.seated)
    model = BodyModel.from_betas(np.asarray(body.betas), bow=cfg.bow, dtype=dtype, device=dev)
    lengths = [t.num_frames for t in clips]
    T = sum(lengths)
    tg = _frame_targets(clips, geom, cfg)
    cont = ik.Continuity.of(lengths, dtype, dev)
    base = axis_angle_to_matrix(torch.as_tensor(rest.pose, dtype=dtype, device=dev))
    trans = torch.as_tensor(rest.trans, dtype=dtype, device=dev).expand(T, 3)
    with torch.no_grad():
        rest_fk = model(base[None], trans[:1])
    objective = _Objective(model, geom, cfg, tg, rest_fk)
    if init is None:
        delta = ik.identity_6d((T, len(PERFORMER_JOINTS)), dtype, dev).requires_grad_(True)
        bow_dir = tg.bow_dir.clone().requires_grad_(True)
    else:
        delta = init[0].detach().clone().requires_grad_(True)
        bow_dir = init[1].detach().clone().requires_grad_(True)
    # The bow turns slowly: a free bow would swing to meet the contact before the arm arrives.
    opt = torch.optim.Adam([{"params": [delta]},
                            {"params": [bow_dir], "lr": cfg.lr * cfg.bow_lr_scale}], lr=cfg.lr)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, cfg.iterations, cfg.lr_final)
    terms: dict[str, torch.Tensor] = {}
    iterator = range(cfg.iterations)
    if cfg.progress:
        from elgar_phys.core.log import bar

        iterator = bar(iterator, desc=f"perform {T} frames", unit="it")
    for it in iterator:
        opt.zero_grad()
        local = ik.apply_deltas(base, delta, PERFORMER_JOINTS)
        fk = model(local, trans, bow_dir)
        terms = objective(fk, bow_dir, refresh=it % cfg.sdf_refresh == 0)
        terms["smooth"] = _smoothness(fk, local, bow_dir, cfg.weights, cont)
        terms["prior"] = cfg.weights.prior * ik.joint_prior_cost(base, local, PERFORMER_JOINTS,
                                                              model.joints_rest_np)
        total = sum(terms.values())
        total.backward()
        if trace is not None and it % 25 == 0:
            trace.append({k: round(float(v.detach()), 1) for k, v in terms.items()})
        opt.step()
        sched.step()
    with torch.no_grad():
        local = ik.apply_deltas(base, delta, PERFORMER_JOINTS)
    return (delta.detach(), local, bow_dir.detach(),
            {k: float(v.detach()) for k, v in terms.items()})


def perform(targets: PerformerTargets, config: PerformerConfig | None = None) -> Motion:
    """Solve every frame of `targets` in one batch; returns a `Motion` at the config's rate."""
    return perform_detailed(targets, config).motion


def demo_passage() -> list[Note]:
    """~6 s on the D and A strings: a rising line with a slur, a shift to fourth position on the
    A string (with the open A ringing between) and a falling line back to first position."""
    D, A = 2, 3
    return [
        Note(D, 0, 0, 12), Note(D, 2, 1, 12), Note(D, 4, 3, 12), Note(D, 5, 4, 12),
        Note(A, 0, 0, 12), Note(A, 2, 1, 8), Note(A, 4, 3, 8, slur=True),
        Note(A, 5, 4, 8, slur=True),
        Note(A, 7, 1, 16), Note(A, 9, 3, 12), Note(A, 0, 0, 12), Note(A, 7, 1, 12),
        Note(A, 5, 4, 12), Note(A, 4, 3, 12), Note(A, 2, 1, 12), Note(D, 4, 3, 12),
        Note(D, 0, 0, 12),
    ]


def demo_motion(config: PerformerConfig | None = None) -> Motion:
    """The demo passage performed (deterministic for a given config)."""
    return perform(passage_targets(demo_passage()), config)
