"""A tiny synthetic dataset: layout, determinism across worker counts, resume, windows, stats."""

from __future__ import annotations

import json
import os
from dataclasses import replace

import numpy as np
import pytest
import torch

from elgar_phys.audio.features import FeatureSpec
from elgar_phys.model.windows import WindowDataset, load_stats, window_starts
from elgar_phys.motion.file import load_motion, to_model_vector
from elgar_phys.synth.dataset import BuildConfig, build_dataset, split_of
from elgar_phys.synth.manifest import DatasetError
from elgar_phys.synth.performer import PerformerConfig

CLIP_S = 2.0
CFG = BuildConfig(hours=2 * CLIP_S / 3600, seed=7, clip_seconds=CLIP_S, jobs=1,
                  batch_frames=1000, performer=PerformerConfig(iterations=3), progress=False)


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    root = tmp_path_factory.mktemp("ds")
    build_dataset(root, CFG)
    return root


def _files(root):
    return sorted(p.relative_to(root) for p in root.rglob("*") if p.is_file())


def test_layout_and_manifest(built):
    manifest = json.loads((built / "manifest.json").read_text())
    assert manifest["format"] == "elgar-phys-dataset" and manifest["version"] == 1
    assert manifest["seed"] == 7 and manifest["fps"] == 30
    assert FeatureSpec.from_dict(manifest["feature_spec"]) == FeatureSpec()
    clips = manifest["clips"]
    assert [c["name"] for c in clips] == ["clip00000", "clip00001"]
    assert [c["voice"] for c in clips] == ["bowed", "helmholtz"]
    for c in clips:
        assert c["split"] == split_of(c["piece"], 7, CFG.split_fractions)
        m = load_motion(built / "clips" / f"{c['name']}.npz")
        feats = np.load(built / "features" / f"{c['name']}.npy")
        assert m.num_frames == feats.shape[0] == c["frames"] == round(CLIP_S * 30)
        assert feats.dtype == np.float16 and feats.shape[1] == FeatureSpec().dim
        assert m.f0 is not None and m.contact_string is not None and m.bow_dir is not None
        assert (built / "clips" / f"{c['name']}.wav").stat().st_size > 2 * 16000 * CLIP_S
    assert not any(p.name.startswith(".tmp-") for p in built.rglob("*"))
    assert manifest["performer"] == {"hover_m": PerformerConfig().hover_m, "sdf": "grid"}


