"""Building blocks of the batched IK solves (the seated rest pose, the performer, capture fits).

Sample points on the collision capsules, a linearised cello SDF, 6D rotation deltas on a base
pose, per-joint anatomical priors, hinge costs in mm² and a robust smoothness penalty over time.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from functools import lru_cache
from typing import NamedTuple

import numpy as np
import torch

from elgar_phys.geometry import skeleton
from elgar_phys.geometry.cello import CelloGeometry, default_cello
from elgar_phys.geometry.kinematics import FKResult
from elgar_phys.geometry.rotations import matrix_to_quaternion, rot6d_to_matrix

IDENTITY_6D = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0)


# ---- points on the body ----------------------------------------------------------------------


@dataclass(frozen=True)
class BodySamples:
    """Points fixed to joints (capsule axes, palm surfaces), each with the radius around it.

    Distance queries on the points minus their radius stand in for the capsules themselves. An
    edge meeting a capsule between two points a gap s apart looks s²/8r farther than it is:
    points stand `spacing` radii apart on thin capsules and at most `max_gap_m` on thick ones
    (under 1 mm of error either way).
    """

    joint: np.ndarray  # (N,)
    local: np.ndarray  # (N, 3) offset from the joint in its rest-aligned frame
    radius: np.ndarray  # (N,)
    label: tuple[str, ...]  # (N,) capsule or palm name of each point

    @classmethod
    def of(cls, joints_rest: np.ndarray, keep: Callable[[str, str], bool],
           spacing: float = 0.6, max_gap_m: float = 0.02, palms: bool = True
           ) -> BodySamples:
        """Samples on every capsule (and palm box) whose (name, group) passes `keep`."""
        caps, boxes = skeleton.collision_shapes(joints_rest)
        joint, local, radius, label = [], [], [], []
        for c in caps:
            if not keep(c.name, c.group):
                continue
            a, b = np.asarray(c.start), np.asarray(c.end)
            gap = min(spacing * c.radius, max_gap_m)
            n = max(2, int(np.ceil(np.linalg.norm(b - a) / gap)) + 1)
            for t in np.linspace(0.0, 1.0, n):
                joint.append(c.body)
                local.append(a + t * (b - a))
                radius.append(c.radius)
                label.append(c.name)
        for box in boxes if palms else ():
            if not keep(box.name, box.group):
                continue
            g = np.array([-1.0, 0.0, 1.0])
            grid = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
            grid = grid[np.abs(grid).max(1) == 1.0]  # the 26 surface points of a 3x3x3 grid
            for p in np.asarray(box.center) + grid * np.asarray(box.half_size):
                joint.append(box.body)
                local.append(p)
                radius.append(0.0)
                label.append(box.name)
        return cls(np.asarray(joint, dtype=np.int64), np.asarray(local).reshape(-1, 3),
                   np.asarray(radius), tuple(label))

    def __len__(self) -> int:
        return len(self.joint)

    def mask(self, predicate: Callable[[str], bool]) -> np.ndarray:
        return np.array([predicate(n) for n in self.label], dtype=bool)

    def world(self, fk: FKResult) -> torch.Tensor:
        """(..., N, 3) world positions: p_j + R_j · local."""
        j = torch.as_tensor(self.joint, device=fk.joints.device)
        loc = torch.as_tensor(self.local, dtype=fk.joints.dtype, device=fk.joints.device)
        # index_select: its backward (an index_add) is far cheaper than fancy indexing's.
        jd = fk.joints.dim() - 2
        R = torch.index_select(fk.rotations, jd, j)
        return torch.index_select(fk.joints, jd, j) + (R * loc[:, None, :]).sum(-1)


# ---- the cello's signed distance -------------------------------------------------------------


@lru_cache(maxsize=4)
def cello_sdf(geom: CelloGeometry | None = None, max_dist: float = 0.15):
    """Warp SDF of the union of all cello meshes (built once per geometry)."""
    from elgar_phys.geometry.cello_mesh import cello_meshes
    from elgar_phys.scene.kernels import MeshSDF

    return MeshSDF.from_trimesh(*cello_meshes(geom or default_cello()).values(),
                                max_dist=max_dist)


class LinearizedSDF:
    """A mesh SDF (`scene.kernels.MeshSDF`), re-queried now and then and linearised in between.

    An exact warp query costs tens of µs a point on CPU, too much for every IK step over
    hundreds of frames; between refreshes d(p) ≈ n·(p − closest), exact on flat patches and
    differentiable. Points that were beyond the SDF's `max_dist` at the last query stay at
    `max_dist` (the query gives them no tangent plane).
    """

    def __init__(self, sdf):
        self.sdf = sdf
        self.max_dist = float(sdf.max_dist)
        self.closest: torch.Tensor | None = None
        self.normal: torch.Tensor | None = None
        self.far: torch.Tensor | None = None

    @classmethod
    def cello(cls, geom: CelloGeometry | None = None, max_dist: float = 0.15) -> LinearizedSDF:
        """Linearised `cello_sdf` of `geom`."""
        return cls(cello_sdf(geom, max_dist))

    def adopt(self, res, shape: Sequence[int], like: dict, rows: np.ndarray | None = None
              ) -> torch.Tensor:
        """Keep the tangent planes of the query result `res` (its `rows`, all if None) for
        points of `shape` (..., 3); returns their signed distance (...,), without gradients."""
        def pick(a) -> np.ndarray:
            return np.asarray(a) if rows is None else np.asarray(a)[rows]

        self.closest = torch.as_tensor(pick(res.closest), **like).reshape(shape)
        self.normal = torch.as_tensor(pick(res.normal), **like).reshape(shape)
        sdf = torch.as_tensor(pick(res.sdf), **like).reshape(shape[:-1])
        self.far = sdf >= self.max_dist * (1 - 1e-6)
        return sdf

    def refresh(self, points: torch.Tensor) -> torch.Tensor:
        """Exact query at `points` (..., 3), kept for linearising; returns the signed distance
        (...,) without gradients (call the object for a differentiable one)."""
        flat = points.detach().reshape(-1, 3).cpu().double().numpy()
        return self.adopt(self.sdf.signed_distance(flat), points.shape,
                          dict(dtype=points.dtype, device=points.device))

    def __call__(self, points: torch.Tensor, refresh: bool = False) -> torch.Tensor:
        """Linearised signed distance (...,) of `points`, re-queried first if `refresh`."""
        if refresh or self.closest is None:
            self.refresh(points)
        lin = (self.normal * (points - self.closest)).sum(-1)
        return torch.where(self.far, torch.full_like(lin, self.max_dist), lin)


# ---- rotation deltas and joint priors --------------------------------------------------------


def identity_6d(shape: Sequence[int], dtype: torch.dtype = torch.float32,
                device: torch.device | str = "cpu") -> torch.Tensor:
    """(*shape, 6) identity rotations in the 6D representation (the deltas' starting point)."""
    return torch.tensor(IDENTITY_6D, dtype=dtype, device=device).expand(*shape, 6).clone()


def apply_deltas(base: torch.Tensor, delta6: torch.Tensor, joints: Sequence[int]) -> torch.Tensor:
    """Local rotations (..., 55, 3, 3): `base` with joints[k] turned by delta6[..., k, :]."""
    out = base.expand(*delta6.shape[:-2], *base.shape[-3:])
    idx = torch.as_tensor(list(joints), device=base.device)
    jd = out.dim() - 3
    turned = torch.index_select(base, base.dim() - 3, idx) @ rot6d_to_matrix(delta6)
    return out.index_copy(jd, idx, turned)


def delta_vectors(base: torch.Tensor, local: torch.Tensor, joints: Sequence[int]) -> torch.Tensor:
    """(..., K, 3) 2 sin(angle/2)·axis of each joint's turn away from `base`, in the joint's
    frame: ≈ angle·axis when small and still growing up to a half turn, so that a prior on it
    cannot be dodged by flipping a joint round."""
    idx = torch.as_tensor(list(joints), device=base.device)
    d = (torch.index_select(base, base.dim() - 3, idx).transpose(-1, -2)
         @ torch.index_select(local, local.dim() - 3, idx))
    return 2.0 * matrix_to_quaternion(d)[..., 1:]


@dataclass(frozen=True)
class JointPrior:
    """How a joint may turn away from the rest pose, about three axes of its rest frame:
    cost = Σ weight·(axis·v)² + LIMIT_WEIGHT·Σ relu(|axis·v| − limit)², v = `delta_vectors`."""

    axes: np.ndarray  # (3, 3) rows
    weight: np.ndarray  # (3,)
    limit: np.ndarray  # (3,) in units of 2 sin(angle / 2) ≈ angle (rad)


LIMIT_WEIGHT = 1e4
_PRIOR_TENSORS: dict[tuple, tuple[torch.Tensor, ...]] = {}  # per joints, skeleton, dtype, device
_FREE = np.inf


def joint_prior(joints_rest: np.ndarray, joint: int) -> JointPrior:
    """Anatomy of one joint.

    Finger joints bend about the axis across their bone and the palm normal, spread a little
    at the knuckles and hardly twist about the bone (the SMPL-X pinky points ~40° off the
    hand's x axis, so canonical axes would not do). The elbow bends about y and rolls about x
    but never bends about z; spine and head keep their shape; shoulders move freely.
    """
    name = skeleton.JOINT_NAMES[joint]
    if any(f in name for f in skeleton.FINGERS if f != "thumb"):
        k = int(name[-1])
        end = joints_rest[joint + 1] if k < 3 else 2 * joints_rest[joint] - joints_rest[
            skeleton.PARENTS[joint]]
        twist = (end - joints_rest[joint]) / np.linalg.norm(end - joints_rest[joint])
        flex = np.cross(twist, [0.0, -1.0, 0.0])  # the palm faces -Y in the rest pose
        flex /= np.linalg.norm(flex)
        axes = np.stack([twist, np.cross(flex, twist), flex])
        if k == 1:
            return JointPrior(axes, np.array([300.0, 30.0, 10.0]), np.array([0.17, 0.35, 1.0]))
        return JointPrior(axes, np.array([300.0, 300.0, 10.0]), np.array([0.17, 0.09, 1.0]))
    if "thumb" in name:
        return JointPrior(np.eye(3), np.full(3, 30.0), np.full(3, 0.8))
    if name.startswith(("spine", "neck", "head")):
        w = (300.0, 300.0, 300.0)
    else:
        w = {"collar": (30.0, 30.0, 30.0), "shoulder": (3.0, 3.0, 3.0),
             "elbow": (3.0, 1.0, 100.0), "wrist": (3.0, 10.0, 3.0), "hip": (20.0, 20.0, 20.0),
             "knee": (20.0, 200.0, 200.0), "ankle": (20.0, 20.0, 20.0),
             "foot": (50.0, 50.0, 50.0)}[name.split("_", 1)[1]]
    return JointPrior(np.eye(3), np.array(w), np.full(3, _FREE))


def joint_prior_cost(rest: torch.Tensor, local: torch.Tensor, joints: Sequence[int],
                     joints_rest: np.ndarray) -> torch.Tensor:
    """Sum of `joint_prior` costs of `local` rotations against `rest`, over `joints`."""
    key = (tuple(joints), joints_rest.tobytes(), local.dtype, local.device)
    if key not in _PRIOR_TENSORS:
        priors = [joint_prior(joints_rest, j) for j in joints]
        like = dict(dtype=local.dtype, device=local.device)
        _PRIOR_TENSORS[key] = tuple(torch.as_tensor(np.stack([getattr(p, f) for p in priors]),
                                                    **like) for f in ("axes", "weight", "limit"))
    axes, weight, limit = _PRIOR_TENSORS[key]
    c = (axes @ delta_vectors(rest, local, joints)[..., None])[..., 0]
    return (weight * c**2).sum() + LIMIT_WEIGHT * (torch.relu(c.abs() - limit) ** 2).sum()


# ---- costs and solver settings ---------------------------------------------------------------


_flush_depth = 0


@contextmanager
def flush_subnormals() -> Iterator[None]:
    """Flush subnormal floats to zero while solving (nestable).

    Adam's second moments decay into subnormals, and x86 CPUs handle those ~100x slower.
    """
    global _flush_depth
    if _flush_depth == 0:
        torch.set_flush_denormal(True)
    _flush_depth += 1
    try:
        yield
    finally:
        _flush_depth -= 1
        if _flush_depth == 0:
            torch.set_flush_denormal(False)


def hinge_mm(x_m: torch.Tensor) -> torch.Tensor:
    """Squared violation in mm² of a constraint `x_m >= 0` given in metres."""
    return torch.relu(-x_m * 1000.0) ** 2


class Continuity(NamedTuple):
    """Which neighbouring frames belong to the same clip (smoothness never crosses clips)."""

    velocity: torch.Tensor  # (T-1,) float: frames t, t+1 in one clip
    acceleration: torch.Tensor  # (T-2,) float: frames t, t+1, t+2 in one clip

    @classmethod
    def of(cls, lengths: Sequence[int], dtype: torch.dtype, device: torch.device | str
           ) -> Continuity:
        clip = torch.repeat_interleave(torch.arange(len(lengths), device=device),
                                       torch.as_tensor(list(lengths), device=device))
        return cls((clip[1:] == clip[:-1]).to(dtype), (clip[2:] == clip[:-2]).to(dtype))


def smooth(x: torch.Tensor, w_vel: float, w_acc: float, scale: float | None = None,
           cont: Continuity | None = None) -> torch.Tensor:
    """Velocity and acceleration penalty of x (T, ..., 3) along time.

    With `scale`, the acceleration cost is robust (Charbonnier): quadratic below `scale`, linear
    above it, so that jitter is smoothed while the quick moves of a shift or a string crossing
    still happen within a frame or two. `cont` masks out the steps between clips.
    """
    if x.shape[0] < 2:
        return x.new_zeros(())
    vel = ((x[1:] - x[:-1]) ** 2).reshape(x.shape[0] - 1, -1).sum(-1)
    if cont is not None:
        vel = vel * cont.velocity
    cost = w_vel * vel.sum()
    if x.shape[0] > 2:
        acc = ((x[2:] - 2 * x[1:-1] + x[:-2]) ** 2).sum(-1)
        if scale is not None:
            acc = 2 * scale**2 * (torch.sqrt(1 + acc / scale**2) - 1)
        acc = acc.reshape(x.shape[0] - 2, -1).sum(-1)
        if cont is not None:
            acc = acc * cont.acceleration
        cost = cost + w_acc * acc.sum()
    return cost
