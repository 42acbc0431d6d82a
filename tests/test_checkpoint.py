"""Checkpoints: exact round trips, the shipped fp16 export, and one clear error per fault."""

from __future__ import annotations

import json
import random

import numpy as np
import pytest
import torch

from elgar_phys.audio.features import FeatureSpec
from elgar_phys.model import checkpoint as ckpt
from elgar_phys.model.denoiser import Denoiser, DenoiserConfig
from elgar_phys.model.diffusion import DiffusionConfig
from elgar_phys.model.normalizer import Normalizer

torch.set_num_threads(1)
SPEC = FeatureSpec()


def _model(name: str = "tiny", seed: int = 0, **overrides) -> Denoiser:
    torch.manual_seed(seed)
    return Denoiser(DenoiserConfig.named(name, audio_dim=SPEC.dim, **overrides))


def _normalizers(rng: np.random.Generator) -> dict[str, Normalizer]:
    return {"motion": Normalizer(rng.normal(size=309), rng.uniform(0.5, 2, 309)),
            "features": Normalizer(rng.normal(size=SPEC.dim), rng.uniform(0.5, 2, SPEC.dim))}


def _save(path, model: Denoiser, ema: Denoiser | None = None, dtype=None, step: int = 7):
    configs = {"denoiser": model.config.to_dict(), "diffusion": DiffusionConfig().to_dict(),
               "loss_weights": {"simple": 1.0, "hand": 0.5}}
    return ckpt.save_checkpoint(path, model, configs, SPEC, _normalizers(np.random.default_rng(3)),
                                {"step": step, "data_manifest_sha256": "ab" * 32},
                                ema_state=None if ema is None else ema.state_dict(), dtype=dtype)


def _inputs(model: Denoiser, seed: int = 1):
    g = torch.Generator().manual_seed(seed)
    x = torch.randn(2, 30, 309, generator=g)
    a = torch.randn(2, 30, SPEC.dim, generator=g)
    t = torch.tensor([5, 700])
    return x, t, a


def test_round_trip_restores_weights_stats_and_configs(tmp_path):
    model, ema = _model(seed=0), _model(seed=1)
    _save(tmp_path / "c", model, ema)
    loaded = ckpt.load_checkpoint(tmp_path / "c")
    assert loaded.weights == "ema"
    for k, v in ema.state_dict().items():
        assert torch.equal(loaded.denoiser.state_dict()[k], v), k
    raw = ckpt.load_checkpoint(tmp_path / "c", weights="model")
    x, t, a = _inputs(model)
    with torch.no_grad():
        assert torch.equal(raw.denoiser.eval()(x, t, a), model.eval()(x, t, a))
    ref = _normalizers(np.random.default_rng(3))
    assert np.array_equal(loaded.motion_normalizer.mean, ref["motion"].mean)
    assert np.array_equal(loaded.feature_normalizer.std, ref["features"].std)
    assert loaded.feature_spec == SPEC
    assert loaded.diffusion.config == DiffusionConfig()
    assert loaded.config["step"] == 7 and loaded.config["loss_weights"]["hand"] == 0.5
    assert not loaded.denoiser.training


def test_export_is_ema_only_fp16_and_compact_fits_25_mb(tmp_path):
    model, ema = _model("compact", seed=0), _model("compact", seed=1)
    _save(tmp_path / "run", model, ema)
    out = ckpt.export_checkpoint(tmp_path / "run", tmp_path / "ship")
    assert sorted(p.name for p in out.iterdir()) == ["config.json", "ema.safetensors"]
    size = (out / "ema.safetensors").stat().st_size
    params = sum(p.numel() for p in ema.parameters())
    assert size < 2.02 * params + 1e5  # two bytes a weight
    assert size <= 25e6
    loaded = ckpt.load_checkpoint(out)
    x, t, a = _inputs(ema)
    with torch.no_grad():
        want, got = ema.eval()(x, t, a), loaded.denoiser(x, t, a)
    assert float((got - want).abs().max()) < 2e-2 * float(want.abs().max()) + 1e-3
    for k, v in ema.state_dict().items():
        assert torch.equal(loaded.denoiser.state_dict()[k], v.half().float()), k


def _rewrite(path, tensors):
    """Replace a weight file and record its new hash, so only the content is at fault."""
    from safetensors.torch import save_file

    save_file(tensors, str(path / "ema.safetensors"))
    config = json.loads((path / "config.json").read_text())
    config["weights"]["ema.safetensors"] = ckpt.sha256_file(path / "ema.safetensors")
    (path / "config.json").write_text(json.dumps(config))


