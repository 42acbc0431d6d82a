"""Pose the MuJoCo scene from a motion: qpos only (free root, ball joints, wxyz quaternions).

The bow hangs on the right hand: its free joint is placed at the FK frog with its x axis along
`bow_dir`, so MuJoCo and the torch FK agree on frog and tip by construction of the same numbers.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import mujoco
import numpy as np
import torch

from elgar_phys.geometry import skeleton
from elgar_phys.geometry.bow import bow_frame
from elgar_phys.geometry.cello import CelloGeometry, default_cello
from elgar_phys.geometry.kinematics import BodyModel, FKResult
from elgar_phys.geometry.rotations import matrix_to_quaternion
from elgar_phys.motion.file import Motion
from elgar_phys.scene.mjcf import BODY_PREFIX, BOW_PREFIX, SceneConfig, build_scene

# Where the bow waits when a motion has none: under the floor, out of every camera and contact.
PARKED_BOW_POS = np.array([0.0, 0.0, -5.0])


def model_from_files(files: dict[str, str]) -> mujoco.MjModel:
    assets = {name: text.encode() for name, text in files.items() if name != "scene.xml"}
    return mujoco.MjModel.from_xml_string(files["scene.xml"], assets=assets)


@lru_cache(maxsize=4)
def _scene_model(betas: tuple[float, ...], smplx_model_dir: str | None) -> mujoco.MjModel:
    return model_from_files(build_scene(SceneConfig(betas=betas,
                                                    smplx_model_dir=smplx_model_dir)))


def scene_model(betas: np.ndarray | None = None, smplx_model_dir: str | None = None
                ) -> mujoco.MjModel:
    """The scene for a body shape (default: SPD-GEN's average body), built from the definitions."""
    b = skeleton.BodyConfig().betas if betas is None else tuple(float(v) for v in betas)
    return _scene_model(tuple(round(v, 10) for v in b), smplx_model_dir)


def load_committed_scene(mjcf_dir: str | Path) -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_path(str(Path(mjcf_dir) / "scene.xml"))


@dataclass
class QposLayout:
    """qpos addresses of the body joints (by SMPL-X joint index) and of the bow's free joint."""

    joint_adr: np.ndarray  # (55,) start of each joint's qpos block
    bow_adr: int
    nq: int

    @classmethod
    def of(cls, model: mujoco.MjModel) -> QposLayout:
        adr = np.array([
            model.jnt_qposadr[model.joint(BODY_PREFIX + n).id] for n in skeleton.JOINT_NAMES
        ])
        return cls(adr, int(model.jnt_qposadr[model.joint(BOW_PREFIX + "bow").id]), model.nq)


def motion_qpos(motion: Motion, model: mujoco.MjModel, body: BodyModel | None = None,
                cello: CelloGeometry | None = None, smplx_model_dir: str | None = None,
                fk: FKResult | None = None) -> np.ndarray:
    """(T, nq) qpos for every frame of `motion` (`fk`: its FK, if already computed)."""
    layout = QposLayout.of(model)
    body = body or BodyModel.from_betas(motion.betas, smplx_model_dir, dtype=torch.float64)
    cello = cello or default_cello()
    rot = motion.rotation_matrices(torch.float64)
    trans = torch.as_tensor(motion.trans, dtype=torch.float64)
    if fk is None:
        with torch.no_grad():
            fk = body(rot, trans)
    quats = matrix_to_quaternion(rot).numpy()  # (T, 55, 4) wxyz
    t = motion.num_frames
    qpos = np.zeros((t, layout.nq))
    root = layout.joint_adr[0]
    qpos[:, root:root + 3] = body.joints_rest_np[0] + motion.trans
    for j in range(skeleton.NUM_JOINTS):
        a = layout.joint_adr[j] + (3 if j == 0 else 0)
        qpos[:, a:a + 4] = quats[:, j]
    b = layout.bow_adr
    if motion.bow_dir is None:
        qpos[:, b:b + 3] = PARKED_BOW_POS
        qpos[:, b + 3] = 1.0
    else:
        frame = bow_frame(motion.bow_dir, cello.bow_stick_side)
        qpos[:, b:b + 3] = fk.frog.numpy()
        qpos[:, b + 3:b + 7] = matrix_to_quaternion(torch.as_tensor(frame)).numpy()
    return qpos


class ScenePoser:
    """Writes one frame of qpos and runs MuJoCo's kinematics (and collision, if asked)."""

    def __init__(self, model: mujoco.MjModel):
        self.model = model
        self.data = mujoco.MjData(model)

    def set_qpos(self, qpos: np.ndarray, collide: bool = False) -> mujoco.MjData:
        self.data.qpos[:] = qpos
        mujoco.mj_kinematics(self.model, self.data)
        if collide:  # contacts only: no dynamics, no constraint solve
            mujoco.mj_collision(self.model, self.data)
        return self.data
