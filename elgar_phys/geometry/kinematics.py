"""Batched, differentiable forward kinematics of the performer and the bow (torch).

SMPL-X convention: the root rotates about the pelvis joint, and `trans` moves the whole body,
so the world pelvis is `J_pelvis + trans`. Works for any leading batch shape, on CPU and CUDA,
in float32 and float64.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from elgar_phys.geometry import skeleton
from elgar_phys.geometry.bow import BowGeometry
from elgar_phys.geometry.rotations import axis_angle_to_matrix


@dataclass
class FKResult:
    joints: torch.Tensor  # (..., 55, 3) world positions
    rotations: torch.Tensor  # (..., 55, 3, 3) world orientation of each joint frame
    fingertips: torch.Tensor  # (..., 10, 3) left index..thumb, right index..thumb
    frog: torch.Tensor  # (..., 3)
    tip: torch.Tensor | None  # (..., 3), None without a bow direction


@dataclass(frozen=True)
class _Level:
    joints: torch.Tensor  # joints at this depth of the tree
    parent_slots: torch.Tensor  # each one's parent, as an index into the level above


def _levels(parents: tuple[int, ...], device: torch.device) -> list[_Level]:
    depth = [0] * len(parents)
    for j, p in enumerate(parents):  # parents precede their children
        depth[j] = 0 if p < 0 else depth[p] + 1
    levels: list[_Level] = []
    above: list[int] = []
    for d in range(max(depth) + 1):
        joints = [j for j in range(len(parents)) if depth[j] == d]
        slots = [above.index(parents[j]) for j in joints] if d else [0]
        levels.append(_Level(torch.tensor(joints, device=device),
                             torch.tensor(slots, device=device)))
        above = joints
    if len(levels[0].joints) != 1:
        raise ValueError("the skeleton must have one root")
    return levels


class BodyModel:
    """Rest skeleton of one body shape, ready for FK on a given dtype and device."""

    def __init__(self, joints_rest: np.ndarray | None = None, bow: BowGeometry | None = None,
                 dtype: torch.dtype = torch.float32, device: torch.device | str = "cpu"):
        J = skeleton.rest_joints() if joints_rest is None else np.asarray(joints_rest)
        self.joints_rest_np = J
        self.bow = bow or BowGeometry()
        self.dtype, self.device = dtype, torch.device(device)
        parents = np.asarray(skeleton.PARENTS)
        offsets = J - np.where(parents[:, None] >= 0, J[np.maximum(parents, 0)], 0.0)
        self.parents = skeleton.PARENTS
        self.levels = _levels(self.parents, self.device)
        self.levels_order = torch.cat([level.joints for level in self.levels])
        self.levels_inverse = torch.argsort(self.levels_order)
        self.level_sizes = [len(level.joints) for level in self.levels]
        self.offsets = torch.as_tensor(offsets, dtype=dtype, device=self.device)
        self.level_offsets = [self.offsets[level.joints][..., None] for level in self.levels]
        self.tip_offsets = torch.as_tensor(skeleton.fingertip_offsets(J), dtype=dtype,
                                           device=self.device)
        self.tip_parents = torch.as_tensor(skeleton.FINGERTIP_PARENTS, device=self.device)
        self.frog_joints = torch.as_tensor(skeleton.FROG_JOINTS, device=self.device)

    @classmethod
    def from_betas(cls, betas: np.ndarray | None = None, smplx_model_dir: str | None = None,
                   **kwargs) -> BodyModel:
        return cls(skeleton.rest_joints(betas, smplx_model_dir), **kwargs)

    def to(self, dtype: torch.dtype | None = None, device: torch.device | str | None = None
           ) -> BodyModel:
        return BodyModel(self.joints_rest_np, self.bow, dtype or self.dtype, device or self.device)

    def forward(self, rotations: torch.Tensor, trans: torch.Tensor,
                bow_dir: torch.Tensor | None = None) -> FKResult:
        """FK from local joint rotations (..., 55, 3, 3) or axis-angle (..., 55, 3)."""
        if rotations.shape[-1] == 3 and rotations.shape[-2] == skeleton.NUM_JOINTS:
            rotations = axis_angle_to_matrix(rotations)
        rotations = rotations.to(self.dtype)
        trans = trans.to(self.dtype)
        # One batched product per depth of the tree (13 for SMPL-X) instead of one per joint:
        # at a few hundred frames the per-operation overhead, forward and backward, dominates
        # (and index_select's backward, a scatter-add, costs less than fancy indexing's).
        jd = rotations.dim() - 3  # the joint dimension
        local = torch.index_select(rotations, jd, self.levels_order).split(self.level_sizes, jd)
        glob_r = [local[0]]
        glob_p = [self.level_offsets[0][..., 0] + trans[..., None, :]]
        for level, rot, offsets in zip(self.levels[1:], local[1:], self.level_offsets[1:],
                                       strict=True):
            parent_r = torch.index_select(glob_r[-1], jd, level.parent_slots)
            glob_r.append(parent_r @ rot)
            glob_p.append(torch.index_select(glob_p[-1], jd, level.parent_slots)
                          + (parent_r @ offsets)[..., 0])
        R = torch.index_select(torch.cat(glob_r, jd), jd, self.levels_inverse)
        P = torch.index_select(torch.cat(glob_p, jd), jd, self.levels_inverse)
        tips = P[..., self.tip_parents, :] + (
            R[..., self.tip_parents, :, :] @ self.tip_offsets[:, :, None]
        )[..., 0]
        frog = P[..., self.frog_joints, :].mean(-2)
        tip = None
        if bow_dir is not None:
            d = bow_dir.to(self.dtype)
            tip = frog + self.bow.length * d / d.norm(dim=-1, keepdim=True)
        return FKResult(joints=P, rotations=R, fingertips=tips, frog=frog, tip=tip)

    __call__ = forward

    def forward_joint_by_joint(self, rotations: torch.Tensor, trans: torch.Tensor
                               ) -> tuple[torch.Tensor, torch.Tensor]:
        """(world rotations, world positions) of local rotations (..., 55, 3, 3), one joint at
        a time down the tree: the plain definition `forward` is tested and timed against."""
        glob_r: list[torch.Tensor] = []
        glob_p: list[torch.Tensor] = []
        for j, parent in enumerate(self.parents):
            if parent < 0:
                glob_r.append(rotations[..., j, :, :])
                glob_p.append(self.offsets[j] + trans)
            else:
                glob_r.append(glob_r[parent] @ rotations[..., j, :, :])
                glob_p.append(glob_p[parent] + (glob_r[parent] @ self.offsets[j][:, None])[..., 0])
        return torch.stack(glob_r, -3), torch.stack(glob_p, -2)
