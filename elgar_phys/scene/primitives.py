"""World-space collision primitives of a posed performance: body capsules, palm boxes, bow.

This is where FK output becomes geometry for the distance queries. It is written in torch so
the same function serves the check (converted to numpy) and refinement (differentiated).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import torch

from elgar_phys.geometry import skeleton
from elgar_phys.geometry.bow import BowGeometry, bow_frame, bow_segments
from elgar_phys.geometry.kinematics import BodyModel, FKResult


@dataclass(frozen=True)
class PrimitiveLayout:
    """Names and static data of the primitives, in the order of the posed arrays."""

    capsule_names: tuple[str, ...]
    capsule_groups: tuple[str, ...]  # torso, arm, hand, leg, foot, head
    capsule_joint: np.ndarray  # (C,) joint each capsule is fixed to
    capsule_start: np.ndarray  # (C, 3) in the joint's rest frame
    capsule_end: np.ndarray  # (C, 3)
    capsule_radius: np.ndarray  # (C,)
    palm_joint: np.ndarray  # (2,) left, right wrist
    palm_points_local: np.ndarray  # (2, P, 3) box surface samples in the wrist frame
    bow_names: tuple[str, ...]
    bow_start: np.ndarray  # (S, 3) in the bow frame
    bow_end: np.ndarray
    bow_radius: np.ndarray

    def capsules(self, *, groups: tuple[str, ...] = (), side: str | None = None,
                 exclude: tuple[str, ...] = ()) -> np.ndarray:
        """Indices of capsules in `groups` (all if empty), on `side` ('left'/'right')."""
        idx = []
        for i, (name, group) in enumerate(zip(self.capsule_names, self.capsule_groups,
                                              strict=True)):
            if groups and group not in groups:
                continue
            if side is not None and not name.startswith(side + "_"):
                continue
            if any(name.startswith(e) for e in exclude):
                continue
            idx.append(i)
        return np.asarray(idx, dtype=np.int64)


def _box_surface_points(center: np.ndarray, half: np.ndarray, n: int = 3) -> np.ndarray:
    """Points on a box surface: an n×n grid on each face (corners and edges included)."""
    g = np.linspace(-1.0, 1.0, n)
    pts = []
    for axis in range(3):
        others = [a for a in range(3) if a != axis]
        for sign in (-1.0, 1.0):
            for u in g:
                for v in g:
                    p = np.zeros(3)
                    p[axis] = sign
                    p[others[0]], p[others[1]] = u, v
                    pts.append(p)
    return np.unique(np.round(np.asarray(pts), 9), axis=0) * half + center


@lru_cache(maxsize=8)
def _layout(joints_key: bytes, bow: BowGeometry) -> PrimitiveLayout:
    joints = np.frombuffer(joints_key).reshape(skeleton.NUM_JOINTS, 3)
    caps, boxes = skeleton.collision_shapes(joints)
    segs = bow_segments(bow)
    palms = sorted(boxes, key=lambda b: b.name)  # left_palm, right_palm
    return PrimitiveLayout(
        capsule_names=tuple(c.name for c in caps),
        capsule_groups=tuple(c.group for c in caps),
        capsule_joint=np.array([c.body for c in caps]),
        capsule_start=np.array([c.start for c in caps]),
        capsule_end=np.array([c.end for c in caps]),
        capsule_radius=np.array([c.radius for c in caps]),
        palm_joint=np.array([b.body for b in palms]),
        palm_points_local=np.stack([
            _box_surface_points(np.array(b.center), np.array(b.half_size)) for b in palms
        ]),
        bow_names=tuple(s.name for s in segs),
        bow_start=np.array([s.start for s in segs]),
        bow_end=np.array([s.end for s in segs]),
        bow_radius=np.array([s.radius for s in segs]),
    )


def primitive_layout(body: BodyModel) -> PrimitiveLayout:
    return _layout(np.ascontiguousarray(body.joints_rest_np, dtype=np.float64).tobytes(),
                   body.bow)


@dataclass
class PosedPrimitives:
    capsule_a: torch.Tensor  # (T, C, 3)
    capsule_b: torch.Tensor  # (T, C, 3)
    palm_points: torch.Tensor  # (T, 2, P, 3)
    bow_a: torch.Tensor | None  # (T, S, 3), None without a bow
    bow_b: torch.Tensor | None


def _rigid(fk: FKResult, joint: np.ndarray, local: np.ndarray) -> torch.Tensor:
    """World points of `local` (..., 3) fixed to joints `joint`: p_j + R_j · local."""
    j = torch.as_tensor(joint)
    loc = torch.as_tensor(local, dtype=fk.joints.dtype, device=fk.joints.device)
    R = fk.rotations[..., j, :, :]
    p = fk.joints[..., j, :]
    if loc.ndim == 3:  # (J, P, 3)
        return p[..., None, :] + torch.einsum("...jab,jpb->...jpa", R, loc)
    return p + torch.einsum("...jab,jb->...ja", R, loc)


def bow_rotation(bow_dir: torch.Tensor, up_hint: np.ndarray) -> torch.Tensor:
    """Torch twin of `bow.bow_frame` (x along the bow, z toward the stick), differentiable."""
    x = bow_dir / bow_dir.norm(dim=-1, keepdim=True)
    hint = torch.as_tensor(up_hint, dtype=x.dtype, device=x.device).expand_as(x)
    z = hint - (hint * x).sum(-1, keepdim=True) * x
    z = z / z.norm(dim=-1, keepdim=True).clamp_min(1e-9)
    y = torch.cross(z, x, dim=-1)
    return torch.stack([x, y, z], -1)


def pose_primitives(fk: FKResult, layout: PrimitiveLayout, bow_dir: torch.Tensor | None,
                    up_hint: np.ndarray) -> PosedPrimitives:
    cap_a = _rigid(fk, layout.capsule_joint, layout.capsule_start)
    cap_b = _rigid(fk, layout.capsule_joint, layout.capsule_end)
    palms = _rigid(fk, layout.palm_joint, layout.palm_points_local)
    bow_a = bow_b = None
    if bow_dir is not None:
        if torch.is_grad_enabled() and bow_dir.requires_grad:
            R = bow_rotation(bow_dir.to(fk.frog.dtype), up_hint)
        else:  # the numpy definition, with its fallbacks for a bow parallel to the hint
            R = torch.as_tensor(bow_frame(bow_dir.detach().cpu().numpy(), up_hint),
                                dtype=fk.frog.dtype, device=fk.frog.device)
        start = torch.as_tensor(layout.bow_start, dtype=R.dtype, device=R.device)
        end = torch.as_tensor(layout.bow_end, dtype=R.dtype, device=R.device)
        bow_a = fk.frog[..., None, :] + torch.einsum("...ab,sb->...sa", R, start)
        bow_b = fk.frog[..., None, :] + torch.einsum("...ab,sb->...sa", R, end)
    return PosedPrimitives(cap_a, cap_b, palms, bow_a, bow_b)
