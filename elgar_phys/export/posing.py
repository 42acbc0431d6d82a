"""A motion posed by the project's FK for the exporters, in the axes a format wants.

Every writer animates the same things: the local SMPL-X joint rotations (the root's in the
format's world axes), the pelvis, the world joints, the frog and the bow frame (x frog→tip along
the hair, z toward the stick). One function computes them, so the formats cannot drift apart.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from elgar_phys.geometry.bow import BowGeometry, bow_frame
from elgar_phys.geometry.cello import CelloGeometry, default_cello
from elgar_phys.geometry.kinematics import BodyModel
from elgar_phys.motion.file import Motion

# Project world (+Z up) -> a +Y-up format: (x, y, z) -> (x, z, -y), a -90° turn about x.
Z_UP_TO_Y_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
Z_UP = np.eye(3)


@dataclass(frozen=True)
class PosedMotion:
    """What an export animates, in the format's axes (`axes` @ project world)."""

    rest: np.ndarray  # (55, 3) rest joints, SMPL-X canonical frame (+Y up, +Z forward)
    local: np.ndarray  # (T, 55, 3, 3) local joint rotations, the root's in the format's axes
    root: np.ndarray  # (T, 3) pelvis position
    joints: np.ndarray  # (T, 55, 3) world joint positions
    world_rotations: np.ndarray  # (T, 55, 3, 3) world orientation of each joint's frame
    frog: np.ndarray  # (T, 3)
    bow: np.ndarray | None  # (T, 3, 3) bow frame, None without a bow
    bow_length: float  # frog→tip, m


def pose_for_export(motion: Motion, cello: CelloGeometry | None = None,
                    bow: BowGeometry | None = None, axes: np.ndarray = Z_UP_TO_Y_UP
                    ) -> PosedMotion:
    """Pose `motion` (its betas' skeleton, float64) and express it in `axes`."""
    cello = cello or default_cello()
    body = BodyModel.from_betas(motion.betas, bow=bow, dtype=torch.float64)
    local = motion.rotation_matrices(torch.float64)
    with torch.no_grad():
        fk = body(local, torch.as_tensor(motion.trans, dtype=torch.float64))
    C = np.asarray(axes, dtype=np.float64)
    local = local.numpy().copy()
    local[:, 0] = C @ local[:, 0]
    frame = None
    if motion.bow_dir is not None:
        frame = C @ bow_frame(motion.bow_dir, cello.bow_stick_side)
    return PosedMotion(rest=body.joints_rest_np, local=local,
                       root=fk.joints[:, 0].numpy() @ C.T, joints=fk.joints.numpy() @ C.T,
                       world_rotations=C @ fk.rotations.numpy(),
                       frog=fk.frog.numpy() @ C.T, bow=frame, bow_length=body.bow.length)
