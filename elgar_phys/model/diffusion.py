"""Gaussian diffusion over normalised motion: cosine schedule, x0 prediction, DDIM with CFG.

The denoiser predicts x0 directly (ELGAR, after Ramesh et al.); the sampler derives the noise
estimate from it. Classifier-free guidance is the paper's combination
    f(x_t, t, c) <- (1 + w) f(x_t, t, c) - w f(x_t, t, null)
evaluated as one batched forward pass of conditional and null rows.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import torch

from elgar_phys.core.config import ConfigDict
from elgar_phys.model.denoiser import Denoiser, EncodedAudio

# Classifier-free guidance weight w and DDIM steps of a sampler told nothing else. What
# `generate` samples a checkpoint at is its config.json's "sampling" section (SamplingConfig);
# these values are that section's fallback, the ones checkpoints written before it were
# sampled at. 1.5 for the shipped model (stage 7): on the selection set it beats w 2 on every
# figure but the deepest penetration (docs/model.md, Stage 7).
GUIDANCE = 1.5
DDIM_STEPS = 50

# (x0_hat normalised, step index into the sampler's timesteps) -> gradient of a cost wrt x0_hat.
X0Guidance = Callable[[torch.Tensor, int], torch.Tensor]
# (x_t, t (B,) long) -> guided x0_hat: what one sampler step asks of the model.
X0Predictor = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]


@dataclass(frozen=True)
class SamplingConfig(ConfigDict):
    """How a checkpoint is sampled unless told otherwise: its config.json's "sampling"."""

    guidance: float = GUIDANCE  # classifier-free guidance weight w
    steps: int = DDIM_STEPS  # DDIM steps

    def __post_init__(self) -> None:
        if isinstance(self.steps, bool) or not isinstance(self.steps, int) or self.steps < 1:
            raise ValueError(f"SamplingConfig.steps must be an integer >= 1, not {self.steps!r}")
        if (isinstance(self.guidance, bool) or not isinstance(self.guidance, int | float)
                or not math.isfinite(self.guidance) or self.guidance < 0):
            raise ValueError(f"SamplingConfig.guidance must be a number >= 0, not "
                             f"{self.guidance!r}")


@dataclass(frozen=True)
class DiffusionConfig(ConfigDict):
    steps: int = 1000
    schedule: str = "cosine"
    cond_drop: float = 0.1  # probability of training on the null condition
    cosine_offset: float = 0.008  # Nichol & Dhariwal's s
    max_beta: float = 0.999

    def __post_init__(self) -> None:
        if self.schedule not in ("cosine", "linear"):
            raise ValueError(f"schedule must be cosine or linear, not {self.schedule!r}")
        if self.steps < 2 or not 0.0 <= self.cond_drop < 1.0:
            raise ValueError("DiffusionConfig needs steps >= 2 and 0 <= cond_drop < 1")


def _betas(config: DiffusionConfig) -> torch.Tensor:
    n = config.steps
    if config.schedule == "linear":
        return torch.linspace(1e-4, 0.02, n, dtype=torch.float64)
    s = config.cosine_offset

    def alpha_bar(u: float) -> float:
        return math.cos((u + s) / (1 + s) * math.pi / 2) ** 2

    return torch.tensor([min(1 - alpha_bar((i + 1) / n) / alpha_bar(i / n), config.max_beta)
                         for i in range(n)], dtype=torch.float64)


@dataclass
class TrainingPrediction:
    x0_hat: torch.Tensor  # (B, T, D) the model's prediction
    t: torch.Tensor  # (B,) long, the sampled timesteps
    x_t: torch.Tensor  # (B, T, D) the noised input
    drop_cond: torch.Tensor  # (B,) bool, rows trained on the null condition


