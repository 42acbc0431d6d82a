"""Both engines measure one thing: a bow and a hand capsule planted through the C-bout and in
the free air of its recess read the same depth in the warp kernels and in MuJoCo's scene."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from elgar_phys.geometry.bow import BowGeometry, bow_segments
from elgar_phys.geometry.cello import default_cello
from elgar_phys.scene.pose import ScenePoser, scene_model
from elgar_phys.scene.queries import capsule_depth, cello_sdfs

GEOM = default_cello()
BF = GEOM.body_frame
WAIST_V = 0.53 * GEOM.body_length  # the C-bouts' narrowest point (cello._WAIST_FRACTION)


def _mujoco_depth(model, data, geom_name: str) -> float:
    """Deepest MuJoCo contact of one geom against the cello's parts (0 if none)."""
    gid = model.geom(geom_name).id
    depth = 0.0
    for c in range(data.ncon):
        g1, g2 = data.contact.geom[c]
        other = g2 if g1 == gid else g1 if g2 == gid else -1
        if other >= 0 and model.geom(other).name.startswith("cello/"):
            depth = max(depth, -float(data.contact.dist[c]))
    return depth


@pytest.fixture(scope="module")
def scene():
    model = scene_model()
    return model, ScenePoser(model)


def _place_bow(scene, frog: np.ndarray, direction: np.ndarray) -> mujoco.MjData:
    """Bow frog at `frog`, hair along `direction` (stick toward the cello's stick side)."""
    import torch

    from elgar_phys.geometry.bow import bow_frame
    from elgar_phys.geometry.rotations import matrix_to_quaternion

    model, poser = scene
    qpos = model.qpos0.copy()
    qpos[:3] = [0.0, 0.0, -5.0]  # the performer out of the way, under the floor
    adr = model.jnt_qposadr[model.joint("bow/bow").id]
    qpos[adr:adr + 3] = frog
    rot = bow_frame(direction, GEOM.bow_stick_side)
    qpos[adr + 3:adr + 7] = matrix_to_quaternion(torch.as_tensor(rot)).numpy()
    return poser.set_qpos(qpos, collide=True), rot


def _warp_hair_depth(frog, rot) -> float:
    hair = bow_segments(BowGeometry())[0]
    a = frog + rot @ np.asarray(hair.start)
    b = frog + rot @ np.asarray(hair.end)
    return float(capsule_depth(cello_sdfs(GEOM)["all"], a[None, None], b[None, None],
                               np.array([hair.radius]))[0, 0])


@pytest.mark.parametrize("inset_mm", [1.0, 2.0, 4.0])
def test_bow_through_the_c_bout(scene, inset_mm):
    """Hair along the long axis, across the rib at the waist: the same depth within 2 mm."""
    w = float(GEOM.body_half_width(WAIST_V))
    x = w - inset_mm * 1e-3
    frog = BF.to_world(x, WAIST_V - 0.05, 0.5 * GEOM.rib_height)
    tip = BF.to_world(x, WAIST_V + 0.05, 0.5 * GEOM.rib_height)
    d = (tip - frog) / np.linalg.norm(tip - frog)
    frog = frog - 0.3 * d  # the hair's middle at the waist
    data, rot = _place_bow(scene, frog, d)
    warp = _warp_hair_depth(frog, rot)
    mj = _mujoco_depth(scene[0], data, "bow/hair")
    assert warp > 0.5e-3
    assert abs(warp - mj) <= 2e-3, (warp, mj)


def test_bow_in_the_free_air_of_the_c_bout(scene):
    """Hair from the recess outward, its frog end 3 mm off the rib at the waist: inside the hull
    of a slab across the C-bout, outside the body: both engines see no contact."""
    w = float(GEOM.body_half_width(WAIST_V))
    frog = BF.to_world(w + 0.003, WAIST_V, 0.5 * GEOM.rib_height)
    data, rot = _place_bow(scene, frog, BF.side)
    assert 0.0 < -_warp_hair_depth(frog, rot) < 0.004
    assert _mujoco_depth(scene[0], data, "bow/hair") == 0.0
