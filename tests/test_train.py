"""Training: exact resume after a stop, the schedule, the sampler's global batches, the run's
files (log, checkpoints, fp16 export) and the command line."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from dataclasses import replace

import numpy as np
import pytest
import torch
from project_scripts import load_script
from synthetic_dataset import make_dataset

from elgar_phys.cli import main
from elgar_phys.errors import UsageError
from elgar_phys.model import checkpoint as ckpt
from elgar_phys.model.train import (
    Distributed,
    GlobalBatchSampler,
    StopRequest,
    TrainConfig,
    latest_checkpoint,
    loss_weights_for,
    lr_at,
    rows_of_rank,
    train,
)

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    return make_dataset(tmp_path_factory.mktemp("data"), clips=6, frames=60)


def _config(data, out, **kw) -> TrainConfig:
    # 5 training clips x 3 windows of 30 frames = 15 windows: 3 batches of 4 an epoch, so 8
    # steps cross two epoch boundaries and a stop at step 4 falls inside an epoch.
    base = TrainConfig(data=str(data), out=str(out), config="tiny", dropout=0.1, batch_size=4,
                       steps=8, warmup_steps=2, checkpoint_every=3, val_every=4, log_every=1,
                       window=30, hop=15, num_workers=0, val_windows=4, val_sample_windows=2,
                       val_ddim_steps=2, progress=False, ema_decay=0.9)
    return replace(base, **kw)


def _state(path):
    config = ckpt.read_config(path)
    return {name: ckpt.verified_tensors(path, config, name)
            for name in (ckpt.MODEL_FILE, ckpt.EMA_FILE)}


def _log(out, split="train"):
    lines = [json.loads(x) for x in (out / "log.jsonl").read_text().splitlines()]
    return [x for x in lines if x["split"] == split]


def test_stop_and_resume_equals_an_uninterrupted_run(data, tmp_path):
    straight = train(_config(data, tmp_path / "a"))
    _config(data, tmp_path / "b", stop_at=4)
    stopped = train(_config(data, tmp_path / "b", stop_at=4))
    assert stopped.step == 4 and stopped.final is None
    assert latest_checkpoint(tmp_path / "b").name == "step_0000004"
    torch.manual_seed(12345)  # the resumed run must not depend on this process's state
    np.random.seed(12345)  # noqa: NPY002
    resumed = train(_config(data, tmp_path / "b"))
    assert resumed.step == 8
    a, b = _state(straight.last_checkpoint), _state(resumed.last_checkpoint)
    for name in a:
        for key in a[name]:
            assert torch.equal(a[name][key], b[name][key]), (name, key)
    opt_a = ckpt.load_tensors(straight.last_checkpoint / "training_state/optimizer.safetensors")
    opt_b = ckpt.load_tensors(resumed.last_checkpoint / "training_state/optimizer.safetensors")
    assert all(torch.equal(opt_a[k], opt_b[k]) for k in opt_a)
    losses_a = [x["total"] for x in _log(tmp_path / "a")]
    losses_b = [x["total"] for x in _log(tmp_path / "b")]
    assert len(losses_a) == 8 and losses_a == losses_b
    # Dropout is on: a run with another seed's RNG streams would differ.
    other = train(_config(data, tmp_path / "c", seed=1, steps=2))
    assert [x["total"] for x in _log(tmp_path / "c")] != losses_a[:2]
    assert other.step == 2


def test_resume_after_sigkill_equals_an_uninterrupted_run(data, tmp_path):
    """A real kill, the moment the first checkpoint lands: the run continues exactly."""
    config = _config(data, tmp_path / "killed", steps=12, checkpoint_every=2, val_every=100)
    argv = [sys.executable, "-m", "elgar_phys.cli", "train", "--data", str(data), "--out",
            str(config.out), "--config", "tiny", "--dropout", "0.1", "--batch-size", "4",
            "--steps", "12", "--warmup-steps", "2", "--checkpoint-every", "2", "--val-every",
            "100", "--log-every", "1", "--window", "30", "--hop", "15", "--num-workers", "0",
            "--val-windows", "4", "--val-sample-windows", "2", "--val-ddim-steps", "2",
            "--ema-decay", "0.9", "--no-progress"]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    proc = subprocess.Popen(argv, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    marker = tmp_path / "killed" / "checkpoints" / "latest"
    deadline = time.monotonic() + 120
    while not marker.exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.01)
    proc.send_signal(signal.SIGKILL)
    _, err = proc.communicate()
    assert proc.returncode == -signal.SIGKILL, err.decode()[-2000:]
    killed_at = int(latest_checkpoint(tmp_path / "killed").name.split("_")[1])
    assert killed_at < 12
    resumed = train(config)
    straight = train(replace(config, out=str(tmp_path / "straight")))
    a, b = _state(straight.last_checkpoint), _state(resumed.last_checkpoint)
    for name in a:
        assert all(torch.equal(a[name][k], b[name][k]) for k in a[name]), name
    assert [x["total"] for x in _log(tmp_path / "killed")] == \
        [x["total"] for x in _log(tmp_path / "straight")]


def test_run_folder_log_validation_and_shipped_export(data, tmp_path):
    result = train(_config(data, tmp_path / "r", keep_checkpoints=2))
    out = tmp_path / "r"
    kept = sorted(p.name for p in (out / "checkpoints").glob("step_*"))
    assert kept == ["step_0000006", "step_0000008"]
    train_log, val_log = _log(out), _log(out, "val")
    assert [x["step"] for x in train_log] == list(range(1, 9))
    assert all(x["samples_per_s"] > 0 and math.isfinite(x["total"]) for x in train_log)
    assert all(0.0 <= x["wait_fraction"] < 1.0 for x in train_log)
    assert {"simple", "hand", "bow", "lr", "grad_norm"} <= set(train_log[0])
    assert [x["step"] for x in val_log] == [4, 8]
    assert all(math.isfinite(x["val_total"]) and x["val_fcd_mm"] > 0 and x["val_bsd_mm"] > 0
               for x in val_log)
    shipped = ckpt.load_checkpoint(result.final)
    assert sorted(p.name for p in result.final.iterdir()) == ["config.json", "ema.safetensors"]
    ema = _state(result.last_checkpoint)[ckpt.EMA_FILE]
    for k, v in shipped.denoiser.state_dict().items():
        assert torch.equal(v, ema[k].half().float()), k
    cfg = shipped.config
    assert cfg["step"] == 8 and cfg["train_config"]["ablation"] == "hicl_bicl"
    assert cfg["data_manifest_sha256"] == __import__("hashlib").sha256(
        (data / "manifest.json").read_bytes()).hexdigest()
    assert cfg["feature_spec"]["version"] == cfg["feature_version"]


def test_time_limit_ends_the_process_with_a_checkpoint(data, tmp_path):
    result = train(_config(data, tmp_path / "r", time_limit_s=0.0))
    assert result.step == 1 and result.final is None
    assert latest_checkpoint(tmp_path / "r").name == "step_0000001"
    assert train(_config(data, tmp_path / "r", steps=2, val_every=100)).step == 2


def test_the_time_limit_counts_the_start_up():
    single, began = Distributed(), time.monotonic()
    late, fresh = StopRequest(60.0, started=began - 61.0), StopRequest(60.0, started=began)
    fresh.restore()
    late.restore()
    assert late.requested(single)  # 61 s of start-up used the budget up
    assert not fresh.requested(single)


def test_a_compiled_run_trains_the_same_weights(data, tmp_path):
    eager = train(_config(data, tmp_path / "eager", steps=3, val_every=100))
    compiled = train(_config(data, tmp_path / "compiled", steps=3, val_every=100,
                             compile=True))
    losses = [[x["total"] for x in _log(tmp_path / run)] for run in ("eager", "compiled")]
    np.testing.assert_allclose(losses[1], losses[0], rtol=1e-4)
    want, got = _state(eager.last_checkpoint), _state(compiled.last_checkpoint)
    # Saved from the module, not the wrapper. Adam's first steps move a weight of near-zero
    # gradient by a whole step whatever its sign, so rounding flips a few such weights: the
    # runs agree as a whole, not weight by weight (0.03 % of the weights' norm apart, where
    # 3 steps move them 0.2 %).
    for name in (ckpt.MODEL_FILE, ckpt.EMA_FILE):
        assert want[name].keys() == got[name].keys()
        flat = [torch.cat([d[k].flatten() for k in sorted(d)]) for d in (want[name], got[name])]
        assert (flat[1] - flat[0]).norm() < 1e-3 * flat[0].norm()


def test_a_new_run_starts_from_an_exported_model(data, tmp_path):
    first = train(_config(data, tmp_path / "a", steps=2, val_every=100))
    exported = ckpt.load_checkpoint(first.final).denoiser.state_dict()
    # lr 0 (AdamW's decay is lr-scaled too): the weights stay where the export put them.
    second = train(_config(data, tmp_path / "b", steps=1, val_every=100, lr=0.0,
                           init_from=str(first.final)))
    state = _state(second.last_checkpoint)
    for k, v in exported.items():
        assert torch.equal(state[ckpt.MODEL_FILE][k], v), k
        assert torch.equal(state[ckpt.EMA_FILE][k], v), k
    with pytest.raises(UsageError, match="denoiser"):
        train(_config(data, tmp_path / "c", config="compact", steps=1, val_every=100,
                      init_from=str(first.final)))


def test_init_stats_keep_the_initial_models_normalisation(data, tmp_path):
    from elgar_phys.model.normalizer import Normalizer

    first = train(_config(data, tmp_path / "a", steps=2, val_every=100))
    config = ckpt.read_config(first.final)
    shifted = {k: Normalizer.from_dict(config[f"{k}_normalizer"]) for k in ("motion", "feature")}
    shifted = {k: Normalizer(n.mean + 0.5, n.std * 2.0) for k, n in shifted.items()}
    init = tmp_path / "init"
    ckpt.save_checkpoint(init, None, config, ckpt.load_checkpoint(first.final).feature_spec,
                         {"motion": shifted["motion"], "features": shifted["feature"]},
                         ema_state=ckpt.load_tensors(first.final / ckpt.EMA_FILE))
    own = train(_config(data, tmp_path / "b", steps=1, val_every=100, init_from=str(init)))
    kept = train(_config(data, tmp_path / "c", steps=1, val_every=100, init_from=str(init),
                         init_stats=True))
    for key, name in (("motion", "motion_normalizer"), ("feature", "feature_normalizer")):
        want = shifted[key].to_dict()
        assert ckpt.read_config(kept.final)[name] == want
        assert ckpt.read_config(own.final)[name] != want  # the set's own statistics
    with pytest.raises(UsageError, match="TrainConfig.init_stats needs TrainConfig.init_from"):
        train(_config(data, tmp_path / "d", steps=1, init_stats=True))


def _as_version_1(src, dst):
    """The export at src as if trained on version-1 features (no polarity columns)."""
    from elgar_phys.audio.features import FeatureSpec
    from elgar_phys.model.normalizer import Normalizer
    from elgar_phys.model.train import AUDIO_INPUT

    config = ckpt.read_config(src)
    old = FeatureSpec.from_dict({**config["feature_spec"], "version": 1})
    ema = ckpt.load_tensors(src / ckpt.EMA_FILE)
    ema[AUDIO_INPUT] = ema[AUDIO_INPUT][:, :old.dim]
    features = Normalizer.from_dict(config["feature_normalizer"])
    features = Normalizer(features.mean[:old.dim], features.std[:old.dim])
    denoiser = {**config["denoiser"], "audio_dim": old.dim}
    ckpt.save_checkpoint(dst, None, {**config, "denoiser": denoiser}, old,
                         {"motion": Normalizer.from_dict(config["motion_normalizer"]),
                          "features": features}, ema_state=ema)
    return dst


def test_a_run_on_newer_features_starts_from_an_older_model(data, tmp_path):
    from elgar_phys.model.train import AUDIO_INPUT

    first = train(_config(data, tmp_path / "a", steps=2, val_every=100))
    older = _as_version_1(first.final, tmp_path / "v1")
    assert ckpt.read_config(older)["feature_version"] == 1
    exported = ckpt.load_checkpoint(older).denoiser.state_dict()
    second = train(_config(data, tmp_path / "b", steps=1, val_every=100, lr=0.0,
                           init_from=str(older)))
    state = _state(second.last_checkpoint)[ckpt.EMA_FILE]
    for k, v in exported.items():
        if k != AUDIO_INPUT:
            assert torch.equal(state[k], v), k
    widened = state[AUDIO_INPUT]
    assert widened.shape[1] == exported[AUDIO_INPUT].shape[1] + 2
    assert torch.equal(widened[:, :-2], exported[AUDIO_INPUT])
    assert not widened[:, -2:].any()  # the polarity columns start unheard


def test_resume_refuses_changed_settings(data, tmp_path):
    train(_config(data, tmp_path / "r", steps=2, val_every=100))
    with pytest.raises(UsageError, match="changed settings.*batch_size"):
        train(_config(data, tmp_path / "r", steps=4, batch_size=2))


def test_ablation_presets_and_overrides():
    full = loss_weights_for(TrainConfig())
    assert full.hand > 0 and full.bow > 0
    hicl = loss_weights_for(TrainConfig(ablation="hicl"))
    assert hicl.hand == full.hand and hicl.bow == 0
    none = loss_weights_for(TrainConfig(ablation="no_icl"))
    assert none.hand == 0 and none.bow == 0 and none.simple == full.simple
    assert loss_weights_for(TrainConfig(ablation="no_icl", w_bow=0.3)).bow == 0.3
    with pytest.raises(UsageError, match="TrainConfig.ablation"):
        TrainConfig(ablation="bicl")


def test_learning_rate_warms_up_then_decays_to_the_floor():
    c = TrainConfig(lr=1e-3, warmup_steps=10, steps=110, min_lr_ratio=0.1)
    assert lr_at(0, c) == pytest.approx(1e-4)
    assert lr_at(9, c) == pytest.approx(1e-3)
    assert lr_at(60, c) == pytest.approx(1e-4 + 0.9e-3 * 0.5)  # half-way down the cosine
    assert lr_at(110, c) == pytest.approx(1e-4)


class _Range(torch.utils.data.Dataset):
    def __init__(self, n):
        self.n = n

    def __len__(self):
        return self.n

    def __getitem__(self, i):
        return i


@pytest.mark.parametrize("world", [2, 4])
def test_global_batches_do_not_depend_on_the_number_of_processes(world):
    data, batch = _Range(37), 8
    one = list(GlobalBatchSampler(data, batch, 1, 0, seed=3))
    assert len(one) == 4 * batch  # 37 // 8 whole batches
    ranks = [list(GlobalBatchSampler(data, batch, world, r, seed=3)) for r in range(world)]
    local = batch // world
    rows = torch.arange(batch)
    for k in range(4):
        global_batch = one[k * batch:(k + 1) * batch]
        for r in range(world):
            # Rank r's k-th local batch holds the global batch's rows r, r + world, ...
            mine = rows_of_rank(rows, Distributed(rank=r, world=world)).tolist()
            assert ranks[r][k * local:(k + 1) * local] == [global_batch[i] for i in mine]
    resumed = GlobalBatchSampler(data, batch, world, 1, seed=3)
    resumed.set_position(0, 2)
    assert list(resumed) == ranks[1][2 * local:]
    with pytest.raises(UsageError, match="not divisible"):
        GlobalBatchSampler(data, 6, 4, 0)


def test_cli_train_bad_input_exits_2(tmp_path, capsys, data):
    code = main(["train", "--data", str(tmp_path / "absent"), "--out", str(tmp_path / "r")])
    assert code == 2 and "no such dataset folder" in capsys.readouterr().err
    code = main(["train", "--data", str(data), "--out", str(tmp_path / "r"), "--config",
                 "huge", "--steps", "1", "--no-progress"])
    assert code == 2 and "unknown denoiser config" in capsys.readouterr().err


@pytest.mark.parametrize("argv, message", [
    (["--ema-decay", "1"], "--ema-decay must be in [0, 1)"),
    (["--batch-size", "0"], "--batch-size must be at least 1"),
    (["--aug-gain-db", "-1"], "--aug-gain-db must be finite and >= 0"),
    (["--init-stats"], "--init-stats needs --init-from"),
])
def test_cli_train_errors_name_the_flags(tmp_path, capsys, data, argv, message):
    """The library names TrainConfig's fields; the command says them as its flags."""
    code = main(["train", "--data", str(data), "--out", str(tmp_path / "r"), "--config", "tiny",
                 "--steps", "1", "--no-progress", *argv])
    err = capsys.readouterr().err.strip()
    assert code == 2 and message in err and "TrainConfig" not in err and "\n" not in err


