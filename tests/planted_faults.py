"""Shared by the fault tests: the demo posed by FK, copies of motions, planted musical faults."""

from __future__ import annotations

import numpy as np
import torch

from elgar_phys.geometry.cello import default_cello
from elgar_phys.geometry.kinematics import BodyModel
from elgar_phys.motion.file import Motion
from elgar_phys.scene.primitives import pose_primitives, primitive_layout

GEOM = default_cello()
D = 2  # the D string


def pose_motion(m: Motion):
    """(body model, FK, primitive layout, posed primitives) of a motion, float64."""
    body = BodyModel.from_betas(m.betas, dtype=torch.float64)
    with torch.no_grad():
        fk = body(m.rotation_matrices(), torch.as_tensor(m.trans), torch.as_tensor(m.bow_dir))
        layout = primitive_layout(body)
        bow = torch.as_tensor(m.bow_dir)
        primitives = pose_primitives(fk, layout, bow, GEOM.bow_stick_side)
    return body, fk, layout, primitives


def copy_motion(m: Motion, **changes) -> Motion:
    fields = dict(poses=m.poses.copy(), trans=m.trans.copy(), betas=m.betas, fps=m.fps,
                  bow_dir=m.bow_dir.copy(), contact_string=m.contact_string,
                  contact_fraction=m.contact_fraction)
    fields.update(changes)
    return Motion(**fields)


def plant_bow_on_the_g_string(m: Motion, frames: range) -> Motion:
    """D-string notes bowed on the G string: the hair aimed at it from the unmoved frog, where
    it met the D string (same distance from the bridge)."""
    _, fk, _, _ = pose_motion(m)
    bow_dir = m.bow_dir.copy()
    for f in frames:
        frog = fk.frog[f].numpy()
        tip = frog + 0.75 * bow_dir[f]
        along_d = GEOM.distance_to_string(np.linspace(frog, tip, 200))[:, D].argmin() / 199
        along = np.linalg.norm(frog + along_d * 0.75 * bow_dir[f] - GEOM.bridge[D])
        g_point = GEOM.bridge[1] + along * GEOM.string_direction[1]
        d = g_point - GEOM.axis_front * (GEOM.string_radius[1] + 0.001) - frog
        bow_dir[f] = d / np.linalg.norm(d)
    return copy_motion(m, bow_dir=bow_dir)
