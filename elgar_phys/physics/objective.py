"""One library of differentiable costs on the FK positions of a cello performance.

Post-hoc refinement (`elgar_phys.physics.refine`), physics guidance of the diffusion sampler
and IK all draw on it. The costs are torch functions of a motion in the model representation
(…, T, 309):

* playing (the paper's HICL and BICL): the note-playing fingertip on the audio's contact point,
  the other fingertips keeping their distance to it (as in a reference motion, or simply away
  from it) and off the strings where they would change the pitch; the bow hair on the played
  string, clear of its neighbours, its frog and tip keeping their distance to the string;
* penetration: body, hand and bow capsules against the exact cello meshes through warp
  signed-distance queries (gradients from a ``wp.Tape``), on an active set of near-surface
  samples; bow against the body, arms against the torso, left fingers against the other
  strings, feet against the floor, analytically in torch;
* smoothness (velocity, acceleration, and the acceleration of the change from a reference) and
  closeness to a reference motion.

Distances enter in mm, every term is a mean per frame (or per frame and batch item), so weights
carry over between clips of any length.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from functools import lru_cache

import numpy as np
import torch

from elgar_phys.audio.targets import PlayingTargets
from elgar_phys.geometry import skeleton
from elgar_phys.geometry.bow import BowGeometry
from elgar_phys.geometry.cello import CelloGeometry, default_cello
from elgar_phys.geometry.distance import (
    point_segment_offset_torch,
    point_segment_param_torch,
    segment_segment_offset_torch,
    segment_segment_params_torch,
)
from elgar_phys.geometry.kinematics import BodyModel, FKResult
from elgar_phys.geometry.rotations import axis_angle_to_matrix, rot6d_to_matrix
from elgar_phys.motion.file import MODEL_DIM, Motion
from elgar_phys.physics.ik import LinearizedSDF, hinge_mm

MM = 1000.0
NUM_MODEL_JOINTS = len(skeleton.MODEL_JOINTS)
# Left fingertips as rows of FKResult.fingertips (skeleton.FINGERTIP_NAMES order: index, middle,
# pinky, ring, thumb); the thumb never stops a note.
LEFT_TIPS = (0, 1, 2, 3, 4)
PLAYING_TIPS = (0, 1, 2, 3)
_HAND_JOINTS = set(skeleton.LEFT_HAND_JOINTS + skeleton.RIGHT_HAND_JOINTS)
# Body joints away from the hands (the wrists belong to the hands): what refinement should
# leave nearly where it was.
BODY_JOINTS_AWAY_FROM_HANDS: tuple[int, ...] = tuple(
    j for j in range(22) if skeleton.JOINT_NAMES[j] not in ("left_wrist", "right_wrist"))
_EPS = 1e-12


# ---- torch geometry --------------------------------------------------------------------------


def _norm(v: torch.Tensor) -> torch.Tensor:
    """Euclidean norm with a finite gradient at zero."""
    return (v * v).sum(-1).clamp_min(1e-18).sqrt()


def point_segment_distance(p: torch.Tensor, a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """(...,) distance of points p to segments a→b, all (..., 3) and broadcast: the geometry's
    `point_segment_offset_torch` under `_norm`, whose gradient stays finite at zero."""
    return _norm(point_segment_offset_torch(p, a, b))


def segment_distance(p0: torch.Tensor, p1: torch.Tensor, q0: torch.Tensor,
                     q1: torch.Tensor) -> torch.Tensor:
    """(...,) distance between segments p0→p1 and q0→q1 (broadcast), differentiable.

    The minimising parameters come from the closed form (Ericson, Real-Time Collision Detection,
    5.1.9) without gradients and are held fixed (Danskin), which is the exact gradient wherever
    the closest pair is unique.
    """
    p0, p1, q0, q1 = torch.broadcast_tensors(p0, p1, q0, q1)
    with torch.no_grad():
        params = segment_segment_params_torch(p0, p1, q0, q1)
    return _norm(segment_segment_offset_torch(p0, p1, q0, q1, params))



# ---- configuration ---------------------------------------------------------------------------


@dataclass(frozen=True)
class ObjectiveWeights:
    """Weights of the terms (each a mean per frame of mm², or of squared 6D components)."""

    contact: float = 10.0  # playing fingertip on the contact point (HICL, note-playing finger)
    other_fingers: float = 0.05  # the others' distance to it (HICL, other fingers)
    finger_clearance: float = 40.0  # fingertips off strings where they would change the pitch
    # Hair line on the played string (BICL) and clear of the others: strong enough to hold
    # the bow where `elgar_phys.physics.contact_ik.reach_bow` puts it against the pull of the
    # closeness terms on the right arm (at 1 / 2 the held-out pieces' bow drifted back to the
    # sample's string: BSD 1.8 mm against 1.1, the worst class in 1.6 % of frames against
    # 0.6 %, means over the pieces, projection alone).
    bow_string: float = 10.0
    bow_neighbours: float = 20.0
    bow_endpoints: float = 0.02  # frog and tip keep their distance to the string (BICL)
    penetration: float = 100.0  # every pair class of the check (cello SDF, bow, self, strings)
    floor: float = 5.0
    velocity: float = 0.0  # joint velocity, mm/frame
    # Joint acceleration, mm/frame²: it keeps a correction from adding jerk (a captured
    # performance refined at 0.02 had its jerk grow 83 %, at 0.15 5 %; experiments/
    # refine_reference.py). generate --refine uses less (GenerateConfig.refine_acceleration).
    acceleration: float = 0.15
    correction_smooth: float = 0.25  # acceleration of the change from the reference
    closeness: float = 0.05  # body joints away from the hands, from the reference
    hand_closeness: float = 0.002  # hand joints, fingertips and the bow tip
    rotation_closeness: float = 20.0  # 6D components of every joint and the bow vector

    def scaled(self, **scales: float) -> ObjectiveWeights:
        return ObjectiveWeights(**{f.name: getattr(self, f.name) * scales.get(f.name, 1.0)
                                   for f in fields(self)})


@dataclass(frozen=True)
class ObjectiveConfig:
    """Geometry of the costs, metres. Margins sit inside the check's tolerances (a fingertip
    within 8 mm of a string touches it; 0.5 mm deep is still touching)."""

    weights: ObjectiveWeights = field(default_factory=ObjectiveWeights)
    fingertip_pad_m: float = 0.0005  # playing tip this far above the string's surface
    hover_m: float = 0.011  # tips that would change the pitch stay this far from a string
    string_lead_m: float = 0.002  # ... or, on another string, this much farther than the player
    other_finger_min_m: float = 0.012  # without a reference: the others this far from the point
    bow_gap_m: float = 0.0  # hair surface at most this far off the played string's surface
    bow_clearance_m: float = 0.002  # hair surface at least this far off the other strings
    # Every penetration cost's clearance. The penalty's balance leaves a part a little inside
    # its margin, and the check counts depth over 0.5 mm: at 0.3 mm the held-out pieces kept
    # 0.3-1.4 mm in up to 2 % of frames (fingers on the fingerboard's edges).
    collision_margin_m: float = 0.0015
    floor_margin_m: float = 0.0003  # feet stand on the floor: the wider margin would lift them
    active_band_m: float = 0.012  # SDF samples within this of contact join the active set
    capsule_samples: int = 9
    sdf_reach_m: float = 0.2  # must exceed the thickest capsule's radius
    sdf_mode: str = "tape"  # "tape": exact warp query each call; "linear": linearised between
    refresh_every: int = 5  # calls between active-set refreshes (and exact queries if linear)
    # Linear mode: calls between new tangent planes for the active set of the pair classes in
    # `requery_pairs` (0: only at refreshes). Within a round the bow can slide off its plane's
    # face onto another part: the shared recording's refined hair went 17 mm into the bridge
    # without. Not for the hands: at the fingerboard's edges the planes flip between faces
    # from one query to the next, and the solve lost a held-out piece's stops (implied pitch
    # 0.90 -> 0.65 for an input perturbed by 1e-6).
    requery_every: int = 5
    requery_pairs: tuple[str, ...] = ("bow-cello",)
    floor_z_m: float = 0.0
    correction_scale_mm: float = 1.0  # accelerations of the change above this cost linearly
    max_blip_frames: int = 2  # f0 excursions this short that return get no finger target,
    blip_semitones: int = 2  # ... if they reach this far from the note
    max_string_excursion_frames: int = 8  # shorter visits to another string stay on the first


# ---- targets per frame -----------------------------------------------------------------------


@dataclass
class FrameTargets:
    """What the costs aim at, frame by frame (T frames), as tensors."""

    contact: torch.Tensor  # (T, 3) where the playing tip should be (on top of the string)
    stop_point: torch.Tensor  # (T, 3) the audio's contact point on the string axis
    playing: torch.Tensor  # (T,) long: row of LEFT_TIPS that plays, -1 none
    string: torch.Tensor  # (T,) long: the bowed string, -1 none
    fraction: torch.Tensor  # (T,) stop fraction of the playing tip, 1 when open
    stopped: torch.Tensor  # (T,) bool: a finger stops the string
    open_string: torch.Tensor  # (T,) bool: an open string sounds; no finger may touch
    reference: torch.Tensor | None = None  # (T, 309) the motion to stay close to
    ref_joints: torch.Tensor | None = None  # (T, 55, 3)
    ref_tips: torch.Tensor | None = None  # (T, 10, 3)
    ref_bow_tip: torch.Tensor | None = None  # (T, 3)
    ref_tip_distance: torch.Tensor | None = None  # (T, 5) left tips to the playing tip
    ref_bow_ends: torch.Tensor | None = None  # (T, 2) frog and tip to the played string

    @property
    def num_frames(self) -> int:
        return int(self.playing.shape[0])


def _run_bounds(keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(starts, ends) of the runs of equal values in `keys` (ends exclusive)."""
    edges = np.flatnonzero(np.diff(np.asarray(keys))) + 1
    return np.r_[0, edges], np.r_[edges, len(keys)]