def test_set_loss_script_measures_a_checkpoint_on_a_set(data, tmp_path):
    """experiments/set_loss.py: the losses of a run's export on a set, with its own statistics and
    weights, the same on every call (fixed noise), and higher on a set it was not trained on."""
    script = load_script("set_loss")
    run = train(_config(data, tmp_path / "run", steps=30, lr=3e-3, val_every=100))
    n, own = script.set_losses(run.final, data, "train", 8, "cpu")
    again = script.set_losses(run.final, data, "train", 8, "cpu")[1]
    other = make_dataset(tmp_path / "other", clips=6, frames=60, seed=5)
    _, theirs = script.set_losses(run.final, other, "train", 8, "cpu")
    assert n == 8 and own == again
    assert {"simple", "hand", "bow", "position"} <= set(own)
    assert all(np.isfinite(v) and v >= 0 for v in own.values())
    assert theirs["simple"] > own["simple"]


def test_window_pitch_script_samples_every_window_of_a_set(data, tmp_path):
    """experiments/window_pitch.py: validation's sampled figures over every non-overlapping window
    of all splits (6 clips of 60 frames, windows of 30: 12)."""
    run = train(_config(data, tmp_path / "run", steps=2, val_every=100))
    n, metrics = load_script("window_pitch").window_metrics(run.final, data, steps=2)
    assert n == 12
    assert {"val_fcd_mm", "val_bsd_mm", "val_implied_pitch_accuracy"} <= set(metrics)
    assert 0.0 <= metrics["val_implied_pitch_accuracy"] <= 1.0


