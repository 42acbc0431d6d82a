"""Generation: features -> motion with f0 and contact targets; rest on silence; the CLI."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from tiny_checkpoint import save_tiny_checkpoint

from elgar_phys.audio.features import FeatureSpec, contact_columns, pitch_columns
from elgar_phys.cli import main
from elgar_phys.model.checkpoint import CheckpointError
from elgar_phys.motion.file import load_motion
from elgar_phys.pipeline import generate as gen
from elgar_phys.synth.sound import write_wav

torch.set_num_threads(1)
SPEC = FeatureSpec()


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    """An untrained tiny model whose motion statistics sit at the demo performance, so samples
    are plausible poses (the pipeline is under test, not the model)."""
    return save_tiny_checkpoint(tmp_path_factory.mktemp("ckpt") / "tiny", SPEC, window=60,
                                motion_std=0.02)


def _features(frames: int, f0_hz: float | None, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    feats = rng.normal(0, 1, (frames, SPEC.dim)).astype(np.float32)
    f0 = np.full(frames, f0_hz or 0.0)
    voiced = f0 > 0
    cols = SPEC.slices()
    feats[:, cols["pitch"]] = pitch_columns(f0, np.where(voiced, 0.9, 0.1), voiced)
    feats[:, cols["contact"]] = contact_columns(f0, voiced)
    return feats


def test_f0_round_trips_through_the_feature_columns():
    f0 = np.array([0.0, 65.41, 146.83, 440.0, 0.0])
    feats = np.zeros((5, SPEC.dim), np.float32)
    feats[:, SPEC.slices()["pitch"]] = pitch_columns(f0, np.ones(5), f0 > 0)
    got, voiced = gen.f0_from_features(feats, SPEC)
    assert np.array_equal(voiced, f0 > 0)
    assert np.allclose(got, f0, rtol=1e-5)


def test_generated_motion_carries_f0_and_consistent_contact_targets(checkpoint):
    feats = _features(100, 196.0)  # G3: the D string stopped at 3/4, or the G string at 1/2
    feats[70:, SPEC.slices()["pitch"]] = 0.0  # unvoiced tail
    result = gen.generate_detailed(features=feats, checkpoint=checkpoint,
                                   config=gen.GenerateConfig(steps=4))
    m = result.motion
    assert m.num_frames == 100 and m.bow_dir is not None and not result.resting
    assert np.allclose(m.f0[:70], 196.0, rtol=1e-4) and np.all(m.f0[70:] == 0)
    assert np.all(m.contact_string[70:] == -1) and np.all(m.contact_fraction[70:] == 1.0)
    played = m.contact_string[:70]
    assert set(played.tolist()) <= {0, 1, 2}  # strings that can sound G3 in first positions
    open_hz = np.array([65.41, 98.0, 146.83, 220.0])
    # The fraction of the chosen string sounds f0: f_open / fraction = f0.
    assert np.allclose(open_hz[played] / m.contact_fraction[:70], 196.0, rtol=2e-3)
    blocked, _ = gen.with_targets(m, m.f0, m.f0 > 0, block_frames=7)  # FK in blocks
    assert np.array_equal(blocked.contact_string, m.contact_string)
    assert np.array_equal(blocked.contact_fraction, m.contact_fraction)
    same = gen.generate(features=feats, checkpoint=checkpoint, steps=4, seed=0)
    other = gen.generate(features=feats, checkpoint=checkpoint, steps=4, seed=1)
    assert np.array_equal(same.poses, m.poses)
    assert not np.allclose(other.poses, m.poses)


@pytest.mark.parametrize("kind", ["silence", "noise"])
def test_audio_without_playing_gives_the_resting_performer_with_a_warning(checkpoint, tmp_path,
                                                                          kind):
    samples = np.zeros(16000 * 2) if kind == "silence" else \
        np.random.default_rng(0).normal(0, 0.3, 16000 * 2)
    wav = write_wav(tmp_path / f"{kind}.wav", samples, 16000)
    warnings: list[str] = []
    result = gen.generate_detailed(wav, checkpoint=checkpoint,
                                   config=gen.GenerateConfig(steps=2), warn=warnings.append)
    assert result.resting and len(warnings) == 1 and "at rest" in warnings[0]
    m = result.motion
    assert m.num_frames == 60
    assert np.all(m.poses == m.poses[0]) and np.all(m.contact_string == -1)
    demo = load_motion(gen.package_data("demo_scale.npz"))
    assert np.allclose(m.poses[0], demo.poses[0])
    assert m.audio_sha256 is not None and len(m.audio_sha256) == 64


def test_cli_writes_the_motion_and_prints_the_check(checkpoint, tmp_path, capsys):
    feats = tmp_path / "f.npy"
    np.save(feats, _features(45, 220.0))
    out = tmp_path / "m.npz"
    code = main(["generate", "--features", str(feats), "--checkpoint", str(checkpoint),
                 "-o", str(out), "--steps", "3"])
    printed = capsys.readouterr().out
    assert code == 0
    m = load_motion(out)
    assert m.num_frames == 45 and np.allclose(m.f0, 220.0, rtol=1e-4)
    assert "wrote" in printed and "FCD" in printed and "verdict" in printed


@pytest.mark.parametrize("argv, message", [
    (["--checkpoint", "{tmp}/absent"], "no such checkpoint"),
    (["--features", "{tmp}/absent.npy"], "no such file"),
    (["--features", "{tmp}/bad.npy", "--checkpoint", "{ckpt}"], "features are 5-d"),
    (["--config", "nonexistent-model"], "no trained model 'nonexistent-model'"),
    (["--checkpoint", "{ckpt}", "--steps", "0"], "--steps must be at least 1"),
])
def test_cli_bad_input_is_one_line_and_exit_2(checkpoint, tmp_path, capsys, monkeypatch, argv,
                                              message):
    monkeypatch.setenv(gen.MODELS_ENV, str(tmp_path / "models"))
    np.save(tmp_path / "bad.npy", np.zeros((10, 5), np.float32))
    argv = [a.format(tmp=tmp_path, ckpt=checkpoint) for a in argv]
    code = main(["generate", *argv, "-o", str(tmp_path / "m.npz")])
    err = capsys.readouterr().err.strip()
    assert code == 2 and message in err and "\n" not in err
    assert not (tmp_path / "m.npz").exists()


def test_missing_default_model_is_a_clear_error(tmp_path, monkeypatch):
    monkeypatch.setattr(gen, "default_model_dir", lambda: tmp_path / "default_model")
    with pytest.raises(CheckpointError, match="no trained model 'default' shipped"):
        gen.resolve_checkpoint()


def test_precision_setting_resolves_and_rejects_unknown_names() -> None:
    import torch

    from elgar_phys.errors import UsageError
    from elgar_phys.pipeline.generate import GenerateConfig, native_bfloat16

    assert GenerateConfig(precision="float32").compute_dtype() == torch.float32
    assert GenerateConfig(precision="bfloat16").compute_dtype() == torch.bfloat16
    auto = GenerateConfig().compute_dtype()
    assert auto == (torch.bfloat16 if native_bfloat16("cpu") else torch.float32)
    with pytest.raises(UsageError):
        GenerateConfig(precision="float16")


def test_demo_generation_writes_the_plain_and_the_refined_sample(tmp_path, capsys):
    """`elgar-phys demo`'s second half with the shipped model: both samples are written and
    checked against the demo recording, each verdict is printed, and the refined one
    passes."""
    import json

    from elgar_phys.cli.demo import _demo_generation

    if not (gen.default_model_dir() / "config.json").is_file():
        pytest.skip("no shipped model")
    written = _demo_generation(tmp_path, render=False)
    assert written == ["generated.npz", "generated_check.json", "refined.npz",
                       "refined_check.json"]
    verdicts = {name: json.loads((tmp_path / f"{name}_check.json").read_text())
                for name in ("generated", "refined")}
    passed = {k: (v[0] if isinstance(v, list) else v)["passed"] for k, v in verdicts.items()}
    assert passed["refined"]
    plain = "PASS" if passed["generated"] else "FAIL"
    assert f"generated {plain}, refined PASS" in capsys.readouterr().out


def test_the_cli_and_the_library_sample_at_one_guidance_weight():
    """Neither the flags nor GenerateConfig fix the weight and the steps: both leave them to
    the checkpoint, and the shipped one's config.json says the values it has always been
    sampled at (the published figures')."""
    import json

    from elgar_phys.cli import build_parser
    from elgar_phys.model.checkpoint import load_checkpoint
    from elgar_phys.model.diffusion import DDIM_STEPS, GUIDANCE

    args = build_parser().parse_args(["generate", "-o", "motion.npz"])
    assert args.guidance is None and args.steps is None
    assert gen.GenerateConfig().guidance is None and gen.GenerateConfig().steps is None
    shipped = gen.default_model_dir()
    if not (shipped / "config.json").is_file():
        pytest.skip("no shipped model")
    saved = json.loads((shipped / "config.json").read_text())["sampling"]
    assert saved == {"guidance": GUIDANCE, "steps": DDIM_STEPS} == {"guidance": 1.5, "steps": 50}
    config = gen.GenerateConfig(guidance=args.guidance, steps=args.steps).for_model(
        load_checkpoint(shipped))
    assert (config.guidance, config.steps) == (saved["guidance"], saved["steps"])


def _with_sampling(src, dst, sampling):
    """A copy of checkpoint `src` whose config.json has `sampling` (None: no such section,
    as a checkpoint written before it)."""
    import json
    import shutil

    shutil.copytree(src, dst)
    config = json.loads((dst / "config.json").read_text())
    config.pop("sampling", None)
    if sampling is not None:
        config["sampling"] = sampling
    (dst / "config.json").write_text(json.dumps(config))
    return dst


def test_the_checkpoints_sampling_section_is_the_default_of_generate(checkpoint, tmp_path,
                                                                     capsys):
    from elgar_phys.model.checkpoint import load_checkpoint
    from elgar_phys.model.diffusion import SamplingConfig

    assert load_checkpoint(checkpoint).sampling == SamplingConfig()  # what training writes
    own = _with_sampling(checkpoint, tmp_path / "own", {"guidance": 0.25, "steps": 3})
    model = load_checkpoint(own)
    assert model.sampling == SamplingConfig(guidance=0.25, steps=3)
    config = gen.GenerateConfig().for_model(model)
    assert (config.guidance, config.steps) == (0.25, 3)
    given = gen.GenerateConfig(guidance=2.0).for_model(model)  # a value given wins
    assert (given.guidance, given.steps) == (2.0, 3)
    # The sampler runs at them: the library's default sample is the one at w 0.25, 3 steps,
    # and so is the command's.
    feats = _features(40, 196.0)
    default = gen.generate(features=feats, checkpoint=own)
    assert np.array_equal(default.poses,
                          gen.generate(features=feats, checkpoint=own, guidance=0.25,
                                       steps=3).poses)
    assert not np.allclose(default.poses, gen.generate(features=feats, checkpoint=own,
                                                       guidance=1.5, steps=3).poses)
    np.save(tmp_path / "f.npy", feats)
    out = tmp_path / "m.npz"
    assert main(["generate", "--features", str(tmp_path / "f.npy"), "--checkpoint", str(own),
                 "-o", str(out), "--no-check"]) == 0
    capsys.readouterr()
    assert np.allclose(load_motion(out).poses, default.poses, atol=1e-6)
    # A checkpoint written before the section samples as it always did.
    old = load_checkpoint(_with_sampling(checkpoint, tmp_path / "old", None))
    assert old.sampling == SamplingConfig() and (SamplingConfig().guidance, SamplingConfig(
        ).steps) == (1.5, 50)
