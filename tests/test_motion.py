"""The motion file: round trips, the real sample, and every kind of bad input through the CLI."""

import pickle
import subprocess
import sys

import numpy as np
import pytest
import torch

from elgar_phys.motion.file import (
    MODEL_DIM,
    Motion,
    MotionError,
    from_model_vector,
    load_motion,
    save_motion,
    to_model_vector,
)


def _motion(t: int = 5, bow: bool = True) -> Motion:
    rng = np.random.default_rng(0)
    return Motion(poses=rng.normal(0, 0.3, (t, 165)), trans=rng.normal(0, 0.1, (t, 3)),
                  betas=rng.normal(0, 1, 10), fps=30.0,
                  bow_dir=rng.normal(size=(t, 3)) if bow else None)


def _write(path, **arrays):
    np.savez(path, **arrays)
    return path


def test_save_load_round_trip(tmp_path):
    m = _motion()
    m.f0 = np.linspace(0, 200, 5)
    m.contact_string = np.array([-1, 0, 1, 2, 3])
    path = save_motion(m, tmp_path / "m.npz")
    back = load_motion(path)
    np.testing.assert_allclose(back.poses, m.poses, atol=1e-6)
    np.testing.assert_allclose(back.bow_dir, m.bow_dir)
    np.testing.assert_array_equal(back.contact_string, m.contact_string)
    assert back.fps == 30.0
    with np.load(path, allow_pickle=False) as data:  # AMASS tools read these keys as is
        assert {"poses", "trans", "betas", "gender", "mocap_framerate", "pose_body",
                "pose_hand", "root_orient", "format", "format_version"} <= set(data.files)


def test_model_vector_round_trip():
    m = _motion()
    x = to_model_vector(m)
    assert x.shape == (5, MODEL_DIM) == (5, 309)
    back = from_model_vector(x, template=m)
    np.testing.assert_allclose(to_model_vector(back), x, atol=1e-9)
    np.testing.assert_allclose(back.poses[:, 3:66], m.poses[:, 3:66], atol=1e-9)


def test_model_vector_default_body_placement():
    x = torch.zeros(3, MODEL_DIM, dtype=torch.float64)
    x[:, :-3] = torch.tensor([1.0, 0, 0, 0, 1, 0]).repeat(51)
    x[:, -3:] = torch.tensor([1.0, 0, 0])
    m = from_model_vector(x)
    assert m.num_frames == 3 and np.allclose(m.poses[:, 3:], 0)


def test_real_sample_loads_without_bow(spd_dir):
    m = load_motion(spd_dir / "cello01_smplx.npz")
    assert m.num_frames == 659 and m.bow_dir is None and m.fps == 30
    with_bow = load_motion(spd_dir / "cello01_smplx.npz",
                           bow=spd_dir / "cello01_bow_contact_instrument_frame.npz")
    np.testing.assert_allclose(np.linalg.norm(with_bow.bow_dir, axis=1), 1.0)


def _run_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "elgar_phys.cli", *args],
                          capture_output=True, text=True, timeout=120)


def _bad_inputs(tmp_path):
    good = dict(poses=np.zeros((4, 165)), trans=np.zeros((4, 3)), betas=np.zeros(10),
                mocap_framerate=30.0, bow_dir=np.tile([1.0, 0, 0], (4, 1)))
    nan = dict(good, poses=np.full((4, 165), np.nan))
    inf = dict(good, trans=np.full((4, 3), np.inf))
    zero_bow = dict(good, bow_dir=np.zeros((4, 3)))
    text = tmp_path / "text.npz"
    text.write_text("not a zip")
    pickled = tmp_path / "pickled.npz"
    np.savez(pickled, poses=np.array([{"evil": 1}], dtype=object), trans=np.zeros((1, 3)))
    raw_pickle = tmp_path / "raw.npz"
    raw_pickle.write_bytes(pickle.dumps({"poses": 1}))
    return {
        "missing file": (tmp_path / "nope.npz", "no such file"),
        "not an npz": (text, "not an .npz"),
        "raw pickle": (raw_pickle, "not an .npz"),
        "pickled object array": (pickled, "pickled"),
        "wrong poses shape": (_write(tmp_path / "shape.npz", **dict(good, poses=np.zeros((4, 99)))),
                              "shape"),
        "wrong trans length": (_write(tmp_path / "tl.npz", **dict(good, trans=np.zeros((3, 3)))),
                               "shape"),
        "missing poses": (_write(tmp_path / "np.npz", trans=np.zeros((4, 3))), "missing 'poses'"),
        "NaN": (_write(tmp_path / "nan.npz", **nan), "NaN"),
        "Inf": (_write(tmp_path / "inf.npz", **inf), "NaN or Inf"),
        "zero bow": (_write(tmp_path / "zb.npz", **zero_bow), "zero vector"),
        "fps zero": (_write(tmp_path / "f0.npz", **dict(good, mocap_framerate=0.0)), "frame rate"),
        "fps negative": (_write(tmp_path / "fn.npz", **dict(good, mocap_framerate=-30.0)),
                         "frame rate"),
        "directory": (tmp_path, "directory"),
    }


