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

FIRST_PADDING = (254, 254)  # layer 1 (kernel 512, stride 4) keeps 256 of the 1024 samples
PADDING = (31, 32)  # kernel 64, stride 1: "same" length (torchcrepe pads in its forward pass)


class CrepeNet(torch.nn.Module):
    """(B, 1024) normalised 16 kHz frames -> (B, 360) pitch-bin activations in [0, 1]."""

    def __init__(self, source: torch.nn.Module):
        """The layers of `source`, a loaded `torchcrepe.Crepe`: its weights, strides and batch
        norm constants."""
        super().__init__()
        self.convs = torch.nn.ModuleList()
        self.norms = torch.nn.ModuleList()
        for i in range(1, 7):
            conv2d, norm2d = getattr(source, f"conv{i}"), getattr(source, f"conv{i}_BN")
            out, inp, kernel, _ = conv2d.weight.shape  # (out, in, k, 1)
            conv = torch.nn.Conv1d(inp, out, kernel, stride=conv2d.stride[0])
            conv.weight.data.copy_(conv2d.weight.data[..., 0])
            conv.bias.data.copy_(conv2d.bias.data)
            norm = torch.nn.BatchNorm1d(out, eps=norm2d.eps)
            norm.load_state_dict(norm2d.state_dict())
            self.convs.append(conv)
            self.norms.append(norm)
        self.classifier = torch.nn.Linear(source.classifier.in_features,
                                          source.classifier.out_features)
        self.classifier.load_state_dict(source.classifier.state_dict())
        self.eval()

    def forward(self, frames: torch.Tensor) -> torch.Tensor:
        x = frames[:, None, :]
        for i, (conv, norm) in enumerate(zip(self.convs, self.norms, strict=True)):
            x = F.pad(x, FIRST_PADDING if i == 0 else PADDING)
            x = F.max_pool1d(norm(F.relu(conv(x))), 2, 2)
        # torchcrepe flattens (B, L, C): position-major, as the classifier was trained.
        return torch.sigmoid(self.classifier(x.transpose(1, 2).reshape(len(frames), -1)))
