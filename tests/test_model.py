"""Denoiser: shapes, null condition, adaLN-Zero start, parameter counts of the named configs."""

from __future__ import annotations

import pytest
import torch

from elgar_phys.audio.features import FeatureSpec
from elgar_phys.model.denoiser import Denoiser, DenoiserConfig, count_parameters
from elgar_phys.model.normalizer import Normalizer

torch.set_num_threads(1)


def _randomised(config: DenoiserConfig, seed: int = 0) -> Denoiser:
    """A denoiser with every weight random (the zero-initialised gates would hide the input)."""
    torch.manual_seed(seed)
    model = Denoiser(config)
    for p in model.parameters():
        torch.nn.init.normal_(p, std=0.1)
    return model.eval()


def test_forward_shapes_and_finite() -> None:
    cfg = DenoiserConfig.named("tiny", audio_dim=7)
    model = _randomised(cfg)
    x = torch.randn(3, 20, cfg.motion_dim)
    out = model(x, torch.tensor([0, 500, 999]), torch.randn(3, 20, 7))
    assert out.shape == (3, 20, cfg.motion_dim)
    assert torch.isfinite(out).all()
    assert out.std() > 1e-3


def test_zero_initialised_output_and_gradients_reach_every_block() -> None:
    cfg = DenoiserConfig.named("tiny", audio_dim=5)
    torch.manual_seed(0)
    model = Denoiser(cfg)
    x, a = torch.randn(2, 10, cfg.motion_dim), torch.randn(2, 10, 5)
    out = model(x, torch.tensor([3, 7]), a)
    assert torch.count_nonzero(out) == 0  # adaLN-Zero: the network starts at x0_hat = 0
    ((out - x) ** 2).mean().backward()
    assert model.final.proj.weight.grad.abs().sum() > 0


def test_null_condition_ignores_the_audio_and_differs_from_it() -> None:
    cfg = DenoiserConfig.named("tiny", audio_dim=6)
    model = _randomised(cfg, seed=1)
    x, t = torch.randn(2, 12, cfg.motion_dim), torch.tensor([100, 100])
    a1, a2 = torch.randn(2, 12, 6), torch.randn(2, 12, 6)
    drop = torch.tensor([True, False])
    y1, y2 = model(x, t, a1, drop), model(x, t, a2, drop)
    torch.testing.assert_close(y1[0], y2[0])  # dropped row: audio has no effect
    assert (y1[1] - y2[1]).abs().max() > 1e-3  # conditioned row: it has
    assert (model(x, t, a1)[0] - y1[0]).abs().max() > 1e-3  # null differs from the condition
    # An all-null batch (the sampler's unconditional half) gives the same null rows.
    torch.testing.assert_close(model(x, t, a1, torch.tensor([True, True]))[0], y1[0])


def test_bad_shapes_raise() -> None:
    model = Denoiser(DenoiserConfig.named("tiny", audio_dim=4))
    with pytest.raises(ValueError):
        model(torch.randn(1, 10, 300), torch.tensor([1]), torch.randn(1, 10, 4))
    with pytest.raises(ValueError):
        model(torch.randn(1, 10, 309), torch.tensor([1]), torch.randn(1, 9, 4))


def test_paper_config_has_about_55m_parameters() -> None:
    with torch.device("meta"):
        paper = Denoiser(DenoiserConfig.named("paper", audio_dim=FeatureSpec().dim))
        compact = Denoiser(DenoiserConfig.named("compact", audio_dim=FeatureSpec().dim))
    n = count_parameters(paper)
    assert abs(n - 55e6) / 55e6 < 0.10, n
    assert len(paper.blocks) == 8 and paper.config.width == 512
    assert count_parameters(compact) < n / 4


def test_default_audio_width_is_the_feature_width() -> None:
    assert DenoiserConfig().audio_dim == FeatureSpec().dim


def test_config_round_trip_and_unknown_name() -> None:
    cfg = DenoiserConfig.named("compact", audio_dim=4800)
    assert DenoiserConfig.from_dict(cfg.to_dict()) == cfg
    with pytest.raises(ValueError):
        DenoiserConfig.named("huge")
    with pytest.raises(ValueError):
        DenoiserConfig(width=100, heads=3)


def test_normalizer_round_trip() -> None:
    norm = Normalizer([1.0, -2.0, 0.5], [2.0, 0.0, 4.0])
    x = torch.tensor([[3.0, -2.0, 4.5]], dtype=torch.float64)
    z = norm.normalize(x)
    torch.testing.assert_close(z[0, [0, 2]], torch.tensor([1.0, 1.0], dtype=torch.float64))
    torch.testing.assert_close(norm.denormalize(z), x)
    again = Normalizer.from_dict(norm.to_dict())
    torch.testing.assert_close(again.normalize(x), z)
    assert torch.isfinite(z).all()  # the zero std is floored
    with pytest.raises(ValueError):
        norm.normalize(torch.zeros(2, 4))


def test_cpu_attention_matches_the_fused_kernel() -> None:
    import torch.nn.functional as F

    from elgar_phys.model.denoiser import Attention

    torch.manual_seed(0)
    attn = Attention(32, 4, 0.0).eval()
    x, ctx = torch.randn(2, 15, 32), torch.randn(2, 11, 32)
    q = attn.q(x).view(2, 15, 4, 8).transpose(1, 2)
    k, v = attn.keys_values(ctx)
    fused = F.scaled_dot_product_attention(q, k, v)
    expected = attn.out(fused.transpose(1, 2).reshape(2, 15, 32))
    assert torch.allclose(attn(x, ctx), expected, atol=1e-6)


def test_bfloat16_compute_keeps_the_output_dtype_and_stays_close() -> None:
    cfg = DenoiserConfig.named("tiny", audio_dim=7)
    model = _randomised(cfg)
    x, a, t = torch.randn(2, 20, cfg.motion_dim), torch.randn(2, 20, 7), torch.tensor([10, 900])
    with torch.no_grad():
        full = model(x, t, a)
        model.compute_dtype = torch.bfloat16
        half = model(x, t, a)
        model.compute_dtype = torch.float32  # the same as None: no autocast
        again = model(x, t, a)
    assert half.dtype == torch.float32 and torch.equal(again, full)
    assert 0 < (half - full).abs().max() < 0.05 * full.abs().max()


def test_cpu_bfloat16_samples_through_a_copy_and_leaves_the_model_alone() -> None:
    cfg = DenoiserConfig.named("tiny", audio_dim=7)
    model = _randomised(cfg).eval()
    before = {k: v.clone() for k, v in model.state_dict().items()}
    x, a, t = torch.randn(2, 20, cfg.motion_dim), torch.randn(2, 20, 7), torch.tensor([10, 900])
    with torch.no_grad():
        full = model(x, t, a)
        with model.computing_in(torch.bfloat16) as half_model:
            assert half_model is not model and half_model.weight_dtype == torch.bfloat16
            enc = half_model.cache_keys(half_model.encode_audio(a))
            half = half_model.forward_encoded(x, t, enc)
    assert half.dtype == torch.float32
    assert 0 < (half - full).abs().max() < 0.05 * full.abs().max()
    assert model.weight_dtype == torch.float32 and model.compute_dtype is None
    assert all(torch.equal(v, model.state_dict()[k]) for k, v in before.items())