def test_bad_input_raises_motion_error(tmp_path):
    for case, (path, needle) in _bad_inputs(tmp_path).items():
        with pytest.raises(MotionError, match=needle):
            load_motion(path)
        assert case


@pytest.mark.parametrize("command", ["info", "render"])
def test_bad_input_cli_one_line_exit_2(tmp_path, capsys, command):
    from elgar_phys.cli import main

    for case, (path, needle) in _bad_inputs(tmp_path).items():
        out = tmp_path / f"out-{case.replace(' ', '_')}.mp4"
        extra = ["-o", str(out)] if command == "render" else []
        code = main([command, str(path), *extra])
        err = capsys.readouterr().err
        assert code == 2, (case, err)
        lines = err.strip().splitlines()
        assert len(lines) == 1 and "Traceback" not in err, (case, err)
        assert needle in lines[0], (case, lines[0])
        assert not out.exists(), case


def test_bad_input_as_a_real_process(tmp_path):
    path, needle = _bad_inputs(tmp_path)["pickled object array"]
    res = _run_cli("info", str(path))
    assert res.returncode == 2 and res.stderr.count("\n") == 1 and needle in res.stderr


def test_bad_bow_file_and_output_over_input(tmp_path, capsys):
    from elgar_phys.cli import main

    m = save_motion(_motion(bow=False), tmp_path / "m.npz")
    np.save(tmp_path / "bow.npy", np.zeros((5, 3)))
    assert main(["info", str(m), "--bow", str(tmp_path / "bow.npy")]) == 2
    assert "zero vector" in capsys.readouterr().err
    assert main(["render", str(m), "-o", str(m)]) == 2
    assert "overwrite" in capsys.readouterr().err


@pytest.mark.parametrize("key", ["mocap_frame_rate", "mocap_framerate", "fps"])
def test_every_frame_rate_key_of_amass_files_is_read(tmp_path, key):
    arrays = {"poses": np.zeros((4, 165), np.float32), "trans": np.zeros((4, 3)),
              key: np.asarray(120.0)}
    np.savez(tmp_path / "a.npz", **arrays)
    assert load_motion(tmp_path / "a.npz").fps == 120.0


def test_frame_rate_keys_that_disagree_are_refused_and_both_are_written(tmp_path):
    from elgar_phys.motion.file import MotionError

    arrays = {"poses": np.zeros((4, 165), np.float32), "trans": np.zeros((4, 3)),
              "mocap_frame_rate": np.asarray(120.0), "mocap_framerate": np.asarray(60.0)}
    np.savez(tmp_path / "a.npz", **arrays)
    with pytest.raises(MotionError, match="disagree"):
        load_motion(tmp_path / "a.npz")
    arrays["mocap_framerate"] = np.asarray(120.0)
    np.savez(tmp_path / "b.npz", **arrays)
    out = save_motion(load_motion(tmp_path / "b.npz"), tmp_path / "c.npz")
    with np.load(out) as data:
        assert float(data["mocap_frame_rate"]) == float(data["mocap_framerate"]) == 120.0
