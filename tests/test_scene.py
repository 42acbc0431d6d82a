"""The MuJoCo scene: up to date with the definitions, and posed exactly like the torch FK."""

from pathlib import Path

import mujoco
import numpy as np
import pytest
import torch

from elgar_phys.geometry import skeleton
from elgar_phys.geometry.cello import STRING_NAMES, default_cello
from elgar_phys.geometry.kinematics import BodyModel
from elgar_phys.motion.file import Motion, load_motion
from elgar_phys.scene.mjcf import BODY_PREFIX, BOW_PREFIX, CELLO_PREFIX, build_scene
from elgar_phys.scene.pose import ScenePoser, load_committed_scene, motion_qpos, scene_model

MJCF = Path(__file__).resolve().parents[1] / "mjcf"


def _obj_vertices_and_face_count(text: str) -> tuple[np.ndarray, int]:
    """An OBJ's vertices in lexicographic order, and how many faces it has."""
    rows = [ln.split() for ln in text.splitlines()]
    v = np.array([list(map(float, r[1:4])) for r in rows if r and r[0] == "v"])
    v = v[np.lexsort(np.round(v, 6).T[::-1])]
    return v, sum(1 for r in rows if r and r[0] == "f")


def test_committed_mjcf_is_up_to_date():
    fresh = build_scene()
    committed = {str(p.relative_to(MJCF)) for p in MJCF.rglob("*") if p.is_file()}
    assert committed == set(fresh), "run: python scripts/build_mjcf.py"
    for name, text in fresh.items():
        old = (MJCF / name).read_text()
        if name.endswith(".obj"):
            # Same geometry, not the same text: float printing differs in the last digit across
            # machines, and qhull versions list a hull's vertices and faces in other orders.
            a, fa = _obj_vertices_and_face_count(old)
            b, fb = _obj_vertices_and_face_count(text)
            assert a.shape == b.shape and fa == fb, name
            assert np.allclose(a, b, atol=2e-8), name
        else:
            assert old == text, f"{name} is stale: run python scripts/build_mjcf.py"


def test_committed_scene_loads_and_matches_in_memory_build():
    committed = load_committed_scene(MJCF)
    fresh = scene_model()
    assert committed.nq == fresh.nq == 7 + 54 * 4 + 7
    assert committed.ngeom == fresh.ngeom
    for cam in ("front", "performer", "left_hand", "bow"):
        assert mujoco.mj_name2id(committed, mujoco.mjtObj.mjOBJ_CAMERA, cam) >= 0


def _compare(motion: Motion, atol: float = 1e-5) -> float:
    model = scene_model(motion.betas)
    qpos = motion_qpos(motion, model)
    fk = BodyModel.from_betas(motion.betas, dtype=torch.float64)(
        motion.rotation_matrices(), torch.as_tensor(motion.trans),
        None if motion.bow_dir is None else torch.as_tensor(motion.bow_dir))
    poser = ScenePoser(model)
    body_ids = [model.body(BODY_PREFIX + n).id for n in skeleton.JOINT_NAMES]
    tip_ids = [model.site(BODY_PREFIX + n).id for n in skeleton.FINGERTIP_NAMES]
    worst = 0.0
    for t in range(motion.num_frames):
        d = poser.set_qpos(qpos[t])
        errs = [np.abs(d.xpos[body_ids] - fk.joints[t].numpy()).max(),
                np.abs(d.site_xpos[tip_ids] - fk.fingertips[t].numpy()).max()]
        if motion.bow_dir is not None:
            errs.append(np.abs(d.site(BOW_PREFIX + "frog").xpos - fk.frog[t].numpy()).max())
            errs.append(np.abs(d.site(BOW_PREFIX + "tip").xpos - fk.tip[t].numpy()).max())
        worst = max(worst, *errs)
    assert worst <= atol, worst
    return worst


def test_mujoco_equals_fk_on_random_poses():
    rng = np.random.default_rng(1)
    t = 20
    m = Motion(poses=rng.normal(0, 0.5, (t, 165)), trans=rng.normal(0, 0.2, (t, 3)),
               betas=np.asarray(skeleton.BodyConfig().betas), bow_dir=rng.normal(size=(t, 3)))
    _compare(m)


def test_mujoco_equals_fk_for_another_body_shape():
    rng = np.random.default_rng(2)
    t = 5
    m = Motion(poses=rng.normal(0, 0.5, (t, 165)), trans=np.zeros((t, 3)),
               betas=rng.normal(0, 1.0, 10), bow_dir=rng.normal(size=(t, 3)))
    _compare(m)


def test_mujoco_equals_fk_on_the_real_sample(spd_dir):
    m = load_motion(spd_dir / "cello01_smplx.npz",
                    bow=spd_dir / "cello01_bow_contact_instrument_frame.npz")
    worst = _compare(m.slice(0, m.num_frames))
    print(f"\nreal sample: max |MuJoCo − FK| = {worst * 1e3:.2e} mm over {m.num_frames} frames")


def test_strings_in_the_scene_are_the_definition():
    cello = default_cello()
    model = scene_model()
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    for s, name in enumerate(STRING_NAMES):
        np.testing.assert_allclose(data.site(f"{CELLO_PREFIX}nut_{name}").xpos, cello.nut[s],
                                   atol=1e-8)
        np.testing.assert_allclose(data.site(f"{CELLO_PREFIX}bridge_{name}").xpos,
                                   cello.bridge[s], atol=1e-8)
        g = model.geom(f"{CELLO_PREFIX}string_{name}")
        assert g.size[0] == pytest.approx(cello.string_diameter_m[s] / 2)
        assert 2 * g.size[1] == pytest.approx(cello.string_length[s], abs=1e-7)