def test_bench_train_script_times_the_steady_steps(tmp_path, capsys, monkeypatch):
    """benchmarks/bench_train.py: the rate leaves the first (compiling) steps out and counts
    the loader's wait; one mode end to end on a set of 150-frame windows."""
    script = load_script("bench_train")
    log = tmp_path / "log.jsonl"
    rows = [{"split": "train", "step": 10, "samples_per_s": 1.0, "wait_fraction": 0.0},
            {"split": "val", "step": 20, "samples_per_s": 9.0},
            {"split": "train", "step": 20, "samples_per_s": 80.0, "wait_fraction": 0.5},
            {"split": "train", "step": 30, "samples_per_s": 160.0, "wait_fraction": 0.5}]
    log.write_text("".join(json.dumps(r) + "\n" for r in rows))
    assert script.steady_steps_per_s(log, warm=10, batch=4) == pytest.approx(15.0)
    data = make_dataset(tmp_path / "data", clips=3, frames=180)
    monkeypatch.setattr(sys, "argv", ["bench_train", "--data", str(data), "--config", "tiny",
                                      "--batch-size", "2", "--steps", "4", "--warm", "2",
                                      "--log-every", "1", "--num-workers", "0",
                                      "--device", "cpu", "--modes", "eager"])
    script.main()
    row = [x for x in capsys.readouterr().out.splitlines() if x.startswith("| eager |")]
    assert len(row) == 1 and float(row[0].split("|")[2]) > 0
