"""The denoiser f_theta(x_t, t, c): DiT blocks with adaLN-Zero and cross-attention to audio.

Each block modulates its self-attention (over the motion window), cross-attention (to the
encoded audio sequence) and feed-forward sub-layers with shift/scale/gate vectors regressed from
the conditioning vector (timestep embedding + pooled audio); the gates start at zero, so every
block starts as the identity (DiT's adaLN-Zero). The audio goes through a linear projection and
a few transformer encoder layers once per sample: `encode_audio` is separate from `forward` so
a sampler can encode once and reuse it at every step. Classifier-free guidance uses a learned
null condition that replaces the encoded audio sequence and its pooled vector.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Iterator
from contextlib import contextmanager, nullcontext
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from elgar_phys.audio.features import FeatureSpec
from elgar_phys.core.config import ConfigDict
from elgar_phys.motion.file import MODEL_DIM


@dataclass(frozen=True)
class DenoiserConfig(ConfigDict):
    motion_dim: int = MODEL_DIM
    audio_dim: int = FeatureSpec().dim  # the default features' width
    width: int = 256
    depth: int = 4
    heads: int = 4
    ff_mult: float = 4.0
    dropout: float = 0.1
    window: int = 150
    audio_layers: int = 1  # transformer encoder layers over the projected audio
    audio_ff_mult: float = 2.0
    max_steps: int = 1000  # timestep range the embedding is laid out for

    def __post_init__(self) -> None:
        if self.width % self.heads:
            raise ValueError(f"width {self.width} is not divisible by heads {self.heads}")
        if min(self.motion_dim, self.audio_dim, self.width, self.depth, self.heads) < 1:
            raise ValueError("DenoiserConfig sizes must be positive")

    @classmethod
    def named(cls, name: str, **overrides) -> DenoiserConfig:
        """"paper": 8 blocks of width 512 (~55 M parameters, ELGAR's size); "compact": 4 blocks
        of width 192 (~3.8 M) for CPU sampling, where every frame is sampled in five windows
        (width 256, "compact256", the shipped default's shape, samples 1.4-1.5x slower there);
        "tiny": for tests."""
        presets = {
            "paper": dict(width=512, depth=8, heads=8, ff_mult=3.5, audio_layers=2,
                          audio_ff_mult=1.0),
            "compact": dict(width=192, depth=4, heads=4, ff_mult=2.0, audio_layers=1,
                            audio_ff_mult=2.0),
            # The shipped default's shape (trained as "compact" before width 192).
            "compact256": dict(width=256, depth=4, heads=4, ff_mult=2.0, audio_layers=1,
                               audio_ff_mult=2.0),
            "tiny": dict(width=32, depth=2, heads=2, ff_mult=2.0, audio_layers=1,
                         audio_ff_mult=2.0, dropout=0.0),
        }
        if name not in presets:
            raise ValueError(f"unknown denoiser config {name!r}; choose from {sorted(presets)}")
        return cls(**{**presets[name], **overrides})


def sinusoidal_embedding(positions: torch.Tensor, dim: int, max_period: float = 10000.0
                         ) -> torch.Tensor:
    """(...,) positions -> (..., dim) sin/cos features at geometric frequencies."""
    half = dim // 2
    freqs = torch.exp(-math.log(max_period) * torch.arange(half, device=positions.device,
                                                           dtype=torch.float32) / half)
    args = positions.float()[..., None] * freqs
    emb = torch.cat([torch.cos(args), torch.sin(args)], -1)
    return F.pad(emb, (0, dim - 2 * half))


def softmax_attention(q: torch.Tensor, k: torch.Tensor, v: torch.Tensor, dropout: float = 0.0
                      ) -> torch.Tensor:
    """softmax(q kᵀ / √d) v, the softmax in the scores' own dtype: on the CPU, for sequences as
    short as one 5-s window, faster than the fused kernel (benchmarks/bench_sampling.py
    --compare-attention)."""
    scores = (q @ k.transpose(-1, -2)) * q.shape[-1] ** -0.5
    # PyTorch's CPU softmax of bfloat16 accumulates in float and rounds once: the same
    # probabilities as a float32 copy cast back (6e-5 apart at most, the same error against a
    # float64 reference), 1.36-1.58x faster long-form sampling (bench_sampling.py
    # --compare-softmax --long 60|10).
    weights = torch.softmax(scores, dim=-1)
    if dropout:
        weights = F.dropout(weights, dropout, training=True)
    return weights @ v


class Attention(nn.Module):
    """Multi-head attention with separate query and key/value inputs (self or cross)."""

    plain_on_cpu = True  # softmax_attention on the CPU, the fused kernel elsewhere

    def __init__(self, width: int, heads: int, dropout: float):
        super().__init__()
        self.heads, self.dropout = heads, dropout
        self.q = nn.Linear(width, width)
        self.kv = nn.Linear(width, 2 * width)
        self.out = nn.Linear(width, width)

    def keys_values(self, context: torch.Tensor) -> torch.Tensor:
        """(2, B, heads, T, width / heads): keys and values of `context`."""
        B, T, W = context.shape
        h = self.heads
        return self.kv(context).view(B, T, 2, h, W // h).permute(2, 0, 3, 1, 4)

    def forward(self, x: torch.Tensor, context: torch.Tensor | None,
                kv: torch.Tensor | None = None) -> torch.Tensor:
        """Attend from x to `context`, or to its precomputed `kv` (`keys_values`)."""
        B, T, W = x.shape
        h = self.heads
        q = self.q(x).view(B, T, h, W // h).transpose(1, 2)
        k, v = self.keys_values(context) if kv is None else kv
        dropout = self.dropout if self.training else 0.0
        if q.device.type == "cpu" and self.plain_on_cpu:
            y = softmax_attention(q, k, v, dropout)
        else:
            y = F.scaled_dot_product_attention(q, k, v, dropout_p=dropout)
        return self.out(y.transpose(1, 2).reshape(B, T, W))


def _feed_forward(width: int, mult: float, dropout: float) -> nn.Sequential:
    hidden = int(round(width * mult))
    return nn.Sequential(nn.Linear(width, hidden), nn.GELU(approximate="tanh"),
                         nn.Dropout(dropout), nn.Linear(hidden, width))


def _modulate(x: torch.Tensor, shift: torch.Tensor, scale: torch.Tensor) -> torch.Tensor:
    return x * (1 + scale[:, None]) + shift[:, None]


class DiTBlock(nn.Module):
    """Self-attention, cross-attention and MLP, each as x + gate * f(modulate(norm(x)))."""

    def __init__(self, width: int, heads: int, ff_mult: float, dropout: float):
        super().__init__()
        self.norms = nn.ModuleList(nn.LayerNorm(width, elementwise_affine=False, eps=1e-6)
                                   for _ in range(3))
        self.self_attn = Attention(width, heads, dropout)
        self.cross_attn = Attention(width, heads, dropout)
        self.ff = _feed_forward(width, ff_mult, dropout)
        self.drop = nn.Dropout(dropout)
        self.modulation = nn.Sequential(nn.SiLU(), nn.Linear(width, 9 * width))
        nn.init.zeros_(self.modulation[1].weight)
        nn.init.zeros_(self.modulation[1].bias)

    def forward(self, x: torch.Tensor, cond: torch.Tensor, audio: torch.Tensor,
                audio_kv: torch.Tensor | None = None) -> torch.Tensor:
        mods = self.modulation(cond).chunk(9, dim=-1)
        h = _modulate(self.norms[0](x), mods[0], mods[1])
        x = x + mods[2][:, None] * self.drop(self.self_attn(h, h))
        h = _modulate(self.norms[1](x), mods[3], mods[4])
        x = x + mods[5][:, None] * self.drop(self.cross_attn(h, audio, audio_kv))
        h = _modulate(self.norms[2](x), mods[6], mods[7])
        return x + mods[8][:, None] * self.drop(self.ff(h))


class FinalLayer(nn.Module):
    """adaLN (shift, scale) then a zero-initialised projection to the motion vector."""

    def __init__(self, width: int, out_dim: int):
        super().__init__()
        self.norm = nn.LayerNorm(width, elementwise_affine=False, eps=1e-6)
        self.modulation = nn.Sequential(nn.SiLU(), nn.Linear(width, 2 * width))
        self.proj = nn.Linear(width, out_dim)
        for lin in (self.modulation[1], self.proj):
            nn.init.zeros_(lin.weight)
            nn.init.zeros_(lin.bias)

    def forward(self, x: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        shift, scale = self.modulation(cond).chunk(2, dim=-1)
        return self.proj(_modulate(self.norm(x), shift, scale))


class AudioEncoder(nn.Module):
    """Linear projection + positional encoding + transformer encoder layers -> (B, T, width)."""

    def __init__(self, config: DenoiserConfig):
        super().__init__()
        w = config.width
        self.proj = nn.Sequential(nn.Linear(config.audio_dim, w), nn.GELU(approximate="tanh"),
                                  nn.Linear(w, w))
        self.layers = nn.ModuleList(
            nn.TransformerEncoderLayer(w, config.heads, int(round(w * config.audio_ff_mult)),
                                       config.dropout, activation="gelu", batch_first=True,
                                       norm_first=True)
            for _ in range(config.audio_layers))
        self.norm = nn.LayerNorm(w)

    def forward(self, audio: torch.Tensor) -> torch.Tensor:
        pos = sinusoidal_embedding(torch.arange(audio.shape[1], device=audio.device),
                                   self.proj[-1].out_features)
        h = self.proj(audio) + pos.to(audio.dtype)
        for layer in self.layers:
            h = layer(h)
        return self.norm(h)


@dataclass
class EncodedAudio:
    """Audio condition encoded once per sample: the sequence and its pooled vector, and
    optionally every block's cross-attention keys and values of it (`Denoiser.cache_keys`), which
    the sampler's steps would otherwise recompute from the same tokens each time."""

    tokens: torch.Tensor  # (B, T, width)
    pooled: torch.Tensor  # (B, width)
    cross_kv: tuple[torch.Tensor, ...] | None = None  # per block (2, B, heads, T, width / heads)

    @staticmethod
    def cat(parts: list[EncodedAudio]) -> EncodedAudio:
        """Rows of `parts` one after the other (conditional and null rows in one batch)."""
        kv = None
        if all(p.cross_kv is not None for p in parts):
            kv = tuple(torch.cat(blocks, dim=1) for blocks in zip(*(p.cross_kv for p in parts),
                                                                  strict=True))
        return EncodedAudio(torch.cat([p.tokens for p in parts]),
                            torch.cat([p.pooled for p in parts]), kv)


class Denoiser(nn.Module):
    """x0-predicting denoiser: forward(x_t, t, audio, drop_cond) -> x0_hat (B, T, motion_dim)."""

    def __init__(self, config: DenoiserConfig = DenoiserConfig()):
        super().__init__()
        self.config = config
        w = config.width
        self.motion_in = nn.Linear(config.motion_dim, w)
        self.time_mlp = nn.Sequential(nn.Linear(w, w), nn.SiLU(), nn.Linear(w, w))
        self.audio_encoder = AudioEncoder(config)
        self.pool_proj = nn.Linear(w, w)
        # Learned null condition for classifier-free guidance: one token (broadcast over time,
        # positions added) and one pooled vector.
        self.null_token = nn.Parameter(torch.randn(w) * 0.02)
        self.null_pooled = nn.Parameter(torch.randn(w) * 0.02)
        self.blocks = nn.ModuleList(DiTBlock(w, config.heads, config.ff_mult, config.dropout)
                                    for _ in range(config.depth))
        self.final = FinalLayer(w, config.motion_dim)
        # Inference only: the matrix work in this dtype (autocast; the output keeps x_t's
        # dtype). None: the inputs' own. Set by the sampler's caller (GenerateConfig.precision).
        self.compute_dtype: torch.dtype | None = None

    @contextmanager
    def computing_in(self, dtype: torch.dtype | None) -> Iterator[Denoiser]:
        """Within the block, the matrix work in `dtype` (`compute_dtype`); restored after.

        On a GPU one autocast region spans the block, so each weight is cast once for the
        whole sampling loop (autocast drops its cast cache whenever its outermost region ends).
        On the CPU, bfloat16 yields a bfloat16 copy of the network instead: autocast there
        converts every activation between float32 and bfloat16 around each layer (a fifth of
        the compact model's sampling time went on those copies, by torch's profiler).
        """
        device = next(self.parameters()).device
        if dtype == torch.bfloat16 and device.type == "cpu":
            clone = copy.deepcopy(self).to(dtype)
            clone.compute_dtype = None
            yield clone
            return
        previous, self.compute_dtype = self.compute_dtype, dtype
        try:
            with self._compute(device):
                yield self
        finally:
            self.compute_dtype = previous

    @property
    def weight_dtype(self) -> torch.dtype:
        return self.motion_in.weight.dtype

    def _compute(self, device: torch.device):
        if self.compute_dtype in (None, torch.float32):
            return nullcontext()
        return torch.autocast(device.type, dtype=self.compute_dtype)

    def encode_audio(self, audio: torch.Tensor, drop_cond: torch.Tensor | None = None
                     ) -> EncodedAudio:
        """(B, T, audio_dim) normalised features -> EncodedAudio; rows with drop_cond get the
        learned null condition instead (their audio is ignored)."""
        with self._compute(audio.device):
            return self._encode_audio(audio.to(self.weight_dtype), drop_cond)

    def _encode_audio(self, audio: torch.Tensor, drop_cond: torch.Tensor | None
                      ) -> EncodedAudio:
        B, T = audio.shape[:2]
        w = self.config.width
        drop = None if drop_cond is None else drop_cond.to(device=audio.device, dtype=torch.bool)
        pos = sinusoidal_embedding(torch.arange(T, device=audio.device), w)
        null_tokens = (self.null_token + pos.to(self.null_token.dtype))[None].expand(B, T, w)
        null_pooled = self.null_pooled.expand(B, w)
        # The null condition only (CFG's unconditional half): skip the encoder. Compiled
        # training goes without the shortcut, whose host read would split the graph.
        if drop is not None and not torch.compiler.is_compiling() and bool(drop.all()):
            return EncodedAudio(null_tokens, null_pooled)
        tokens = self.audio_encoder(audio)
        pooled = self.pool_proj(tokens.mean(1))
        if drop is not None:
            tokens = torch.where(drop[:, None, None], null_tokens.to(tokens.dtype), tokens)
            pooled = torch.where(drop[:, None], null_pooled.to(pooled.dtype), pooled)
        return EncodedAudio(tokens, pooled)

    def cache_keys(self, audio: EncodedAudio) -> EncodedAudio:
        """`audio` with every block's cross-attention keys and values computed once."""
        with self._compute(audio.tokens.device):
            kv = tuple(block.cross_attn.keys_values(audio.tokens) for block in self.blocks)
        return EncodedAudio(audio.tokens, audio.pooled, kv)

    def forward_encoded(self, x_t: torch.Tensor, t: torch.Tensor, audio: EncodedAudio
                        ) -> torch.Tensor:
        with self._compute(x_t.device):
            return self._forward_encoded(x_t.to(self.weight_dtype), t, audio).to(x_t.dtype)

    def _forward_encoded(self, x_t: torch.Tensor, t: torch.Tensor, audio: EncodedAudio
                         ) -> torch.Tensor:
        w = self.config.width
        pos = sinusoidal_embedding(torch.arange(x_t.shape[1], device=x_t.device), w)
        h = self.motion_in(x_t) + pos.to(x_t.dtype)
        t_emb = self.time_mlp(sinusoidal_embedding(t.to(x_t.device), w).to(x_t.dtype))
        cond = t_emb + audio.pooled
        kv = audio.cross_kv or (None,) * len(self.blocks)
        for block, block_kv in zip(self.blocks, kv, strict=True):
            h = block(h, cond, audio.tokens, block_kv)
        return self.final(h, cond)

    def forward(self, x_t: torch.Tensor, t: torch.Tensor, audio: torch.Tensor,
                drop_cond: torch.Tensor | None = None) -> torch.Tensor:
        if x_t.ndim != 3 or x_t.shape[-1] != self.config.motion_dim:
            raise ValueError(f"x_t must be (B, T, {self.config.motion_dim}), got "
                             f"{tuple(x_t.shape)}")
        if audio.shape[:2] != x_t.shape[:2] or audio.shape[-1] != self.config.audio_dim:
            raise ValueError(f"audio must be (B, T, {self.config.audio_dim}) matching x_t, got "
                             f"{tuple(audio.shape)}")
        return self.forward_encoded(x_t, t, self.encode_audio(audio, drop_cond))


def count_parameters(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())
