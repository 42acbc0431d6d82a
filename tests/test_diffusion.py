"""Diffusion schedule, DDIM with CFG, in-painting, x0 guidance and long-form sampling."""

from __future__ import annotations

import math

import pytest
import torch

from elgar_phys.model.denoiser import Denoiser, DenoiserConfig, EncodedAudio
from elgar_phys.model.diffusion import Diffusion, DiffusionConfig
from elgar_phys.model.longform import blend_weights, sample_long, sample_many, window_starts

torch.set_num_threads(1)
A = 6


def _model(seed: int = 0, **overrides) -> Denoiser:
    torch.manual_seed(seed)
    model = Denoiser(DenoiserConfig.named("tiny", audio_dim=A, **overrides))
    for p in model.parameters():
        torch.nn.init.normal_(p, std=0.1)
    return model.eval()


def test_cosine_schedule() -> None:
    d = Diffusion()
    ab = d.alphas_cumprod
    assert len(ab) == 1000
    assert torch.all(ab[1:] < ab[:-1])
    # Nichol & Dhariwal: alpha_bar(t) = f(t) / f(0), f(t) = cos^2((t/T + s) / (1 + s) pi/2).
    f = [math.cos((u + 0.008) / 1.008 * math.pi / 2) ** 2 for u in (0.0, 0.5)]
    assert ab[499].item() == pytest.approx(f[1] / f[0], rel=1e-6)
    assert ab[-1] < 1e-4 and ab[0] > 0.999


def test_q_sample_moments() -> None:
    d = Diffusion()
    x0 = torch.full((4000, 1, 1), 2.0, dtype=torch.float64)
    t = torch.full((4000,), 300)
    g = torch.Generator().manual_seed(0)
    xt = d.q_sample(x0, t, torch.randn(x0.shape, generator=g, dtype=torch.float64))
    ab = d.alphas_cumprod[300].item()
    assert xt.mean().item() == pytest.approx(2.0 * math.sqrt(ab), abs=0.05)
    assert xt.std().item() == pytest.approx(math.sqrt(1 - ab), abs=0.05)


def test_training_prediction_drops_about_ten_percent() -> None:
    d = Diffusion()
    model = _model()
    g = torch.Generator().manual_seed(0)
    pred = d.training_prediction(model, torch.randn(400, 4, 309), torch.randn(400, 4, A), g)
    assert pred.x0_hat.shape == (400, 4, 309) and torch.isfinite(pred.x0_hat).all()
    assert 0 <= int(pred.t.min()) and int(pred.t.max()) < 1000
    assert 0.05 < pred.drop_cond.float().mean().item() < 0.15


def test_ddim_is_reproducible_for_a_seed() -> None:
    d, model = Diffusion(), _model()
    audio = torch.randn(2, 16, A)

    def run(seed: int) -> torch.Tensor:
        return d.ddim_sample(model, audio, steps=8, guidance=1.5,
                             generator=torch.Generator().manual_seed(seed))

    a, b, c = run(3), run(3), run(4)
    assert a.shape == (2, 16, 309) and torch.isfinite(a).all()
    torch.testing.assert_close(a, b, rtol=0, atol=0)
    assert (a - c).abs().max() > 1e-3


