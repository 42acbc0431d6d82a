"""Batched, differentiable forward kinematics of the performer and the bow (torch).

SMPL-X convention: the root rotates about the pelvis joint, and `trans` moves the whole body,
so the world pelvis is `J_pelvis + trans`. Works for any leading batch shape, on CPU and CUDA,
in float32 and float64.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from elgar_phys import skeleton
from elgar_phys.bow import BowGeometry
from elgar_phys.rotations import axis_angle_to_matrix


@dataclass
class FKResult:
    joints: torch.Tensor  # (..., 55, 3) world positions
    rotations: torch.Tensor  # (..., 55, 3, 3) world orientation of each joint frame
    fingertips: torch.Tensor  # (..., 10, 3) left index..thumb, right index..thumb
    frog: torch.Tensor  # (..., 3)
    tip: torch.Tensor | None  # (..., 3), None without a bow direction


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
        self.offsets = torch.as_tensor(offsets, dtype=dtype, device=self.device)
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
        glob_r: list[torch.Tensor] = []
        glob_p: list[torch.Tensor] = []
        for j, parent in enumerate(self.parents):
            if parent < 0:
                glob_r.append(rotations[..., j, :, :])
                glob_p.append(self.offsets[j] + trans)
            else:
                glob_r.append(glob_r[parent] @ rotations[..., j, :, :])
                glob_p.append(glob_p[parent] + (glob_r[parent] @ self.offsets[j][:, None])[..., 0])
        R = torch.stack(glob_r, -3)
        P = torch.stack(glob_p, -2)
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