class Diffusion:
    def __init__(self, config: DiffusionConfig = DiffusionConfig()):
        self.config = config
        betas = _betas(config)
        self.alphas_cumprod = torch.cumprod(1.0 - betas, 0)  # float64, index t = 0 .. steps-1
        self.num_steps = config.steps
        # alpha_bar with a leading 1 for t = -1 (the clean end), one copy per device.
        self._ab_table = {torch.device("cpu"): torch.cat([torch.ones(1, dtype=torch.float64),
                                                          self.alphas_cumprod])}

    def _ab(self, t: torch.Tensor, like: torch.Tensor) -> torch.Tensor:
        """alpha_bar at (B,) timesteps, shaped to broadcast against `like`; t = -1 -> 1."""
        if t.device not in self._ab_table:
            self._ab_table[t.device] = self._ab_table[torch.device("cpu")].to(t.device)
        a = self._ab_table[t.device][t.long() + 1].to(like.dtype)
        return a.view(-1, *([1] * (like.ndim - 1)))

    def q_sample(self, x0: torch.Tensor, t: torch.Tensor, noise: torch.Tensor) -> torch.Tensor:
        """sqrt(ab_t) x0 + sqrt(1 - ab_t) noise."""
        ab = self._ab(t, x0)
        return ab.sqrt() * x0 + (1 - ab).sqrt() * noise

    # ---- training --------------------------------------------------------------------------

    def training_prediction(self, model: Denoiser, x0: torch.Tensor, audio: torch.Tensor,
                            generator: torch.Generator | None = None) -> TrainingPrediction:
        """t ~ U{0 .. steps-1}, x_t = q_sample(x0, t, eps), the null condition on cond_drop of
        the rows; returns the model's x0 prediction for the losses."""
        B = x0.shape[0]
        dev = x0.device
        t = torch.randint(0, self.num_steps, (B,), device=dev, generator=generator)
        noise = torch.randn(x0.shape, device=dev, dtype=x0.dtype, generator=generator)
        drop = torch.rand(B, device=dev, generator=generator) < self.config.cond_drop
        x_t = self.q_sample(x0, t, noise)
        return TrainingPrediction(model(x_t, t, audio, drop_cond=drop), t, x_t, drop)

    # ---- sampling --------------------------------------------------------------------------

    def ddim_timesteps(self, steps: int) -> list[int]:
        """Descending timesteps of a `steps`-step DDIM schedule, from steps-1 (near pure noise)."""
        if not 1 <= steps <= self.num_steps:
            raise ValueError(f"DDIM steps must be in 1..{self.num_steps}, not {steps}")
        ts = torch.linspace(self.num_steps - 1, 0, steps).round().long().tolist()
        return sorted(set(ts), reverse=True)

    @staticmethod
    def guided_x0(model: Denoiser, x_t: torch.Tensor, t: torch.Tensor, condition: EncodedAudio,
                  guidance: float) -> torch.Tensor:
        """(1 + w) f(x_t, t, c) - w f(x_t, t, null), conditional and null rows in one pass;
        `condition` from `encode_condition` with the same guidance."""
        if guidance == 0.0:
            return model.forward_encoded(x_t, t, condition)
        out = model.forward_encoded(torch.cat([x_t, x_t]), torch.cat([t, t]), condition)
        cond, uncond = out.chunk(2)
        return (1 + guidance) * cond - guidance * uncond

    @staticmethod
    def encode_condition(model: Denoiser, audio: torch.Tensor, guidance: float
                         ) -> EncodedAudio:
        """The audio encoded once for all steps: its rows, then (guidance on) as many rows of
        the null condition; with the cross-attention keys cached where the model offers it."""
        B = audio.shape[0]
        rows = model.encode_audio(audio)
        if guidance != 0.0:
            null = model.encode_audio(audio, torch.ones(B, dtype=torch.bool, device=audio.device))
            rows = EncodedAudio.cat([rows, null])
        cache = getattr(model, "cache_keys", None)
        return rows if cache is None else cache(rows)

    def ddim_sample(self, model: Denoiser, audio: torch.Tensor, steps: int = DDIM_STEPS,
                    guidance: float = GUIDANCE, eta: float = 0.0,
                    generator: torch.Generator | None = None,
                    known: torch.Tensor | None = None, known_mask: torch.Tensor | None = None,
                    x0_guidance: X0Guidance | None = None, x0_guidance_scale: float = 1.0
                    ) -> torch.Tensor:
        """Sample x0 (B, T, motion_dim) normalised for audio (B, T, audio_dim) normalised.

        known / known_mask (broadcastable to the output, mask 1 where known): in-painting, the
        known part of x_t is replaced by q_sample(known, t) at every step and by `known` itself
        at the end. x0_guidance(x0_hat, i) returns d cost / d x0_hat; each step moves x0_hat by
        -x0_guidance_scale times it before the DDIM update. Reproducible for a seeded generator.
        """
        model_was_training = model.training
        model.eval()
        try:
            with torch.no_grad():
                condition = self.encode_condition(model, audio, guidance)

                def predict(x_t: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
                    return self.guided_x0(model, x_t, t, condition, guidance)

                shape = (audio.shape[0], audio.shape[1], model.config.motion_dim)
                return self.ddim_loop(predict, shape, steps, eta, generator, known, known_mask,
                                      x0_guidance, x0_guidance_scale, audio.device, audio.dtype)
        finally:
            model.train(model_was_training)

    def ddim_loop(self, predict: X0Predictor, shape: tuple[int, ...], steps: int = 50,
                  eta: float = 0.0, generator: torch.Generator | None = None,
                  known: torch.Tensor | None = None, known_mask: torch.Tensor | None = None,
                  x0_guidance: X0Guidance | None = None, x0_guidance_scale: float = 1.0,
                  device: torch.device | str = "cpu", dtype: torch.dtype = torch.float32,
                  initial: torch.Tensor | None = None) -> torch.Tensor:
        """The DDIM loop around any x0 predictor (one window, or a fused timeline of windows).

        `initial`: x_T itself (of `shape`), drawn by the caller, in place of the generator's
        first draw: several timelines sampled as one keep the noise each would draw alone."""
        def randn() -> torch.Tensor:
            return torch.randn(shape, generator=generator, device=device, dtype=dtype)

        if known is not None:
            if known_mask is None:
                raise ValueError("known needs known_mask")
            known = known.to(device=device, dtype=dtype)
            known_mask = known_mask.to(device=device, dtype=dtype)
        ts = self.ddim_timesteps(steps)
        B = shape[0]
        x = randn() if initial is None else initial.to(device=device, dtype=dtype)
        for i, t_now in enumerate(ts):
            t_prev = ts[i + 1] if i + 1 < len(ts) else -1
            t_vec = torch.full((B,), t_now, dtype=torch.long, device=device)
            if known is not None:
                x = known_mask * self.q_sample(known, t_vec, randn()) + (1 - known_mask) * x
            x0_hat = predict(x, t_vec)
            if x0_guidance is not None:
                with torch.enable_grad():
                    grad = x0_guidance(x0_hat.detach(), i)
                x0_hat = x0_hat - x0_guidance_scale * grad.to(x0_hat.dtype)
            x = self._ddim_step(x, x0_hat, t_vec, torch.full_like(t_vec, t_prev), eta, randn)
        if known is not None:
            x = known_mask * known + (1 - known_mask) * x
        return x

    def _ddim_step(self, x_t: torch.Tensor, x0_hat: torch.Tensor, t: torch.Tensor,
                   t_prev: torch.Tensor, eta: float, randn: Callable[[], torch.Tensor]
                   ) -> torch.Tensor:
        """x_{t_prev} from x_t and x0_hat (Song et al., Eq. 12); t_prev = -1 returns x0_hat."""
        ab, ab_prev = self._ab(t, x_t), self._ab(t_prev, x_t)
        eps = (x_t - ab.sqrt() * x0_hat) / (1 - ab).sqrt()
        sigma = eta * ((1 - ab_prev) / (1 - ab) * (1 - ab / ab_prev)).clamp_min(0).sqrt()
        x_prev = ab_prev.sqrt() * x0_hat + (1 - ab_prev - sigma**2).clamp_min(0).sqrt() * eps
        if eta > 0:
            x_prev = x_prev + sigma * randn()
        return x_prev
