"""AMASS SMPL-X files both ways: read at their own rate, written in the keys AMASS tools and the
SMPL-X Blender add-on read, split pose keys checked against `poses`."""

from __future__ import annotations

import numpy as np
import pytest

from elgar_phys.motion.file import Motion, MotionError, demo_motion_path, load_motion, save_motion


def _amass_arrays(t: int = 240, fps: float = 120.0) -> dict[str, np.ndarray]:
    """An AMASS SMPL-X style archive: float64 poses and their split keys, 16 betas, extras."""
    rng = np.random.default_rng(3)
    poses = rng.normal(0.0, 0.2, (t, 165))
    return {
        "gender": np.asarray("female"), "surface_model_type": np.asarray("smplx"),
        "mocap_frame_rate": np.asarray(fps), "mocap_time_length": np.asarray(t / fps),
        "trans": rng.normal(0.0, 0.1, (t, 3)), "poses": poses, "betas": rng.normal(0, 1, 16),
        "num_betas": np.asarray(16), "root_orient": poses[:, :3], "pose_body": poses[:, 3:66],
        "pose_jaw": poses[:, 66:69], "pose_eye": poses[:, 69:75], "pose_hand": poses[:, 75:],
        "markers_latent": rng.normal(size=(89, 3)),
    }


def test_amass_120hz_file_loads_at_120hz(tmp_path):
    arrays = _amass_arrays()
    path = tmp_path / "amass.npz"
    np.savez(path, **arrays)
    m = load_motion(path)
    assert m.fps == 120.0
    assert m.num_frames == 240 and m.duration_s == pytest.approx(2.0)
    assert m.gender == "female"
    np.testing.assert_allclose(m.poses, arrays["poses"])
    np.testing.assert_allclose(m.betas, arrays["betas"][:10])
    assert m.bow_dir is None


def _blender_addon_conventions(path) -> None:
    """What the SMPL-X Blender add-on's AMASS import takes from an npz (np.load without
    pickles): `trans`, `gender`, `mocap_frame_rate` (or `mocap_framerate`), `betas` and
    `poses` must all be present; the rate is cast with int(), the gender is one of its three
    models, `poses` is reshaped to (55, 3) per frame in SMPL-X joint order."""
    with np.load(path, allow_pickle=False) as data:
        keys = set(data.files)
        assert {"trans", "gender", "mocap_frame_rate", "betas", "poses"} <= keys
        t = data["poses"].shape[0]
        assert data["poses"].shape == (t, 165) and data["poses"].dtype.kind == "f"
        assert data["trans"].shape == (t, 3)
        assert data["betas"].ndim == 1 and data["betas"].shape[0] >= 10
        assert str(data["gender"]) in ("female", "male", "neutral")
        assert data["mocap_frame_rate"].shape == ()
        assert int(data["mocap_frame_rate"]) == float(data["mocap_frame_rate"])
        assert data["poses"][0].reshape(-1, 3).shape == (55, 3)
        # AMASS SMPL-X's own keys beside them
        assert str(data["surface_model_type"]) == "smplx"
        widths = {"root_orient": 3, "pose_body": 63, "pose_jaw": 3, "pose_eye": 6,
                  "pose_hand": 90}
        for key, width in widths.items():
            assert data[key].shape == (t, width), key
        joined = np.concatenate([data[k] for k in widths], axis=1)
        np.testing.assert_array_equal(joined, data["poses"])


@pytest.mark.parametrize("fps", [30.0, 120.0])
def test_written_file_has_amass_and_blender_addon_keys(tmp_path, fps):
    rng = np.random.default_rng(5)
    t = 12
    m = Motion(poses=rng.normal(0, 0.3, (t, 165)), trans=rng.normal(0, 0.1, (t, 3)),
               betas=rng.normal(0, 1, 10), fps=fps, gender="male",
               bow_dir=rng.normal(size=(t, 3)))
    path = save_motion(m, tmp_path / "out.npz")
    _blender_addon_conventions(path)
    with np.load(path, allow_pickle=False) as data:
        assert float(data["mocap_frame_rate"]) == fps
        assert str(data["gender"]) == "male"
    back = load_motion(path)
    assert back.fps == fps and back.gender == "male"
    np.testing.assert_allclose(back.poses, m.poses, atol=1e-6)


def test_demo_rewritten_has_blender_addon_keys(tmp_path):
    path = save_motion(load_motion(demo_motion_path()), tmp_path / "demo.npz")
    _blender_addon_conventions(path)


@pytest.mark.parametrize("key", ["root_orient", "pose_body", "pose_jaw", "pose_eye",
                                 "pose_hand"])
def test_disagreeing_split_key_is_refused(tmp_path, key):
    arrays = _amass_arrays(t=20)
    arrays[key] = arrays[key].copy()
    arrays[key][7, -1] += 0.01
    path = tmp_path / "bad.npz"
    np.savez(path, **arrays)
    with pytest.raises(MotionError, match=rf"'{key}' disagrees with 'poses' .*frame 7"):
        load_motion(path)


def test_split_key_of_wrong_width_is_refused(tmp_path):
    arrays = _amass_arrays(t=20)
    arrays["pose_hand"] = arrays["pose_hand"][:, :45]  # one hand only
    path = tmp_path / "bad.npz"
    np.savez(path, **arrays)
    with pytest.raises(MotionError, match="pose_hand"):
        load_motion(path)


def test_other_surface_model_is_refused(tmp_path):
    arrays = _amass_arrays(t=20)
    arrays["surface_model_type"] = np.asarray("smplh")
    path = tmp_path / "smplh.npz"
    np.savez(path, **arrays)
    with pytest.raises(MotionError, match="surface_model_type"):
        load_motion(path)


def test_old_files_without_split_keys_still_load(tmp_path):
    arrays = _amass_arrays(t=20, fps=60.0)
    old = {k: arrays[k] for k in ("poses", "trans", "betas", "gender")}
    path = tmp_path / "old.npz"
    np.savez(path, mocap_framerate=np.asarray(60.0), **old)
    assert load_motion(path).fps == 60.0
    np.savez(path, fps=np.asarray(24.0), **old)
    assert load_motion(path).fps == 24.0


def test_real_sample_split_keys_agree(spd_dir):
    m = load_motion(spd_dir / "cello01_smplx.npz")
    assert m.num_frames == 659 and m.fps == 30.0


def test_nan_in_poses_is_named_before_the_split_keys(tmp_path):
    arrays = _amass_arrays(t=20)
    arrays["poses"] = arrays["poses"].copy()
    arrays["poses"][3, 10] = np.nan
    path = tmp_path / "nan.npz"
    np.savez(path, **arrays)
    with pytest.raises(MotionError, match="'poses' contains NaN"):
        load_motion(path)