def test_cfg_combination_is_the_papers() -> None:
    d, model = Diffusion(), _model(1)
    x, t, audio = torch.randn(3, 10, 309), torch.tensor([900, 400, 10]), torch.randn(3, 10, A)
    with torch.no_grad():
        fc = model(x, t, audio)
        fu = model(x, t, audio, drop_cond=torch.ones(3, dtype=torch.bool))
        guided = d.guided_x0(model, x, t, d.encode_condition(model, audio, 2.5), 2.5)
        plain = d.guided_x0(model, x, t, d.encode_condition(model, audio, 0.0), 0.0)
    torch.testing.assert_close(guided, 3.5 * fc - 2.5 * fu, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(plain, fc, atol=1e-6, rtol=1e-6)
    assert (guided - fc).abs().max() > 1e-3


def test_cfg_with_zero_weight_samples_the_conditional_model() -> None:
    d, model = Diffusion(), _model(2)
    audio = torch.randn(1, 12, A)
    g = torch.Generator().manual_seed(5)
    sampled = d.ddim_sample(model, audio, steps=6, guidance=0.0, generator=g)
    # The same DDIM loop by hand, conditional model only.
    g = torch.Generator().manual_seed(5)
    x = torch.randn((1, 12, 309), generator=g)
    ts = d.ddim_timesteps(6)
    with torch.no_grad():
        for i, t in enumerate(ts):
            x0 = model(x, torch.tensor([t]), audio)
            ab = d.alphas_cumprod[t].float()
            ab_prev = d.alphas_cumprod[ts[i + 1]].float() if i + 1 < len(ts) else torch.tensor(1.)
            eps = (x - ab.sqrt() * x0) / (1 - ab).sqrt()
            x = ab_prev.sqrt() * x0 + (1 - ab_prev).sqrt() * eps
    torch.testing.assert_close(sampled, x, atol=1e-4, rtol=1e-4)


def test_inpainting_keeps_the_known_frames() -> None:
    d, model = Diffusion(), _model(3)
    audio = torch.randn(2, 20, A)
    known = torch.randn(2, 20, 309)
    mask = torch.zeros(2, 20, 1)
    mask[:, :7] = 1
    out = d.ddim_sample(model, audio, steps=5, known=known, known_mask=mask,
                        generator=torch.Generator().manual_seed(0))
    torch.testing.assert_close(out[:, :7], known[:, :7], rtol=0, atol=0)
    assert (out[:, 7:] - known[:, 7:]).abs().mean() > 0.1


def test_x0_guidance_pulls_toward_its_target() -> None:
    d, model = Diffusion(), _model(4)
    audio = torch.randn(1, 10, A)
    target = torch.full((1, 10, 309), 0.7)
    seen = []

    def guide(x0_hat: torch.Tensor, i: int) -> torch.Tensor:
        seen.append(i)
        x = x0_hat.clone().requires_grad_(True)
        cost = 0.5 * ((x - target) ** 2).sum()
        return torch.autograd.grad(cost, x)[0]

    g = lambda: torch.Generator().manual_seed(0)  # noqa: E731
    free = d.ddim_sample(model, audio, steps=5, generator=g())
    pulled = d.ddim_sample(model, audio, steps=5, generator=g(), x0_guidance=guide,
                           x0_guidance_scale=0.5)
    assert seen == list(range(5))
    assert (pulled - target).abs().mean() < 0.6 * (free - target).abs().mean()


def test_window_starts_and_weights() -> None:
    assert window_starts(150, 150, 30) == [0]
    assert window_starts(151, 150, 30) == [0, 30]
    assert window_starts(10, 150, 30) == [0]
    s = window_starts(1000, 150, 30)
    assert s[-1] + 150 >= 1000 and s[-2] + 150 < 1000
    assert set(torch.tensor(s).diff().tolist()) == {30}
    w = blend_weights(150, 120)
    assert torch.all(w > 0) and w[0] < w[30] < w[74]
    torch.testing.assert_close(w, w.flip(0))


@pytest.mark.parametrize("frames", [1, 149, 187, 401])
def test_long_form_length_and_finite(frames: int) -> None:
    d, model = Diffusion(), _model(5)
    out = sample_long(model, d, torch.randn(frames, A), window=40, overlap=30, steps=3,
                      generator=torch.Generator().manual_seed(0), chunk_windows=5,
                      batch_windows=3)
    assert out.shape == (frames, 309) and torch.isfinite(out).all()


class WindowMeanModel(torch.nn.Module):
    """Predicts, for every frame, the mean of its window's audio: one constant per window."""

    def __init__(self):
        super().__init__()
        self.config = DenoiserConfig.named("tiny", audio_dim=1)

    def encode_audio(self, audio, drop_cond=None) -> EncodedAudio:
        return EncodedAudio(audio, audio.mean(1))

    def forward_encoded(self, x_t, t, audio: EncodedAudio) -> torch.Tensor:
        return audio.pooled[:, None, :].expand(-1, x_t.shape[1], 309)


def test_long_form_blends_across_window_joins() -> None:
    """Windows that disagree by a whole unit each join without a step; chunking changes little."""
    d = Diffusion()
    frames, window, overlap = 300, 40, 30
    # Audio that makes consecutive windows' predictions differ by ~1 (a ramp of slope 1/hop).
    feats = (torch.arange(frames, dtype=torch.float32) / (window - overlap))[:, None]
    kw = dict(window=window, overlap=overlap, steps=4, guidance=0.0)
    one = sample_long(WindowMeanModel(), d, feats, chunk_windows=100,
                      generator=torch.Generator().manual_seed(0), **kw)
    chunked = sample_long(WindowMeanModel(), d, feats, chunk_windows=5,
                          generator=torch.Generator().manual_seed(0), **kw)
    jumps = (one[1:, 0] - one[:-1, 0]).abs()
    assert jumps.max() < 0.35  # windows differ by 1.0 each; joins are blended
    # The predictions ignore x_t, so chunks must reproduce the single pass exactly.
    torch.testing.assert_close(chunked, one, atol=1e-5, rtol=1e-5)
    # Each window predicts its centre's ramp value; the symmetric tent blend of the windows
    # covering a frame recovers the ramp there (away from the ends, where windows are missing).
    mid = torch.arange(100, 200)
    assert (one[mid, 0] - feats[mid, 0]).abs().max() < 0.1


def test_long_form_is_reproducible() -> None:
    d, model = Diffusion(), _model(6)
    f = torch.randn(90, A)
    a = sample_long(model, d, f, window=30, overlap=20, steps=3,
                    generator=torch.Generator().manual_seed(1))
    b = sample_long(model, d, f, window=30, overlap=20, steps=3,
                    generator=torch.Generator().manual_seed(1))
    torch.testing.assert_close(a, b, rtol=0, atol=0)


def test_recordings_sampled_together_are_each_the_one_sampled_alone() -> None:
    """Timelines end to end in one loop: no frame of one recording leaks into another's, and
    each keeps its own generator's noise, so each equals its own `sample_long`."""
    d, model = Diffusion(), _model(8)
    lengths = (25, 70, 41)  # one window, several, and a last one past the end
    feats = [torch.randn(n, A, generator=torch.Generator().manual_seed(n)) for n in lengths]
    kw = dict(window=30, overlap=20, steps=3, guidance=1.5)
    alone = [sample_long(model, d, f, generator=torch.Generator().manual_seed(3),
                         chunk_windows=64, batch_windows=4, **kw) for f in feats]
    together = sample_many(model, d, feats, [torch.Generator().manual_seed(3) for _ in feats],
                           batch_windows=5, **kw)
    assert [x.shape for x in together] == [(n, 309) for n in lengths]
    for a, b in zip(alone, together, strict=True):
        torch.testing.assert_close(b, a, atol=1e-5, rtol=1e-5)
    # Another neighbour changes nothing of the first recording's sample.
    swapped = sample_many(model, d, [feats[0], feats[2]],
                          [torch.Generator().manual_seed(3) for _ in range(2)], **kw)
    torch.testing.assert_close(swapped[0], alone[0], atol=1e-5, rtol=1e-5)


def test_config_round_trip() -> None:
    cfg = DiffusionConfig(steps=500)
    assert DiffusionConfig.from_dict(cfg.to_dict()) == cfg
    with pytest.raises(ValueError):
        DiffusionConfig(schedule="sigmoid")


def test_cached_cross_attention_keys_change_nothing() -> None:
    """The sampler's keys and values computed once per condition equal the per-step ones."""
    model = _model(7).eval()
    x, t, audio = torch.randn(2, 10, 309), torch.tensor([700, 30]), torch.randn(2, 10, A)
    with torch.no_grad():
        enc = model.encode_audio(audio)
        cached = model.cache_keys(enc)
        assert cached.cross_kv is not None and len(cached.cross_kv) == len(model.blocks)
        torch.testing.assert_close(model.forward_encoded(x, t, cached),
                                   model.forward_encoded(x, t, enc), rtol=0, atol=1e-6)
        pair = EncodedAudio.cat([cached, cached])
        torch.testing.assert_close(pair.cross_kv[0][:, 2:], cached.cross_kv[0])
