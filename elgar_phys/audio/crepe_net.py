"""CREPE's network over one-dimensional convolutions, with torchcrepe's shipped weights.

torchcrepe writes every layer as a 2-D convolution with a (k, 1) kernel over a (B, C, L, 1)
tensor. On a CPU that path is much slower than the same arithmetic as a 1-D convolution
(`benchmarks/bench_f0.py --networks`), and CREPE-full's second layer is most of the check's
time. This module holds the same layers, weights and order of operations (pad, convolve, ReLU,
batch norm, max-pool by two, six times; then the classifier and a sigmoid), so its activations
equal torchcrepe's up to float rounding (`tests/test_crepe_net.py`).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

LAYERS = 6
FIRST_PADDING = (254, 254)  # layer 1 (kernel 512, stride 4) keeps 256 of the 1024 samples
PADDING = (31, 32)  # kernel 64, stride 1: "same" length
BATCH_NORM_EPS = 0.0010000000474974513  # torchcrepe's (converted from the Keras model)


class CrepeNet(torch.nn.Module):
    """(B, 1024) normalised 16 kHz frames -> (B, 360) pitch-bin activations in [0, 1]."""

    def __init__(self, state: dict[str, torch.Tensor]):
        super().__init__()
        self.convs = torch.nn.ModuleList()
        self.norms = torch.nn.ModuleList()
        for i in range(1, LAYERS + 1):
            weight = state[f"conv{i}.weight"]  # (out, in, k, 1)
            conv = torch.nn.Conv1d(weight.shape[1], weight.shape[0], weight.shape[2],
                                   stride=4 if i == 1 else 1)
            conv.weight.data.copy_(weight[..., 0])
            conv.bias.data.copy_(state[f"conv{i}.bias"])
            norm = torch.nn.BatchNorm1d(weight.shape[0], eps=BATCH_NORM_EPS)
            for key in ("weight", "bias", "running_mean", "running_var"):
                getattr(norm, key).data.copy_(state[f"conv{i}_BN.{key}"])
            self.convs.append(conv)
            self.norms.append(norm)
        classifier = state["classifier.weight"]
        self.classifier = torch.nn.Linear(classifier.shape[1], classifier.shape[0])
        self.classifier.weight.data.copy_(classifier)
        self.classifier.bias.data.copy_(state["classifier.bias"])
        self.eval()

    def forward(self, frames: torch.Tensor) -> torch.Tensor:
        x = frames[:, None, :]
        for i, (conv, norm) in enumerate(zip(self.convs, self.norms, strict=True)):
            x = F.pad(x, FIRST_PADDING if i == 0 else PADDING)
            x = F.max_pool1d(norm(F.relu(conv(x))), 2, 2)
        # torchcrepe flattens (B, L, C): position-major, as the classifier was trained.
        return torch.sigmoid(self.classifier(x.transpose(1, 2).reshape(len(frames), -1)))
