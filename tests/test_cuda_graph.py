"""CUDA-graph replay of the long-form sampler's window predictor."""

from __future__ import annotations

import pytest
import torch

from elgar_phys.model.cuda_graph import GraphedPredictor
from elgar_phys.model.denoiser import Denoiser, DenoiserConfig
from elgar_phys.model.diffusion import Diffusion, DiffusionConfig
from elgar_phys.model.longform import sample_long


def _sample(device: str, cuda_graphs: bool, dtype: torch.dtype | None = None) -> torch.Tensor:
    torch.manual_seed(0)
    model = Denoiser(DenoiserConfig(width=64, depth=2, heads=4, audio_dim=12, motion_dim=9,
                                    window=30)).to(device).eval()
    for p in model.parameters():  # adaLN-Zero starts at an identity: make the blocks count
        p.data.add_(0.05 * torch.randn_like(p))
    features = torch.randn(100, 12, generator=torch.Generator().manual_seed(1)).to(device)
    g = torch.Generator(device=device).manual_seed(2)
    with torch.no_grad(), model.computing_in(dtype) as m:
        return sample_long(m, Diffusion(DiffusionConfig()), features, window=30, overlap=24,
                           steps=8, generator=g, chunk_windows=8, batch_windows=4,
                           cuda_graphs=cuda_graphs)


def test_off_the_gpu_the_predictor_runs_eagerly_and_the_sample_is_unchanged():
    calls = []

    def predict(x, t):
        calls.append(1)
        return 2 * x

    graphed = GraphedPredictor(predict)
    x, t = torch.ones(2, 3), torch.zeros(2, dtype=torch.long)
    for _ in range(3):
        assert torch.equal(graphed(x, t), 2 * x)
    assert len(calls) == 3 and not graphed.captured
    assert torch.equal(_sample("cpu", True), _sample("cpu", False))


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
@pytest.mark.parametrize("dtype", [None, torch.bfloat16])
def test_graphed_sampling_matches_eager_sampling_on_the_gpu(dtype):
    # Three chunks of windows (8 at a time, the last in-painting the previous one's final
    # frames), each captured once: the replays give the eager kernels' results.
    eager, graphed = _sample("cuda", False, dtype), _sample("cuda", True, dtype)
    assert torch.isfinite(graphed).all()
    assert (graphed - eager).abs().max().item() <= (1e-5 if dtype is None else 2e-2)