def _blips(keys: np.ndarray, max_frames: int, min_jump: int = 1) -> np.ndarray:
    """(T,) bool: excursions of at most `max_frames` frames away from a key (≥ 0) that the
    frames on both sides share (A B A, A B C A) and that reach at least `min_jump` from it (a
    vibrato flickering across a semitone's rounding stays); a passage A B C, a glide, is
    kept."""
    keys = np.asarray(keys)
    starts, ends = _run_bounds(keys)
    out = np.zeros(len(keys), dtype=bool)
    for a in range(1, len(starts) - 1):
        before = keys[starts[a - 1]]
        if before < 0:
            continue
        for b in range(a, len(starts) - 1):
            if ends[b] - starts[a] > max_frames:
                break
            if keys[starts[b + 1]] == before:
                away = keys[starts[a]:ends[b]]
                if np.abs(away[away >= 0] - before).max(initial=0) >= min_jump:
                    out[starts[a]:ends[b]] = True
                break
    return out


def _runs_majority(labels: np.ndarray, keys: np.ndarray) -> np.ndarray:
    """Per run of equal `keys`, the most frequent non-negative label (a note keeps its finger)."""
    out = labels.copy()
    for a, b in zip(*_run_bounds(keys), strict=True):
        good = labels[a:b][labels[a:b] >= 0]
        if good.size:
            out[a:b] = np.bincount(good).argmax()
    return out


