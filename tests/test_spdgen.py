"""SPD-GEN's JSON and hdf5 layouts, written here from known poses, read back as windows."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from elgar_phys.capture.spdgen import read_hdf5_pieces, spd6d_to_ours, spdgen_windows
from elgar_phys.geometry import skeleton
from elgar_phys.geometry.cello import default_cello
from elgar_phys.geometry.rotations import axis_angle_to_matrix, axis_angle_to_rot6d
from elgar_phys.synth.manifest import DatasetError

T = 200


def _piece(seed: int, frames: int = T) -> tuple[dict, np.ndarray]:
    """SPD-GEN arrays of a random piece and the (T, 51, 3) axis-angle they were made from."""
    rng = np.random.default_rng(seed)
    aa = rng.normal(scale=0.6, size=(frames, len(skeleton.MODEL_JOINTS), 3))
    R = axis_angle_to_matrix(torch.as_tensor(aa)).numpy()
    rows = R[..., :2, :].reshape(frames, -1)  # SPD-GEN: the first two rows
    cp = np.stack([rng.integers(-1, 4, frames), rng.uniform(0.3, 1.0, frames)], -1)
    cp[cp[:, 0] == -1, 1] = -1
    data = {"body": rows[:, :126], "lh_pose": rows[:, 126:216], "rh_pose": rows[:, 216:],
            "bow": rng.normal(size=(frames, 3)) * 0.3, "cp_info": cp,
            "used_finger": rng.integers(0, 5, frames),
            "instrument": default_cello().keypoints}
    return data, aa


def _write_json(path, data: dict) -> None:
    raw = {k: np.asarray(v).tolist() for k, v in data.items()}
    raw["cp_info"] = [[None, None] if r[0] == -1 else r for r in raw["cp_info"]]
    path.write_text(json.dumps(raw))


def _write_hdf5(path, pieces: list[dict], window: int = 150, hop: int = 30) -> None:
    h5py = pytest.importorskip("h5py")
    out: dict[str, list] = {k: [] for k in ("body", "lh_pose", "rh_pose", "bow", "cp_info",
                                            "used_finger")}
    counts = []
    for data in pieces:
        n = len(data["body"])
        starts = range(0, n, hop)
        counts.append(len(starts))
        for s in starts:
            for k in out:
                a = np.asarray(data[k])[s:s + window]
                pad = [(0, window - len(a))] + [(0, 0)] * (a.ndim - 1)
                out[k].append(np.pad(a, pad, mode="edge"))
    with h5py.File(path, "w") as f:
        for k, v in out.items():
            f.create_dataset(k, data=np.stack(v))
        f.create_dataset("cp_pos", data=np.zeros((sum(counts), window, 3)))
        f.create_dataset("instrument", data=pieces[0]["instrument"])
        f.create_dataset("sample_num", data=np.array(counts))


def test_row_6d_becomes_column_6d():
    rng = np.random.default_rng(0)
    aa = rng.normal(size=(7, 3))
    R = axis_angle_to_matrix(torch.as_tensor(aa)).numpy()
    ours = spd6d_to_ours(R[:, :2, :].reshape(7, 6))
    np.testing.assert_allclose(ours, axis_angle_to_rot6d(torch.as_tensor(aa)).numpy(),
                               atol=1e-9)
    np.testing.assert_allclose(spd6d_to_ours(ours, "columns"), ours, atol=1e-9)


def test_json_piece_windows(tmp_path):
    data, aa = _piece(1)
    _write_json(tmp_path / "cello01.json", data)
    ds = spdgen_windows(tmp_path, window=150, hop=30)
    # starts 0, 30; 30 + 150 < 200 so one more, padded: 60 (140 valid frames)
    assert len(ds) == 3
    item = ds[0]
    assert item["motion"].shape == (150, 309) and item["features"].shape == (150, 0)
    want = axis_angle_to_rot6d(torch.as_tensor(aa)).reshape(T, -1).numpy()
    np.testing.assert_allclose(item["motion"][:, :306].numpy(), want[:150], atol=1e-5)
    bow = data["bow"] / np.linalg.norm(data["bow"], axis=-1, keepdims=True)
    np.testing.assert_allclose(item["motion"][:, 306:].numpy(), bow[:150], atol=1e-6)
    last = ds[2]
    assert int(last["valid"].sum()) == 140
    np.testing.assert_array_equal(last["motion"][140:].numpy(),
                                  np.broadcast_to(last["motion"][139].numpy(), (10, 309)))
    # Strings: SPD-GEN counts from A; contact fraction is the vibrating ratio.
    spd = data["cp_info"][:150, 0].astype(int)
    want_string = np.where(spd >= 0, 3 - spd, -1)
    np.testing.assert_array_equal(item["contact_string"].numpy(), want_string)
    on = want_string >= 0
    ratio = data["cp_info"][:150, 1]
    np.testing.assert_allclose(item["contact_fraction"].numpy()[on], ratio[on], rtol=1e-6)
    g = default_cello()
    np.testing.assert_allclose(item["f0"].numpy()[on],
                               g.open_pitch_hz[want_string[on]] / ratio[on], rtol=1e-5)
    assert np.all(item["f0"].numpy()[~on] == 0) and not item["voiced"][~on].any()
    np.testing.assert_array_equal(item["used_finger"].numpy(), data["used_finger"][:150])


def test_hdf5_windows_match_the_json_pieces(tmp_path):
    pieces = [_piece(2, 200)[0], _piece(3, 95)[0]]
    _write_hdf5(tmp_path / "motion.hdf5", pieces)
    back = read_hdf5_pieces(tmp_path / "motion.hdf5")
    assert [len(p["body"]) for p in back.values()] == [200, 95]
    for src, got in zip(pieces, back.values(), strict=True):
        np.testing.assert_array_equal(got["body"], src["body"])
        np.testing.assert_array_equal(got["cp_info"], src["cp_info"])
    for i, data in enumerate(pieces):
        _write_json(tmp_path / f"cello{i:02d}.json", data)
    from_h5 = spdgen_windows(tmp_path / "motion.hdf5", window=60, hop=45)
    from_json = spdgen_windows(tmp_path, window=60, hop=45)
    assert len(from_h5) == len(from_json) == 5 + 2  # 200: 0..135 + 180 padded; 95: 0, 45
    for k in range(len(from_h5)):
        a, b = from_h5[k], from_json[k]
        for key in a:
            np.testing.assert_allclose(a[key].numpy(), b[key].numpy(), atol=1e-6)


def test_bad_files_are_one_clear_error(tmp_path):
    (tmp_path / "x.json").write_text('{"body": []}')
    with pytest.raises(DatasetError, match="missing SPD-GEN keys"):
        spdgen_windows(tmp_path / "x.json")
    with pytest.raises(DatasetError, match="no such file"):
        spdgen_windows(tmp_path / "absent.hdf5")