@pytest.mark.parametrize("fault, message", [
    ("truncated", "corrupt (sha256"),
    ("garbage", "corrupt safetensors"),
    ("missing_key", "missing (first"),
    ("extra_key", "unexpected (first"),
    ("wrong_shape", "has shape"),
    ("nan", "NaN or Inf"),
    ("feature_version", "features version"),
    ("no_config", "no config.json"),
    ("bad_json", "unreadable"),
    ("not_checkpoint", "not an elgar-phys checkpoint"),
    ("newer_format", "newer than this tool"),
    ("no_weights", "ema.safetensors is missing"),
])
def test_faults_raise_one_clear_line(tmp_path, fault, message):
    model = _model()
    path = _save(tmp_path / "c", model, model)
    config_file = path / "config.json"
    config = json.loads(config_file.read_text())
    state = {k: v.clone() for k, v in model.state_dict().items()}
    first = next(iter(state))
    if fault == "truncated":
        data = (path / "ema.safetensors").read_bytes()
        (path / "ema.safetensors").write_bytes(data[: len(data) // 2])
    elif fault == "garbage":
        (path / "ema.safetensors").write_bytes(b"\xff" * 64)
        config["weights"]["ema.safetensors"] = ckpt.sha256_file(path / "ema.safetensors")
        config_file.write_text(json.dumps(config))
    elif fault == "missing_key":
        _rewrite(path, {k: v for k, v in state.items() if k != first})
    elif fault == "extra_key":
        _rewrite(path, {**state, "stray.weight": torch.zeros(3)})
    elif fault == "wrong_shape":
        _rewrite(path, {**state, first: torch.zeros(*state[first].shape[:-1], 3)})
    elif fault == "nan":
        _rewrite(path, {**state, first: torch.full_like(state[first], float("nan"))})
    elif fault == "feature_version":
        config["feature_version"] += 1
        config_file.write_text(json.dumps(config))
    elif fault == "no_config":
        config_file.unlink()
    elif fault == "bad_json":
        config_file.write_text("{not json")
    elif fault == "not_checkpoint":
        config_file.write_text(json.dumps({"format": "something-else"}))
    elif fault == "newer_format":
        config["format_version"] = ckpt.FORMAT_VERSION + 1
        config_file.write_text(json.dumps(config))
    elif fault == "no_weights":
        (path / "ema.safetensors").unlink()
    with pytest.raises(ckpt.CheckpointError) as err:
        ckpt.load_checkpoint(path)
    text = str(err.value)
    assert message in text and "\n" not in text and len(text) < 300


def test_sampling_defaults_are_written_and_read_back(tmp_path):
    from elgar_phys.model.diffusion import SamplingConfig

    path = _save(tmp_path / "c", _model(), _model())
    assert json.loads((path / "config.json").read_text())["sampling"] == \
        SamplingConfig().to_dict() == {"guidance": 1.5, "steps": 50}
    configs = {"denoiser": _model().config.to_dict(), "diffusion": DiffusionConfig().to_dict(),
               "sampling": {"guidance": 0.5}}
    ckpt.save_checkpoint(tmp_path / "d", None, configs, SPEC,
                         _normalizers(np.random.default_rng(3)),
                         ema_state=_model().state_dict())
    assert ckpt.load_checkpoint(tmp_path / "d").sampling == SamplingConfig(0.5, 50)
    assert ckpt.export_checkpoint(tmp_path / "d", tmp_path / "e") and ckpt.load_checkpoint(
        tmp_path / "e").sampling == SamplingConfig(0.5, 50)


@pytest.mark.parametrize("section, change, message", [
    ("sampling", {"guidance": -1.0}, "SamplingConfig.guidance must be a number >= 0"),
    ("sampling", {"guidance": "high"}, "SamplingConfig.guidance must be a number"),
    ("sampling", {"steps": 0}, "SamplingConfig.steps must be an integer >= 1"),
    ("sampling", {"steps": 10**9}, "'sampling.steps' must be in"),
    ("sampling", {"eta": 0.5}, "SamplingConfig: unknown keys ['eta']"),
    ("denoiser", {"wings": 2}, "DenoiserConfig: unknown keys ['wings']"),
    ("diffusion", {"schedule_kind": "cosine"}, "DiffusionConfig: unknown keys"),
    ("feature_spec", {"hop": 160}, "FeatureSpec: unknown keys ['hop']"),
    ("motion_normalizer", {"median": [0.0]}, "Normalizer: unknown keys ['median']"),
])
def test_unusable_config_sections_are_one_clear_line(tmp_path, section, change, message):
    path = _save(tmp_path / "c", _model(), _model())
    config = json.loads((path / "config.json").read_text())
    config[section] = {**config[section], **change}
    (path / "config.json").write_text(json.dumps(config))
    with pytest.raises(ckpt.CheckpointError) as err:
        ckpt.load_checkpoint(path)
    text = str(err.value)
    assert message in text and "\n" not in text and len(text) < 300


def test_wider_model_in_config_is_a_shape_error(tmp_path):
    path = _save(tmp_path / "c", _model(), _model())
    config = json.loads((path / "config.json").read_text())
    config["denoiser"]["width"] = 64
    (path / "config.json").write_text(json.dumps(config))
    with pytest.raises(ckpt.CheckpointError, match="has shape"):
        ckpt.load_checkpoint(path)


def test_missing_path_and_file_instead_of_folder(tmp_path):
    with pytest.raises(ckpt.CheckpointError, match="no such checkpoint"):
        ckpt.load_checkpoint(tmp_path / "absent")
    (tmp_path / "f.safetensors").write_bytes(b"x")
    with pytest.raises(ckpt.CheckpointError, match="is a folder"):
        ckpt.load_checkpoint(tmp_path / "f.safetensors")


def _adam_steps(model: torch.nn.Module, opt: torch.optim.Optimizer, n: int, seed: int):
    g = torch.Generator().manual_seed(seed)
    for _ in range(n):
        x, t, a = _inputs(model, int(torch.randint(0, 1000, (1,), generator=g)))
        opt.zero_grad()
        model(x, t, a).square().mean().backward()
        opt.step()


def test_optimizer_state_round_trip_continues_identically(tmp_path):
    model = _model("tiny", dropout=0.0)
    opt = torch.optim.AdamW(model.parameters(), lr=1e-3)
    _adam_steps(model, opt, 3, seed=0)
    ckpt.save_training_state(tmp_path, opt, {"step": 3, "world_size": 1})
    twin = _model("tiny", dropout=0.0)
    twin.load_state_dict(model.state_dict())
    twin_opt = torch.optim.AdamW(twin.parameters(), lr=1e-3)
    state = ckpt.load_training_state(tmp_path, twin_opt)
    assert state == {"step": 3, "world_size": 1}
    _adam_steps(model, opt, 2, seed=1)
    _adam_steps(twin, twin_opt, 2, seed=1)
    for (k, a), b in zip(model.state_dict().items(), twin.state_dict().values(), strict=True):
        assert torch.equal(a, b), k
    assert not list(tmp_path.rglob("*.pt")) and not list(tmp_path.rglob("*.pkl"))


def test_rng_states_round_trip(tmp_path):
    g = torch.Generator().manual_seed(5)
    torch.manual_seed(11)
    np.random.seed(12)  # noqa: NPY002
    random.seed(13)
    ckpt.save_rank_rng(tmp_path, 1, {"noise": g})
    want = (torch.rand(4), torch.rand(4, generator=g), np.random.rand(4),  # noqa: NPY002
            random.random())
    torch.manual_seed(0)
    np.random.seed(0)  # noqa: NPY002
    random.seed(0)
    g.manual_seed(0)
    ckpt.load_rank_rng(tmp_path, 1, {"noise": g})
    got = (torch.rand(4), torch.rand(4, generator=g), np.random.rand(4),  # noqa: NPY002
           random.random())
    assert torch.equal(got[0], want[0]) and torch.equal(got[1], want[1])
    assert np.array_equal(got[2], want[2]) and got[3] == want[3]
    with pytest.raises(ckpt.CheckpointError, match="rank 0"):
        ckpt.load_rank_rng(tmp_path, 0)


def test_the_command_exports_and_refuses_what_is_not_a_checkpoint(tmp_path, capsys):
    from elgar_phys.cli import main

    _save(tmp_path / "run", _model("compact", seed=0), _model("compact", seed=1))
    assert main(["checkpoint", "export", str(tmp_path / "run"), str(tmp_path / "ship")]) == 0
    assert sorted(p.name for p in (tmp_path / "ship").iterdir()) == ["config.json",
                                                                    "ema.safetensors"]
    (tmp_path / "empty").mkdir()
    assert main(["checkpoint", "export", str(tmp_path / "empty"), str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "elgar-phys: error:" in err