def _pitch_keys(targets: PlayingTargets, t: int) -> np.ndarray:
    """(t,) the semitone of each voiced frame's f0 (MIDI numbers), −1 elsewhere."""
    f0 = np.zeros(t)
    n = min(t, targets.num_frames)
    f0[:n] = np.where(targets.voiced[:n], targets.f0_hz[:n], 0.0)
    keys = np.round(12 * np.log2(np.where(f0 > 0, f0, 1.0) / 440.0)) + 69
    return np.where(f0 > 0, keys, -1).astype(int)


def _string_per_note(chosen: np.ndarray, keys: np.ndarray, allowed: np.ndarray) -> np.ndarray:
    """Per run of one pitch, its most frequent string among those that can stop it throughout
    (frames of runs that no such string serves keep their own)."""
    out = chosen.copy()
    for a, b in zip(*_run_bounds(keys), strict=True):
        own = chosen[a:b][chosen[a:b] >= 0]
        if keys[a] < 0 or not own.size:
            continue
        votes = np.bincount(own, minlength=allowed.shape[1]) * allowed[a:b].all(0)
        if votes.max() > 0:
            out[a:b] = np.where(chosen[a:b] >= 0, votes.argmax(), chosen[a:b])
    return out


def _string_excursions(chosen: np.ndarray, allowed: np.ndarray, max_frames: int) -> np.ndarray:
    """`chosen` with visits of at most `max_frames` frames to another string between two runs on
    one string (A B A) put back on that string, on the frames where it can stop the pitch."""
    out = chosen.copy()
    starts, ends = _run_bounds(chosen)
    for i in range(1, len(starts) - 1):
        home = out[starts[i] - 1]  # as put back already: A B A B A ends on A
        if (home < 0 or chosen[starts[i]] in (-1, home) or chosen[starts[i + 1]] != home
                or ends[i] - starts[i] > max_frames):
            continue
        frames = np.arange(starts[i], ends[i])
        out[frames[allowed[frames, home]]] = home
    return out


# ---- SDF pairs on an active set ----------------------------------------------------------------


def refine_sdfs(geom: CelloGeometry, reach: float, device: str = "cpu") -> dict[str, object]:
    """Warp SDFs of the check's part groups with a reach past the thickest capsule, on
    `device` ("cpu", "cuda", "cuda:N")."""
    from elgar_phys.scene.warp_runtime import warp_device

    return _refine_sdfs(geom, reach, warp_device(device))


@lru_cache(maxsize=4)
def _refine_sdfs(geom: CelloGeometry, reach: float, device: str) -> dict[str, object]:
    from elgar_phys.geometry.cello_mesh import cello_meshes
    from elgar_phys.scene.kernels import MeshSDF
    from elgar_phys.scene.queries import BODY_PARTS, NECK_PARTS, WINDING_ACCURACY

    meshes = cello_meshes(geom)

    def group(names) -> MeshSDF:
        return MeshSDF.from_trimesh(*[meshes[k] for k in names], max_dist=reach,
                                    winding_accuracy=WINDING_ACCURACY, device=device)

    return {"body": group(BODY_PARTS), "neck": group(NECK_PARTS), "all": group(meshes)}