def test_a_resume_with_another_finger_hover_is_refused(built, tmp_path):
    from elgar_phys.errors import UsageError
    from elgar_phys.synth.dataset import LEGACY_HOVER_M

    other = tmp_path / "ds"
    other.mkdir()
    manifest = json.loads((built / "manifest.json").read_text())
    (other / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(UsageError, match="hover of 20 mm, this build's is 13 mm"):
        build_dataset(other, replace(CFG, performer=replace(CFG.performer, hover_m=0.013)))
    del manifest["performer"]  # a set from before the field: played with the legacy hover
    (other / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(UsageError, match="hover of 13 mm, this build's is 20 mm"):
        build_dataset(other, CFG)
    assert LEGACY_HOVER_M == 0.013 and not (other / "clips").exists()
    # A first build stopped before its manifest: build.json, written at its start, holds it.
    stopped = tmp_path / "stopped"
    build_dataset(stopped, replace(CFG, hours=CLIP_S / 3600))
    (stopped / "manifest.json").unlink()
    assert json.loads((stopped / "build.json").read_text()) == {
        "performer": {"hover_m": PerformerConfig().hover_m, "sdf": "grid"}}
    with pytest.raises(UsageError, match="hover of 20 mm, this build's is 13 mm"):
        build_dataset(stopped, replace(CFG, performer=replace(CFG.performer, hover_m=0.013)))
    with pytest.raises(UsageError, match="played with the grid SDF, this build's is the warp"):
        build_dataset(stopped, replace(CFG, performer=replace(CFG.performer, sdf="warp")))


def test_parallel_build_is_identical_and_resumes(built, tmp_path):
    other = tmp_path / "ds2"
    build_dataset(other, replace(CFG, jobs=2))
    assert _files(other) == _files(built)
    for rel in _files(built):
        if rel.suffix == ".npz":
            a, b = np.load(built / rel), np.load(other / rel)
            assert a.files == b.files
            for k in a.files:
                np.testing.assert_array_equal(a[k], b[k], err_msg=f"{rel}:{k}")
        else:
            assert (built / rel).read_bytes() == (other / rel).read_bytes(), rel
    # Resume: only the missing clip is made again, the finished one is left alone.
    kept = other / "clips" / "clip00000.npz"
    stamp = kept.stat().st_mtime_ns
    (other / "clips" / "clip00001.npz").unlink()
    (other / "features" / "clip00001.npy").unlink()
    build_dataset(other, replace(CFG, jobs=2))
    assert kept.stat().st_mtime_ns == stamp
    a = np.load(built / "clips" / "clip00001.npz")["poses"]
    np.testing.assert_array_equal(np.load(other / "clips" / "clip00001.npz")["poses"], a)
    np.testing.assert_array_equal(np.load(other / "features" / "clip00001.npy"),
                                  np.load(built / "features" / "clip00001.npy"))


def test_window_starts():
    np.testing.assert_array_equal(window_starts(60, 150, 30), [0])
    np.testing.assert_array_equal(window_starts(150, 150, 30), [0])
    np.testing.assert_array_equal(window_starts(200, 150, 30), [0, 30, 60])
    np.testing.assert_array_equal(window_starts(60, 20, 15), [0, 15, 30, 45])


def test_windows_pad_with_the_last_frame(built):
    manifest = json.loads((built / "manifest.json").read_text())
    for split in ("train", "val", "test"):
        names = [c["name"] for c in manifest["clips"] if c["split"] == split]
        ds = WindowDataset(built, split, window=150, hop=30)
        assert ds.names == names and len(ds) == len(names)  # 60 frames: one window each
    ds = WindowDataset(built, "train", window=20, hop=15)
    if not ds.names:
        pytest.skip("seed 7 put both clips outside train")
    assert len(ds) == 4 * len(ds.names)
    item = ds[3]  # frames 45..64 of a 60-frame clip
    assert {k: tuple(v.shape) for k, v in item.items()} == {
        "motion": (20, 309), "features": (20, FeatureSpec().dim), "f0": (20,),
        "voiced": (20,), "contact_string": (20,), "contact_fraction": (20,), "valid": (20,)}
    assert item["valid"].tolist() == [True] * 15 + [False] * 5
    m = load_motion(built / "clips" / f"{ds.names[0]}.npz")
    vec = to_model_vector(m).float()
    torch.testing.assert_close(item["motion"][:15], vec[45:60])
    torch.testing.assert_close(item["motion"][15:], vec[59].expand(5, -1))
    assert item["contact_string"].dtype == torch.int64
    np.testing.assert_array_equal(item["voiced"].numpy(), item["f0"].numpy() > 0)
    a, b = ds[2], WindowDataset(built, "train", window=20, hop=15)[2]
    for k in a:
        assert torch.equal(a[k], b[k])


def test_stats_are_over_the_train_split(built):
    manifest = json.loads((built / "manifest.json").read_text())
    train = [c["name"] for c in manifest["clips"] if c["split"] == "train"] or \
        [c["name"] for c in manifest["clips"]]
    stats = load_stats(built)
    x = np.concatenate([to_model_vector(load_motion(built / "clips" / f"{n}.npz")).numpy()
                        for n in train])
    f = np.concatenate([np.load(built / "features" / f"{n}.npy").astype(np.float64)
                        for n in train])
    np.testing.assert_allclose(stats["motion_mean"], x.mean(0), atol=1e-6)
    np.testing.assert_allclose(stats["motion_std"], x.std(0), atol=1e-6)
    np.testing.assert_allclose(stats["feature_mean"], f.mean(0), rtol=1e-5, atol=1e-6)
    assert stats["feature_std"].shape == (FeatureSpec().dim,)


def test_splits_by_piece_are_stable_and_near_the_fractions():
    pieces = [f"clip{i:05d}" for i in range(2000)]
    splits = [split_of(p, 0, (0.9, 0.05, 0.05)) for p in pieces]
    share = {s: splits.count(s) / len(splits) for s in ("train", "val", "test")}
    assert abs(share["train"] - 0.9) < 0.03 and 0.03 < share["val"] < 0.07
    assert splits == [split_of(p, 0, (0.9, 0.05, 0.05)) for p in pieces]


def test_bad_roots_are_one_clear_error(tmp_path):
    with pytest.raises(DatasetError, match="manifest"):
        WindowDataset(tmp_path)
    (tmp_path / "manifest.json").write_text("{}")
    with pytest.raises(DatasetError, match="not an elgar-phys dataset"):
        WindowDataset(tmp_path)


def test_cli_rejects_bad_input(capsys):
    from elgar_phys.cli import main

    assert main(["synth", "--hours", "1"]) == 2
    assert "--out" in capsys.readouterr().err
    assert main(["synth", "--out", os.devnull, "--hours", "-1"]) == 2
    assert main(["synth", "--out", os.devnull, "--hover-mm", "8"]) == 2
    assert "--hover-mm must be in [12, 60]" in capsys.readouterr().err


def test_pool_workers_leave_ctrl_c_to_the_build():
    """`timeout -s INT` and a terminal's Ctrl-C signal the whole process group: the workers
    ignore it, so the parent alone stops the build (and closes the pool)."""
    import subprocess
    import sys

    code = ("import signal; from elgar_phys.synth.dataset import _worker_init; _worker_init(); "
            "print(signal.getsignal(signal.SIGINT) is signal.SIG_IGN)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120, check=True)
    assert out.stdout.strip() == "True"
