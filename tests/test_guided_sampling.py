"""Guided sampling (`generate --refine`): each chunk of a long input is guided on its own frames
and targets; guidance lowers the physics objective; seeded runs repeat; strength 0 is the
unguided sample; the CLI's guidance flags."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from tiny_checkpoint import save_tiny_checkpoint

from elgar_phys.audio.features import FeatureSpec, contact_columns, pitch_columns
from elgar_phys.audio.targets import targets_from_f0
from elgar_phys.cli import main
from elgar_phys.errors import UsageError
from elgar_phys.model.checkpoint import load_checkpoint
from elgar_phys.model.denoiser import Denoiser, DenoiserConfig
from elgar_phys.model.diffusion import Diffusion
from elgar_phys.model.longform import sample_long
from elgar_phys.model.normalizer import Normalizer
from elgar_phys.motion.file import load_motion, to_model_vector
from elgar_phys.physics.guidance import (
    GuidanceConfig,
    SamplingGuidance,
    default_guidance_objective,
    targets_window,
)
from elgar_phys.physics.objective import PhysicsObjective
from elgar_phys.pipeline import generate as gen

torch.set_num_threads(1)
SPEC = FeatureSpec()
# A 140-frame clip in 60-frame windows every 30 frames (starts 0, 30, 60, 90), three windows a
# chunk: the first chunk's timeline covers frames 0-119, the second (windows 60 and 90, the
# frames before 90 known) frames 60-149, ten past the clip's end.
FRAMES, WINDOW, OVERLAP, CHUNK = 140, 60, 30, 3
CHUNKS = [(0, 120), (60, 90)]


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory) -> Path:
    """An untrained tiny model with its motion statistics at the demo performance, so samples
    are poses with a bow for the objective to judge."""
    # A wider motion std than test_generate's: guidance needs room to act.
    return save_tiny_checkpoint(tmp_path_factory.mktemp("ckpt") / "tiny", SPEC, window=WINDOW,
                                motion_std=0.05)


@pytest.fixture(scope="module")
def model(checkpoint):
    return load_checkpoint(checkpoint)


def _scale_features(frames: int = FRAMES) -> tuple[np.ndarray, np.ndarray]:
    """(features, f0): a slow scale of stopped notes on the D and A strings, 10 frames a note."""
    rng = np.random.default_rng(1)
    feats = rng.normal(0, 1, (frames, SPEC.dim)).astype(np.float32)
    semis = np.array([2, 4, 5, 7, 9, 11, 12, 14])[(np.arange(frames) // 10) % 8]
    f0 = 146.83 * 2.0 ** (semis / 12.0)
    cols = SPEC.slices()
    feats[:, cols["pitch"]] = pitch_columns(f0, np.full(frames, 0.9), np.ones(frames, bool))
    feats[:, cols["contact"]] = contact_columns(f0, np.ones(frames, bool))
    return feats, f0


def _config(**kw) -> gen.GenerateConfig:
    return gen.GenerateConfig(steps=4, overlap=OVERLAP, chunk_windows=CHUNK, **kw)


EVERY_STEP = dict(enabled=True, strength=1e-5, start=1.0, every=1)  # every step guided


class _PullToF0:
    """A stand-in objective: each frame's first component pulled to f0 / 100 of the targets it
    is given (per-frame mean, as PhysicsObjective), recording what it saw."""

    def __init__(self):
        self.seen: list[tuple[tuple[int, ...], np.ndarray]] = []

    def __call__(self, x, targets, refresh=None):
        self.seen.append((tuple(x.shape), targets.f0_hz.copy()))
        goal = torch.as_tensor(targets.f0_hz / 100.0, dtype=x.dtype)
        return {"total": ((x[..., 0] - goal) ** 2).mean()}


def _pulled(f0: np.ndarray, factory=None):
    """sample_long of a random tiny model with the stand-in objective's guidance (strength
    0.5: each guided x̂0 lands on the goal), through `factory(guidance)` when given."""
    torch.manual_seed(0)
    model = Denoiser(DenoiserConfig.named("tiny", audio_dim=6, window=WINDOW)).eval()
    diffusion = Diffusion()
    obj = _PullToF0()
    guide = SamplingGuidance(GuidanceConfig(enabled=True, strength=0.5, schedule="constant",
                                            start=1.0, every=1, max_norm=1e6),
                             targets_from_f0(f0), Normalizer.identity(309),
                             diffusion.ddim_timesteps(3), diffusion.num_steps, objective=obj)
    calls: list[tuple[int, int]] = []

    def recording(start: int, length: int):
        calls.append((start, length))
        return guide(start, length)

    out = sample_long(model, diffusion, torch.randn(len(f0), 6, generator=torch.Generator()
                                                    .manual_seed(1)),
                      window=WINDOW, overlap=OVERLAP, steps=3, guidance=0.0,
                      generator=torch.Generator().manual_seed(2), chunk_windows=CHUNK,
                      chunk_guidance=factory(recording) if factory else recording)
    return out, calls, obj, guide


def test_each_chunk_is_guided_on_its_own_frames_and_targets():
    f0 = 100.0 + np.arange(FRAMES, dtype=np.float64)  # a different pitch on every frame
    out, calls, obj, guide = _pulled(f0)
    assert calls == CHUNKS
    assert guide.calls == 3 * len(CHUNKS) == len(obj.seen)
    for k, (start, length) in enumerate(CHUNKS):
        for shape, seen in obj.seen[3 * k: 3 * k + 3]:
            expect = np.zeros(length)  # past the clip: unvoiced
            stop = min(start + length, FRAMES)
            expect[: stop - start] = f0[start:stop]
            assert shape == (1, length, 309)
            np.testing.assert_array_equal(seen, expect)
    # Every frame of the clip ends on its own goal, also where the chunks meet.
    np.testing.assert_allclose(out[:, 0].numpy(), f0 / 100.0, rtol=0, atol=1e-4)
    # Told the wrong place (every chunk at frame 0), the second chunk misses its goals.
    wrong, _, _, _ = _pulled(f0, lambda rec: lambda start, length: rec(0, length))
    assert np.abs(wrong[90:, 0].numpy() - f0[90:] / 100.0).min() > 0.5


def test_targets_window_pads_past_the_clip():
    f0 = np.array([0.0, 150.0, 160.0, 170.0, 180.0])
    full = targets_from_f0(f0)
    cut = targets_window(full, 3, 4)
    assert cut.num_frames == 4
    np.testing.assert_array_equal(cut.f0_hz, [170.0, 180.0, 0.0, 0.0])
    np.testing.assert_array_equal(cut.voiced, [True, True, False, False])
    np.testing.assert_array_equal(cut.mask[:2], full.mask[3:])
    np.testing.assert_array_equal(cut.candidates[:2], full.candidates[3:])
    assert not cut.mask[2:].any() and np.isnan(cut.candidates[2:]).all()


def test_step_weights_follow_schedule_start_and_every():
    ts = Diffusion().ddim_timesteps(10)  # 999, 888, ..., 111, 0
    w = GuidanceConfig(enabled=True, schedule="linear", start=0.35, every=2).step_weights(ts, 1000)
    # Below 35 % of the diffusion time: t = 333, 222, 111, 0; every other one back from t = 0.
    np.testing.assert_allclose(w, [0] * 7 + [1 - 0.222, 0, 1.0])
    assert GuidanceConfig(enabled=True, strength=0.0).step_weights(ts, 1000) == [0.0] * 10
    assert GuidanceConfig().step_weights(ts, 1000) == [0.0] * 10  # off by default
    assert GuidanceConfig(enabled=False).step_weights(ts, 1000) == [0.0] * 10


def _objective(motion, f0, config=None) -> float:
    x = to_model_vector(motion).float()
    with torch.no_grad():
        return float(PhysicsObjective(config=config)(x, targets_from_f0(f0),
                                                     refresh=True)["total"])


def test_guidance_lowers_the_objective_and_repeats_for_a_seed(model):
    feats, f0 = _scale_features()
    free = gen.generate_detailed(features=feats, checkpoint=model, config=_config())
    guided = gen.generate_detailed(features=feats, checkpoint=model, refine=True,
                                   config=_config(guide=GuidanceConfig(**EVERY_STEP),
                                                  refine_steps=0))
    assert guided.guidance.calls == 4 * len(CHUNKS)
    assert guided.refine_info is None and guided.before_refine is None
    # Measured by the objective the guidance follows (its bow terms are the projection's / 10).
    guiding = default_guidance_objective()
    before, after = _objective(free.motion, f0, guiding), _objective(guided.motion, f0, guiding)
    assert after < 0.7 * before, (before, after)
    again = gen.generate_detailed(features=feats, checkpoint=model, refine=True,
                                  config=_config(guide=GuidanceConfig(**EVERY_STEP),
                                                 refine_steps=0))
    np.testing.assert_array_equal(again.motion.poses, guided.motion.poses)
    np.testing.assert_array_equal(again.motion.bow_dir, guided.motion.bow_dir)
    other = gen.generate_detailed(features=feats, checkpoint=model, refine=True,
                                  config=_config(seed=1, guide=GuidanceConfig(**EVERY_STEP),
                                                 refine_steps=0))
    assert not np.allclose(other.motion.poses, guided.motion.poses)


def test_strength_zero_is_the_unguided_sample(model):
    feats, _ = _scale_features()
    free = gen.generate_detailed(features=feats, checkpoint=model, config=_config())
    zero = gen.generate_detailed(features=feats, checkpoint=model, refine=True,
                                 config=_config(guide=GuidanceConfig(**{**EVERY_STEP,
                                                                        "strength": 0.0}),
                                                refine_steps=0))
    assert zero.guidance is None
    np.testing.assert_array_equal(zero.motion.poses, free.motion.poses)
    np.testing.assert_array_equal(zero.motion.contact_string, free.motion.contact_string)


def test_guided_then_projected(model):
    feats, f0 = _scale_features(60)
    r = gen.generate_detailed(features=feats, checkpoint=model, refine=True,
                              config=_config(guide=GuidanceConfig(**EVERY_STEP), refine_steps=3))
    assert r.guidance.calls == 4 and r.refine_info.steps == 3
    assert set(r.timings) == {"model", "features", "sampling", "targets", "refine"}
    # The projection starts from the guided sample and lowers the objective further.
    assert _objective(r.motion, f0) < _objective(r.before_refine, f0)


@pytest.mark.parametrize("kw, message", [
    ({"strength": -1.0}, "GuidanceConfig.strength"),
    ({"strength": float("nan")}, "GuidanceConfig.strength"),
    ({"schedule": "exponential"}, "GuidanceConfig.schedule"),
    ({"start": 0.0}, "GuidanceConfig.start"),
    ({"max_norm": 0.0}, "GuidanceConfig.max_norm"),
    ({"every": 0}, "GuidanceConfig.every"),
])
def test_bad_guidance_settings_are_usage_errors(kw, message):
    with pytest.raises(UsageError, match=message):
        GuidanceConfig(**kw)


def test_cli_generates_with_guidance(checkpoint, tmp_path, capsys):
    feats = tmp_path / "f.npy"
    np.save(feats, _scale_features(40)[0])
    out = tmp_path / "m.npz"
    code = main(["generate", "--features", str(feats), "--checkpoint", str(checkpoint),
                 "-o", str(out), "--steps", "3", "--refine", "--refine-steps", "2",
                 "--guide-strength", "1e-5", "--guide-schedule", "cosine", "--guide-every",
                 "1", "--guide-start", "1"])
    printed = capsys.readouterr().out
    assert code == 0 and load_motion(out).num_frames == 40
    assert "guided sampling: 3 objective gradients" in printed
    assert "refined in 2 steps" in printed and "after refinement" in printed
    code = main(["generate", "--features", str(feats), "--checkpoint", str(checkpoint),
                 "-o", str(out), "--steps", "3", "--refine", "--no-guide", "--refine-steps", "2",
                 "--no-check"])
    printed = capsys.readouterr().out
    assert code == 0 and "guided sampling" not in printed and "refined in 2 steps" in printed
    # The projection alone is the default; --guide asks for the guidance at its defaults.
    for flags, guided in (([], False), (["--guide"], True)):
        code = main(["generate", "--features", str(feats), "--checkpoint", str(checkpoint),
                     "-o", str(out), "--steps", "3", "--refine", "--refine-steps", "2",
                     "--no-check", *flags])
        printed = capsys.readouterr().out
        assert code == 0 and ("guided sampling" in printed) == guided, flags


@pytest.mark.parametrize("argv, message", [
    (["--refine", "--guide-schedule", "exp"], "--guide-schedule must be one of"),
    (["--refine", "--guide-strength", "-2"], "--guide-strength must be a number >= 0"),
    (["--refine", "--guide-every", "0"], "--guide-every must be at least 1"),
    (["--refine", "--refine-steps", "-1"], "--refine-steps must be at least 0"),
    (["--guide-strength", "1e-5"], "need --refine"),
    (["--no-guide"], "need --refine"),
    (["--refine", "--no-guide", "--guide-every", "3"], "--no-guide contradicts"),
    (["--guide"], "need --refine"),
    (["--refine", "--no-guide", "--guide"], "--no-guide contradicts"),
])
def test_cli_bad_guidance_flags_are_one_line_and_exit_2(tmp_path, capsys, argv, message):
    code = main(["generate", *argv, "-o", str(tmp_path / "m.npz")])
    err = capsys.readouterr().err.strip()
    assert code == 2 and message in err and "\n" not in err
    assert not (tmp_path / "m.npz").exists()