class SDFPairs:
    """Capsules (or points: equal ends) against one SDF, costed on near-surface samples only.

    A refresh measures every capsule as the check does (`scene.queries.capsule_depth`), then
    keeps the axis samples, as dense as the check's, within `band` of contact; between refreshes
    only those are queried, through the warp kernels on a ``wp.Tape`` (mode "tape") or by the
    last query's tangent plane (mode "linear", a `physics.ik.LinearizedSDF`: exact at the
    refresh and several times cheaper).
    """

    def __init__(self, sdf, radius: np.ndarray, margin: np.ndarray, samples: int,
                 band: float, mode: str = "tape", requery_every: int = 0):
        if mode not in ("tape", "linear"):
            raise ValueError(f"sdf_mode must be 'tape' or 'linear', not {mode!r}")
        self.sdf, self.samples, self.band, self.mode = sdf, samples, band, mode
        self.requery_every, self.calls = requery_every, 0
        self.radius = np.asarray(radius, dtype=np.float64)
        self.margin = np.asarray(margin, dtype=np.float64)
        self.index: tuple[torch.Tensor, ...] | None = None
        self.planes = LinearizedSDF(sdf)  # the tangent planes of mode "linear"

    def refresh(self, a: torch.Tensor, b: torch.Tensor) -> None:
        from elgar_phys.scene.queries import capsule_depth, capsule_pieces, near_point_queries

        m, c = a.shape[:2]
        A3 = a.detach().cpu().double().numpy()
        B3 = b.detach().cpu().double().numpy()
        like = dict(dtype=a.dtype, device=a.device)
        if self.samples == 1 and not self.radius.any() and np.array_equal(A3, B3):
            # Points (a palm box's dense face grid): only those near the surface matter, and
            # the query that finds them is the one the planes are made from.
            flat, res = near_point_queries(self.sdf, A3, self.band)
            if res is None:
                self._none_near(like)
            else:
                self._adopt(flat, np.full(len(flat), 0.5), res, m, c, like)
            return
        # The check's depth and sampling density: a capsule crossing an edge between two of a
        # sparse set of samples would be clear here and deep in the check.
        clear = -capsule_depth(self.sdf, A3, B3, self.radius).reshape(-1)
        near = np.flatnonzero(clear < self.band)
        if not near.size:
            self._none_near(like)
            return
        A, B = A3.reshape(-1, 3), B3.reshape(-1, 3)
        r = np.tile(self.radius, m)
        length = np.linalg.norm(B3 - A3, axis=-1).max(axis=0, initial=0.0)
        per_capsule = (max(self.samples - 1, 1) * capsule_pieces(length, self.radius)
                       + (self.samples > 1))
        counts = np.tile(per_capsule, m)[near]
        owner = np.repeat(near, counts)
        first = np.repeat(np.cumsum(counts) - counts, counts)
        u = ((np.arange(len(owner)) - first) / np.maximum(np.repeat(counts, counts) - 1, 1)
             if self.samples > 1 else np.full(len(owner), 0.5))
        p = A[owner] + u[:, None] * (B[owner] - A[owner])
        res = self.sdf.signed_distance(p)
        value = np.asarray(res.sdf, dtype=np.float64) - r[owner]
        keep = np.flatnonzero(value < self.band)
        self._adopt(owner[keep], u[keep], res, m, c, like, rows=keep)

    def _none_near(self, like: dict) -> None:
        empty = torch.zeros(0, dtype=torch.long, device=like["device"])
        self.index = (empty, torch.zeros(0, **like), torch.zeros(0, **like), empty)

    def _adopt(self, flat: np.ndarray, u: np.ndarray, res, m: int, c: int, like: dict,
               rows: np.ndarray | None = None) -> None:
        """Keep the samples at axis parameter `u` of capsules `flat` (of m frames × c) and the
        query `res` made at them (its `rows`, all if None) as the active set."""
        r = np.tile(self.radius, m)
        self.index = (torch.as_tensor(flat, device=like["device"]),
                      torch.as_tensor(u, **like),
                      torch.as_tensor(r[flat] + np.tile(self.margin, m)[flat], **like),
                      torch.as_tensor(flat // c, device=like["device"]))
        if self.mode == "linear":
            self.planes.adopt(res, (len(flat), 3), like, rows)

    def __call__(self, a: torch.Tensor, b: torch.Tensor, refresh: bool
                 ) -> tuple[torch.Tensor, torch.Tensor]:
        """(clearance minus radius and margin (K,), frame row (K,)) of the active samples."""
        if refresh or self.index is None:
            self.refresh(a, b)
        flat, u, offset, row = self.index
        A, B = a.reshape(-1, 3)[flat], b.reshape(-1, 3)[flat]
        p = A + u[:, None] * (B - A)
        if not len(flat):
            return p.new_zeros(0), row
        if self.mode == "linear":
            self.calls += 1
            # New planes where the active samples are now: a sample that has slid off its
            # plane's face onto another part (the hair onto the bridge) is seen.
            requery = (bool(self.requery_every) and self.calls % self.requery_every == 0
                       and not refresh)
            d = self.planes(p, refresh=requery)
        else:
            from elgar_phys.scene.kernels import sdf_torch

            d = sdf_torch(self.sdf, p)
            # Beyond the query's reach the SDF saturates: far, whatever the radius says.
            d = torch.where(d >= self.sdf.max_dist * (1 - 1e-6), torch.full_like(d, 1.0), d)
        return d - offset, row


class NearPairs:
    """Segment pairs between two capsule sets, costed only where they came within `band` of
    contact at the last refresh (as `SDFPairs` does for the meshes): the hands are seldom near
    the torso, the bow or the other strings, and costing every pair of every frame at every
    step was a third of the penetration terms' time."""

    def __init__(self, band: float):
        self.band = band
        self.index: tuple[torch.Tensor, torch.Tensor, torch.Tensor] | None = None
        self.shape: tuple[int, ...] = ()

    def __call__(self, a0: torch.Tensor, a1: torch.Tensor, a_radius: torch.Tensor,
                 b0: torch.Tensor, b1: torch.Tensor, b_radius: torch.Tensor, refresh: bool
                 ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Clearance (K,) of the active pairs of capsules a (n, P) and b (n, Q) or, shared by
        every frame, (Q,); with their frame (K,) and b index (K,)."""
        shared = b0.dim() == 2
        shape = (*a0.shape[:2], b0.shape[-2])
        if refresh or self.index is None or shape != self.shape:
            self.shape = shape
            with torch.no_grad():
                lead = (None,) if shared else (slice(None), None)
                d = (segment_distance(a0[:, :, None], a1[:, :, None], b0[lead], b1[lead])
                     - a_radius[:, None] - b_radius)
                self.index = torch.nonzero(d < self.band, as_tuple=True)
        f, i, j = self.index
        q0, q1 = (b0[j], b1[j]) if shared else (b0[f, j], b1[f, j])
        clear = segment_distance(a0[f, i], a1[f, i], q0, q1) - a_radius[i] - b_radius[j]
        return clear, f, j


# ---- the objective ----------------------------------------------------------------------------


class PhysicsObjective:
    """Differentiable playing and physics costs of motions in the model representation.

    Root orientation, translation and body shape are fixed (they are not part of the 309-D
    vector); jaw and eyes do not matter here. Call it with (T, 309) or (B, T, 309) raw vectors
    and the targets of those T frames.
    """

    def __init__(self, betas: np.ndarray | None = None, root_orient: np.ndarray | None = None,
                 trans: np.ndarray | None = None, config: ObjectiveConfig | None = None,
                 geom: CelloGeometry | None = None, bow: BowGeometry | None = None,
                 dtype: torch.dtype = torch.float32, device: str | torch.device = "cpu"):
        body = skeleton.BodyConfig()
        self.config = config or ObjectiveConfig()
        self.geom = geom or default_cello()
        self.dtype, self.device = dtype, torch.device(device)
        self.body = BodyModel.from_betas(body.betas if betas is None else betas, bow=bow,
                                         dtype=dtype, device=self.device)
        like = dict(dtype=dtype, device=self.device)
        root = np.asarray(body.root_orient if root_orient is None else root_orient)
        self.root = axis_angle_to_matrix(torch.as_tensor(root, **like))  # (T?, 3, 3)
        self.trans = torch.as_tensor(np.asarray(body.trans if trans is None else trans), **like)
        g = self.geom
        self.nut = torch.as_tensor(np.array(g.nut), **like)
        self.bridge = torch.as_tensor(np.array(g.bridge), **like)
        self.string_r = torch.as_tensor(np.array(g.string_radius), **like)
        self.front = torch.as_tensor(np.array(g.axis_front), **like)
        from elgar_phys.scene.primitives import primitive_layout

        self.layout = primitive_layout(self.body)
        self._sdf_pairs: dict[str, SDFPairs] = {}
        self.sdf_mode = self.config.sdf_mode
        self._near_pairs: dict[str, NearPairs] = {}
        self._palm_weights_on: dict[tuple, list[torch.Tensor]] = {}
        self._calls = 0

    @classmethod
    def for_motion(cls, motion: Motion, **kwargs) -> PhysicsObjective:
        """An objective with the motion's own body shape, root orientation and translation."""
        return cls(motion.betas, motion.axis_angles()[:, 0], motion.trans, **kwargs)

    # ---- kinematics --------------------------------------------------------------------------

    def fk(self, x: torch.Tensor) -> tuple[FKResult, torch.Tensor]:
        """FK of (…, T, 309) vectors: (FKResult with leading (…, T), unit bow direction)."""
        if x.shape[-1] != MODEL_DIM:
            raise ValueError(f"model vectors have {MODEL_DIM} components, not {x.shape[-1]}")
        x = x.to(self.dtype)
        lead = x.shape[:-1]
        rot = rot6d_to_matrix(x[..., :-3].reshape(*lead, NUM_MODEL_JOINTS, 6))
        eye = torch.eye(3, dtype=self.dtype, device=x.device)
        local = eye.expand(*lead, skeleton.NUM_JOINTS, 3, 3).clone()
        local[..., list(skeleton.MODEL_JOINTS), :, :] = rot
        t = lead[-1]
        root = self.root if self.root.dim() == 2 else self.root[:t]
        trans = self.trans if self.trans.dim() == 1 else self.trans[:t]
        local[..., 0, :, :] = root
        bow = x[..., -3:]
        bow = bow / _norm(bow)[..., None]
        return self.body(local, trans.expand(*lead, 3), bow), bow

    # ---- targets -----------------------------------------------------------------------------

    def frame_targets(self, targets: PlayingTargets, reference: torch.Tensor | None = None,
                      choose_from: torch.Tensor | None = None,
                      contact_string: np.ndarray | None = None) -> FrameTargets:
        """Per-frame targets of a (T, 309) motion.

        The string of each stopped note is `contact_string` where it can play the pitch, else
        the candidate nearest the left fingertips of `choose_from` (default: the reference), as
        the check's FCD chooses it; the playing finger is the non-thumb tip nearest that point,
        one per note. Open-string pitches need no finger (the check's rule) and bow the open
        string. With a `reference`, the HICL/BICL distances and closeness refer to it.
        """
        src = reference if choose_from is None else choose_from
        if src is None:
            raise ValueError("frame_targets needs a reference or a motion to choose from")
        with torch.no_grad():
            fk, _ = self.fk(torch.as_tensor(src, device=self.device))
            tips = fk.fingertips[..., LEFT_TIPS, :].reshape(-1, len(LEFT_TIPS), 3)
            tips = tips.cpu().double().numpy()
        t = len(tips)
        cand, mask, frac = targets.candidates_on(t)
        mask &= np.isfinite(cand).all(-1)
        open_cand = mask & (np.nan_to_num(frac) >= 0.999)
        is_open = open_cand.any(1)
        stop_mask = mask & ~is_open[:, None]
        d = np.linalg.norm(tips[:, :, None] - np.nan_to_num(cand)[:, None], axis=-1)
        d = np.where(stop_mask[:, None], d, np.inf).min(1)  # (T, 4) per string
        chosen = np.where(np.isfinite(d).any(1), d.argmin(1), -1)
        if contact_string is not None:
            cs = np.full(t, -1)
            cs[:min(t, len(contact_string))] = np.asarray(contact_string)[:t]
            ok = (cs >= 0) & stop_mask[np.arange(t), np.maximum(cs, 0)]
            chosen = np.where(ok, cs, chosen)
        # Frame by frame the nearest candidate flickers between strings (a hand 2 cm off lies
        # between two), and a sample's own strings may change within a held note: a note keeps
        # its string, and a few frames on another string and back would throw the hand across
        # and leave the bow, which cannot follow that fast, on the first.
        chosen = _string_per_note(chosen, _pitch_keys(targets, t), stop_mask)
        chosen = _string_excursions(chosen, stop_mask, self.config.max_string_excursion_frames)
        stopped = chosen >= 0
        s = np.maximum(chosen, 0)
        rows = np.arange(t)
        semis = np.where(stopped, np.round(-12 * np.log2(np.nan_to_num(frac[rows, s], nan=1.0)
                                                         .clip(1e-3, 1.0))), -1)
        string = np.where(is_open, open_cand.argmax(1), chosen)  # the bow's, blips included
        # A frame or two off the note and back is an f0 blip: chasing it would throw the hand a
        # few centimetres and back (into the neck, as it happened). Glides are followed.
        note = np.where(stopped, chosen * 100 + semis, -1)
        stopped &= ~_blips(note, self.config.max_blip_frames, self.config.blip_semitones)
        point = np.where(stopped[:, None], np.nan_to_num(cand[rows, s]), 0.0)
        tip_d = np.linalg.norm(tips[:, list(PLAYING_TIPS)] - point[:, None], axis=-1)
        playing = np.where(stopped, tip_d.argmin(1), -1)
        playing = np.where(stopped, _runs_majority(playing, note), -1)
        r = np.asarray(self.geom.string_radius)[s] + self.config.fingertip_pad_m
        contact = point - r[:, None] * np.asarray(self.geom.axis_front)
        like = dict(dtype=self.dtype, device=self.device)
        ft = FrameTargets(
            contact=torch.as_tensor(contact, **like),
            stop_point=torch.as_tensor(point, **like),
            playing=torch.as_tensor(playing, device=self.device),
            string=torch.as_tensor(string, device=self.device),
            fraction=torch.as_tensor(np.where(stopped, np.nan_to_num(frac[rows, s], nan=1.0),
                                              1.0), **like),
            stopped=torch.as_tensor(stopped, device=self.device),
            open_string=torch.as_tensor(is_open, device=self.device))
        if reference is not None:
            self.attach_reference(ft, torch.as_tensor(reference, device=self.device))
        return ft

    def attach_reference(self, ft: FrameTargets, reference: torch.Tensor) -> None:
        """Set (or replace) the motion that the closeness terms hold `ft`'s frames to."""
        with torch.no_grad():
            ref = reference.to(self.dtype)
            fk, _ = self.fk(ref)
            ft.reference, ft.ref_joints, ft.ref_tips, ft.ref_bow_tip = (
                ref, fk.joints, fk.fingertips, fk.tip)
            # The hand's shape around its playing tip: where the reference misses the stop,
            # its distances to the stop point would hold the other fingers back with the hand.
            tips = fk.fingertips[:, list(LEFT_TIPS)]
            rows = torch.arange(len(tips), device=tips.device)
            player = tips[rows, ft.playing.clamp_min(0)]
            ft.ref_tip_distance = _norm(tips - player[:, None])
            ends = torch.stack([fk.frog, fk.tip], 1)
            s = ft.string.clamp_min(0)
            ft.ref_bow_ends = point_segment_distance(ends, self.nut[s][:, None],
                                                     self.bridge[s][:, None])

    # ---- the costs ---------------------------------------------------------------------------

    def __call__(self, x: torch.Tensor, targets: FrameTargets | PlayingTargets,
                 refresh: bool | None = None) -> dict[str, torch.Tensor]:
        """Weighted terms and their sum ("total") for (T, 309) or (B, T, 309) raw vectors.

        `refresh` re-selects the SDF active sets (default: every `refresh_every` calls).
        PlayingTargets are turned into FrameTargets from `x` itself (no reference).
        """
        batched = x.dim() == 3
        xb = x if batched else x[None]
        if isinstance(targets, PlayingTargets):
            targets = self.frame_targets(targets, choose_from=xb[0].detach())
        if refresh is None:
            refresh = self._calls % max(1, self.config.refresh_every) == 0
        self._calls += 1
        fk, bow = self.fk(xb)
        terms = self.terms(xb, fk, bow, targets, refresh)
        w = self.config.weights
        out = {k: getattr(w, k.split("/")[0]) * v for k, v in terms.items()}
        out["total"] = sum(out.values())
        return out

    def terms(self, x: torch.Tensor, fk: FKResult, bow: torch.Tensor, tg: FrameTargets,
              refresh: bool) -> dict[str, torch.Tensor]:
        """Unweighted terms of (B, T, 309) vectors; keys "<weight name>[/<part>]"."""
        terms = {**self.hand_terms(fk, tg), **self.bow_terms(fk, tg),
                 **self.penetration_terms(fk, bow, tg, refresh),
                 **self.smoothness_terms(fk, x, tg)}
        if tg.reference is not None:
            terms.update(self.closeness_terms(fk, x, tg))
        return terms

    def hand_terms(self, fk: FKResult, tg: FrameTargets) -> dict[str, torch.Tensor]:
        """HICL: the playing tip on the contact point, the others' distance to it, and every
        tip off the strings where touching would change the implied pitch."""
        cfg = self.config
        tips = fk.fingertips[..., list(LEFT_TIPS), :]  # (B, T, 5, 3)
        B, T = tips.shape[:2]
        n = B * T
        stopped = tg.stopped.expand(B, T)
        play = tg.playing.clamp_min(0)
        rows = torch.arange(T, device=tips.device)
        tip = tips[:, rows, play]  # (B, T, 3)
        contact = (((tip - tg.contact) * MM) ** 2).sum(-1)
        terms = {"contact": (contact * stopped).sum() / n}
        others = self.other_tips(tg)
        d = _norm(tips - tg.stop_point[:, None])  # (B, T, 5)
        if tg.ref_tip_distance is not None:
            err = ((d - tg.ref_tip_distance) * MM) ** 2
        else:
            err = hinge_mm(d - cfg.other_finger_min_m)
        terms["other_fingers"] = (err * others).sum() / n
        dist, need, guard = self.finger_guard(tips, tg, others)
        terms["finger_clearance"] = (hinge_mm(dist - need) * guard).sum() / n
        return terms

    @staticmethod
    def other_tips(tg: FrameTargets) -> torch.Tensor:
        """(T, 5) bool: the left tips that do not play, on the stopped frames."""
        t = tg.playing.shape[0]
        others = torch.ones(t, len(LEFT_TIPS), dtype=torch.bool, device=tg.playing.device)
        others[torch.arange(t, device=others.device), tg.playing.clamp_min(0)] = False
        return others & tg.stopped[:, None]

    def finger_guard(self, tips: torch.Tensor, tg: FrameTargets, others: torch.Tensor
                     ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Which left tips (B, T, 5, 3) would change the implied pitch by touching a string:
        (distance to each string, the distance each must keep, guarded), all (B, T, 5, 4).
        `others` (T, 5): the stopped frames' non-playing tips. Guarded are the open strings'
        frames, every other string, and the played string nearer the bridge than the stop; on
        another string a tip need only lie `string_lead_m` farther than the playing tip."""
        cfg = self.config
        rows = torch.arange(tips.shape[1], device=tips.device)
        dist = point_segment_distance(tips[..., None, :], self.nut, self.bridge)
        frac = point_segment_param_torch(tips[..., None, :], self.bridge, self.nut)
        s = tg.string.clamp_min(0)
        own = torch.nn.functional.one_hot(s, 4).bool()[:, None, :]  # (T, 1, 4)
        d_play = dist[:, rows, tg.playing.clamp_min(0), s].detach()  # (B, T)
        nearer_bridge = frac < (tg.fraction[:, None, None] - 2e-3)
        need = torch.where(own | tg.open_string[:, None, None], torch.full_like(dist, cfg.hover_m),
                           torch.minimum(torch.full_like(dist, cfg.hover_m),
                                         d_play[..., None, None] + cfg.string_lead_m))
        guard = others[..., None] & (~own | nearer_bridge)
        return dist, need, guard | tg.open_string[:, None, None]

    def bow_terms(self, fk: FKResult, tg: FrameTargets) -> dict[str, torch.Tensor]:
        """BICL: the hair line on the played string (touching it or closer), clear of the
        others; frog and tip keep their distance to the string."""
        if fk.tip is None:
            return {}
        cfg = self.config
        hair_half = self.body.bow.hair_thickness / 2
        B, T = fk.frog.shape[:2]
        n = B * T
        bowed = (tg.string >= 0).expand(B, T)
        s = tg.string.clamp_min(0)
        rows = torch.arange(T, device=fk.frog.device)
        d = segment_distance(fk.frog[..., None, :], fk.tip[..., None, :], self.nut, self.bridge)
        sd = self.bow_side_distance(fk.frog, fk.tip)  # (B, T, 4), > 0 on the bow's side
        target = self.string_r[s] + hair_half + cfg.bow_gap_m
        # Touching the played string from the bow's side (BSD is measured to the axis: the hair
        # line may reach it), where the hair segment crosses it.
        on = (hinge_mm(target - sd[:, rows, s]) + hinge_mm(sd[:, rows, s] + self.string_r[s])
              + hinge_mm(target - d[:, rows, s]))
        other = ~torch.nn.functional.one_hot(s, 4).bool()
        clear = hinge_mm(sd - self.string_r - hair_half - cfg.bow_clearance_m)
        terms = {"bow_string": (on * bowed).sum() / n,
                 "bow_neighbours": (clear * other * bowed[..., None]).sum() / n}
        if tg.ref_bow_ends is not None:
            ends = torch.stack([fk.frog, fk.tip], -2)
            de = point_segment_distance(ends, self.nut[s][:, None], self.bridge[s][:, None])
            terms["bow_endpoints"] = ((((de - tg.ref_bow_ends) * MM) ** 2).sum(-1)
                                      * bowed).sum() / n
        return terms

    def bow_side_distance(self, frog: torch.Tensor, tip: torch.Tensor) -> torch.Tensor:
        """(…, 4) signed distance between the hair line and each string's line, positive on
        the side the bow plays from (away from the cello's body, −axis_front)."""
        e = (self.nut - self.bridge) / _norm(self.nut - self.bridge)[:, None]
        b = (tip - frog)[..., None, :]
        m = torch.cross(b.expand(*b.shape[:-2], 4, 3), e.expand(*b.shape[:-2], 4, 3), dim=-1)
        m = m / _norm(m)[..., None]
        m = m * -torch.sign((m * self.front).sum(-1, keepdim=True))
        return ((frog[..., None, :] - self.bridge) * m).sum(-1)

    def _near(self, key: str) -> NearPairs:
        if key not in self._near_pairs:
            self._near_pairs[key] = NearPairs(self.config.active_band_m)
        return self._near_pairs[key]

    def _pairs(self, key: str, radius: np.ndarray, margin: float | np.ndarray, sdf_key: str,
               samples: int) -> SDFPairs:
        if key not in self._sdf_pairs:
            cfg = self.config
            # Warp queries where the FK runs: CUDA tensors reach them without a copy.
            sdf = refine_sdfs(self.geom, cfg.sdf_reach_m, str(self.device))[sdf_key]
            self._sdf_pairs[key] = SDFPairs(
                sdf, radius, np.broadcast_to(margin, np.shape(radius)), samples,
                cfg.active_band_m, self.sdf_mode,
                cfg.requery_every if key in cfg.requery_pairs else 0)
        return self._sdf_pairs[key]

    def set_sdf_mode(self, mode: str) -> None:
        """Query the meshes exactly ("tape") or by tangent planes ("linear") from the next
        refresh on (the next call must refresh: planes are taken there)."""
        if mode not in ("tape", "linear"):
            raise ValueError(f"sdf_mode must be 'tape' or 'linear', not {mode!r}")
        self.sdf_mode = mode
        for pairs in self._sdf_pairs.values():
            pairs.mode = mode

    def _palm_weights(self, like: torch.Tensor) -> list[torch.Tensor]:
        from elgar_phys.scene.queries import box_face_weights

        key = (like.device, like.dtype)
        if key not in self._palm_weights_on:
            self._palm_weights_on[key] = [
                torch.as_tensor(box_face_weights(local), dtype=like.dtype, device=like.device)
                for local in self.layout.palm_points_local]
        return self._palm_weights_on[key]

    def penetration_terms(self, fk: FKResult, bow: torch.Tensor, tg: FrameTargets,
                          refresh: bool) -> dict[str, torch.Tensor]:
        """Every pair class of the check, as squared violations of clearance ≥ margin."""
        from elgar_phys.scene.primitives import pose_primitives

        cfg, lay = self.config, self.layout
        B, T = fk.joints.shape[:2]
        n = B * T
        flat = FKResult(*(None if v is None else v.reshape(n, *v.shape[2:])
                          for v in (fk.joints, fk.rotations, fk.fingertips, fk.frog, fk.tip)))
        posed = pose_primitives(flat, lay, bow.reshape(n, 3) if fk.tip is not None else None,
                                np.array(self.geom.bow_stick_side))
        a, b = posed.capsule_a, posed.capsule_b
        r = torch.as_tensor(lay.capsule_radius, dtype=a.dtype, device=a.device)
        m = cfg.collision_margin_m
        S = cfg.capsule_samples
        terms: dict[str, torch.Tensor] = {}

        def sdf_cost(key, sel, radius, sdf_key, samples, pa, pb) -> torch.Tensor:
            pairs = self._pairs(key, radius, m, sdf_key, samples)
            clear, _ = pairs(pa[:, sel], pb[:, sel], refresh)
            return hinge_mm(clear).sum() / n

        hand = lay.capsules(groups=("hand",))
        # The palm boxes on the check's grid of their faces (queries.box_face_weights).
        pp = torch.cat([torch.einsum("qp,npc->nqc", w, posed.palm_points[:, i])
                        for i, w in enumerate(self._palm_weights(a))], 1)
        zero = np.zeros(pp.shape[1])
        for cls, key in (("hand-cello_body", "body"), ("hand-fingerboard", "neck")):
            terms[f"penetration/{cls}"] = (
                sdf_cost(cls, hand, lay.capsule_radius[hand], key, S, a, b)
                + sdf_cost(cls + "/palm", slice(None), zero, key, 1, pp, pp))
        rest = lay.capsules(groups=("torso", "arm", "leg", "foot", "head"))
        terms["penetration/body-cello"] = sdf_cost("body-cello", rest, lay.capsule_radius[rest],
                                                   "all", S, a, b)
        if posed.bow_a is not None:
            terms["penetration/bow-cello"] = sdf_cost("bow-cello", slice(None), lay.bow_radius,
                                                      "all", S, posed.bow_a, posed.bow_b)
            holder = lay.capsules(exclude=("right_index", "right_middle", "right_ring",
                                           "right_pinky", "right_thumb"))
            br = torch.as_tensor(lay.bow_radius, dtype=a.dtype, device=a.device)
            clear, _, _ = self._near("bow-body")(posed.bow_a, posed.bow_b, br, a[:, holder],
                                                 b[:, holder], r[holder], refresh)
            terms["penetration/bow-body"] = hinge_mm(clear - m).sum() / n
        fingers = lay.capsules(groups=("hand",), side="left")
        clear, f, j = self._near("fingers-other_strings")(
            a[:, fingers], b[:, fingers], r[fingers], self.nut, self.bridge, self.string_r,
            refresh)
        played = torch.nn.functional.one_hot(tg.string.clamp_min(0), 4).bool()
        played &= (tg.string >= 0)[:, None]
        other = ~played.repeat(B, 1)[f, j]
        terms["penetration/fingers-other_strings"] = (hinge_mm(clear - m) * other).sum() / n
        names = lay.capsule_names
        arms = np.concatenate([hand, [i for i, nm in enumerate(names) if nm.endswith("_elbow")]])
        torso = np.asarray([i for i, nm in enumerate(names)
                            if nm in ("spine1", "spine2", "spine3", "chest", "pelvis")])
        clear, _, _ = self._near("self")(a[:, arms], b[:, arms], r[arms], a[:, torso],
                                         b[:, torso], r[torso], refresh)
        terms["penetration/self"] = hinge_mm(clear - m).sum() / n
        feet = lay.capsules(groups=("foot",))
        low = (torch.minimum(a[:, feet, 2], b[:, feet, 2]) - r[feet] - cfg.floor_z_m
               - cfg.floor_margin_m)
        terms["floor"] = hinge_mm(low).sum() / n
        return terms

    def smoothness_terms(self, fk: FKResult, x: torch.Tensor, tg: FrameTargets
                         ) -> dict[str, torch.Tensor]:
        """Joint velocity and acceleration (mm per frame, per frame²); with a reference, the
        acceleration of the change from it (joints, fingertips, bow tip)."""
        P = torch.cat([fk.joints, fk.fingertips], -2) * MM
        B, T = P.shape[:2]
        terms: dict[str, torch.Tensor] = {}
        if T >= 2:
            terms["velocity"] = ((P[:, 1:] - P[:, :-1]) ** 2).sum() / (B * T)
        if T >= 3:
            terms["acceleration"] = ((P[:, 2:] - 2 * P[:, 1:-1] + P[:, :-2]) ** 2).sum() / (B * T)
        if tg.reference is not None and T >= 3:
            ref = torch.cat([tg.ref_joints, tg.ref_tips], -2) * MM
            dP = P - ref
            if fk.tip is not None:
                dP = torch.cat([dP, ((fk.tip - tg.ref_bow_tip) * MM)[..., None, :]], -2)
            acc = ((dP[:, 2:] - 2 * dP[:, 1:-1] + dP[:, :-2]) ** 2).sum(-1)
            # Robust (Charbonnier): jitter costs quadratically, the bump that removes a fault
            # of a few frames only linearly.
            sc = self.config.correction_scale_mm
            terms["correction_smooth"] = (2 * sc**2 * (torch.sqrt(1 + acc / sc**2) - 1)
                                          ).sum() / (B * T)
        return terms

    def closeness_terms(self, fk: FKResult, x: torch.Tensor, tg: FrameTargets
                        ) -> dict[str, torch.Tensor]:
        """Squared deviation from the reference: body joints away from the hands, the hands
        (joints, fingertips, bow tip) and the representation itself."""
        B, T = x.shape[:2]
        n = B * T
        dj = ((fk.joints - tg.ref_joints) * MM) ** 2
        body = list(BODY_JOINTS_AWAY_FROM_HANDS)
        hands = [j for j in range(skeleton.NUM_JOINTS) if j not in body]
        hand = dj[..., hands, :].sum() + (((fk.fingertips - tg.ref_tips) * MM) ** 2).sum()
        if fk.tip is not None:
            hand = hand + (((fk.tip - tg.ref_bow_tip) * MM) ** 2).sum()
        return {"closeness": dj[..., body, :].sum() / n, "hand_closeness": hand / n,
                "rotation_closeness": ((x.to(self.dtype) - tg.reference) ** 2).sum() / n}
