"""Physics guidance of long-form sampling: each step's fused x̂0 moved against the objective.

`SamplingGuidance` is the `chunk_guidance` factory of `elgar_phys.model.longform.sample_long`:
for a chunk whose timeline starts at clip frame `start` and runs `length` frames, it cuts the
audio's playing targets to those frames (frames past the clip have none) and returns the
callable that the DDIM loop steps x̂0 with. The step is a plain gradient step on the objective
summed over frames (weighted mm², so it does not depend on how long a chunk is) wrt the
normalised x̂0: strength × schedule weight × gradient, each frame's step capped in norm (the
objective is stiff near contact, and early x̂0 are far off). Only steps below `start` of the
diffusion time are guided, and of those every `every`-th counted back from the last (which
writes the sample itself); that bounds the cost at one FK, objective and gradient pass over the
timeline per guided step.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import torch

from elgar_phys.audio.targets import PlayingTargets, targets_window
from elgar_phys.errors import UsageError

if TYPE_CHECKING:
    from elgar_phys.physics.objective import FrameTargets, ObjectiveConfig, PhysicsObjective

# What the sampler calls with (x̂0, DDIM step index) for the step on x̂0.
X0Step = Callable[[torch.Tensor, int], torch.Tensor]

SCHEDULES = ("constant", "linear", "cosine")


@dataclass(frozen=True)
class GuidanceConfig:
    """Guidance during sampling (`generate --refine --guide`). Off by default: with the shipped
    model, guided sampling alone penetrates deeper than the plain sample, and before the
    post-hoc projection it costs more time than the projection saves for the same result
    (`benchmarks/bench_refine.py --generate`, `experiments/model_table.py --refine [--guide]`;
    docs/refinement.md). When on, the guided steps are the last third of sampling, every
    eighth one (3 gradient passes at DDIM 50)."""

    enabled: bool = False
    # Step per unit gradient of the frame-summed objective (weighted mm²) in normalised units.
    # The shipped model's unguided samples (~20 mm off the contact points) get a median frame
    # step of ~0.2 from it, before the schedule's weight.
    strength: float = 1e-5
    schedule: str = "linear"  # constant, linear or cosine in the diffusion time (refine.py)
    start: float = 0.35  # guide only below this fraction of the diffusion time
    max_norm: float = 0.5  # cap on each frame's step (norm over its 309 normalised components)
    every: int = 8  # guide every k-th eligible step, counted back from the last
    # Default: elgar_phys.physics.objective's without its joint-acceleration term, with
    # tangent-plane SDF costs (the active set is re-selected by an exact query at every guided
    # step, so they are exact there too). A plain gradient step on a stiff acceleration cost
    # overshoots and turns the sampler's frame-to-frame jitter over instead of damping it
    # (guided-only demo jerk 728 m/s³ at weight 0.2, 245 without the term); smoothing is the
    # projection's job.
    objective: ObjectiveConfig | None = None

    def __post_init__(self) -> None:
        if not (math.isfinite(self.strength) and self.strength >= 0):
            raise UsageError("GuidanceConfig.strength must be a number >= 0")
        if self.schedule not in SCHEDULES:
            raise UsageError(f"GuidanceConfig.schedule must be one of {', '.join(SCHEDULES)}, "
                             f"not {self.schedule!r}")
        if not (math.isfinite(self.start) and 0 < self.start <= 1):
            raise UsageError("GuidanceConfig.start must be in (0, 1]")
        if not (math.isfinite(self.max_norm) and self.max_norm > 0):
            raise UsageError("GuidanceConfig.max_norm must be a number > 0")
        if self.every < 1:
            raise UsageError("GuidanceConfig.every must be at least 1")

    @property
    def active(self) -> bool:
        return self.enabled and self.strength > 0

    def step_weights(self, timesteps: list[int], total_steps: int) -> list[float]:
        """Weight per DDIM step (timesteps descending, as the sampler runs them); 0 = unguided."""
        if not self.active:
            return [0.0] * len(timesteps)
        w = guidance_weight(torch.tensor(timesteps), self.schedule, total_steps,
                            self.start).tolist()
        last = len(timesteps) - 1
        return [wi if (last - i) % self.every == 0 else 0.0 for i, wi in enumerate(w)]


def default_guidance_objective() -> ObjectiveConfig:
    from elgar_phys.physics.objective import ObjectiveConfig, ObjectiveWeights

    # The bow terms at a tenth of the projection's: x̂0 is still far from any string, and the
    # projection's weights let them swamp the capped gradient (the demo's guided-only BSD
    # grew from 4.7 to 22.6 mm).
    return ObjectiveConfig(sdf_mode="linear", weights=ObjectiveWeights(
        acceleration=0.0, bow_string=1.0, bow_neighbours=2.0))


class SamplingGuidance:
    """`chunk_guidance` factory for `sample_long`: per chunk, the x̂0 gradient of the physics
    objective on that chunk's frames of `targets`.

    `timesteps` are the sampler's DDIM timesteps (`Diffusion.ddim_timesteps(steps)`): the DDIM
    loop passes a step index, the schedule needs the diffusion time. `calls` and `seconds`
    count the gradient passes and the time they took.
    """

    def __init__(self, config: GuidanceConfig, targets: PlayingTargets, normalizer,
                 timesteps: list[int], total_steps: int,
                 objective: PhysicsObjective | None = None, device: str = "cpu"):
        if objective is None:
            from elgar_phys.physics.objective import PhysicsObjective

            objective = PhysicsObjective(config=config.objective or default_guidance_objective(),
                                         device=device)
        self.config, self.targets, self.normalizer = config, targets, normalizer
        self.objective = objective
        self.weights = config.step_weights(list(timesteps), total_steps)
        self.calls = 0
        self.seconds = 0.0

    def __call__(self, start: int, length: int) -> X0Step | None:
        if not any(self.weights):
            return None
        targets = targets_window(self.targets, start, length)

        def grad(x0_hat: torch.Tensor, i: int) -> torch.Tensor:
            w = self.weights[i]
            if w == 0.0:
                return torch.zeros_like(x0_hat)
            tic = time.perf_counter()
            step = self.step(x0_hat, targets)
            self.calls += 1
            self.seconds += time.perf_counter() - tic
            return w * step

        return grad

    def step(self, x0_hat: torch.Tensor, targets: PlayingTargets) -> torch.Tensor:
        """strength × ∇ of the frame-summed objective wrt normalised (1, L, D) x̂0, each frame's
        row capped at `max_norm`."""
        with torch.enable_grad():
            xn = x0_hat.detach().requires_grad_(True)
            raw = self.normalizer.denormalize(xn)
            frames = raw.shape[-2]
            total = self.objective(raw, targets, refresh=True)["total"] * frames
            (g,) = torch.autograd.grad(total, xn)
        g = self.config.strength * g
        norm = g.norm(dim=-1, keepdim=True).clamp_min(1e-30)
        return g * (self.config.max_norm / norm).clamp(max=1.0)


def guidance_weight(t: int | torch.Tensor, schedule: str = "linear", total_steps: int = 1000,
                    start: float = 1.0) -> torch.Tensor:
    """Weight of the guidance at diffusion timestep t (0 = clean .. total_steps − 1 = noise).

    "constant": 1; "linear": 1 − t/T; "cosine": cos²(π t / 2T) (both strongest at the end, when
    x̂0 is worth correcting); zero for t ≥ start·T (no guidance while x̂0 is mostly noise).
    """
    u = torch.as_tensor(t, dtype=torch.float64) / float(total_steps)
    if schedule == "constant":
        w = torch.ones_like(u)
    elif schedule == "linear":
        w = 1.0 - u
    elif schedule == "cosine":
        w = torch.cos(0.5 * math.pi * u) ** 2
    else:
        raise ValueError(f"unknown guidance schedule {schedule!r}: constant, linear or cosine")
    return torch.where(u < start, w, torch.zeros_like(w)).clamp_min(0.0)


def guidance_fn(objective: PhysicsObjective, normalizer,
                targets: PlayingTargets | FrameTargets | Sequence[PlayingTargets | FrameTargets],
                strength: float = 1.0, schedule: str = "linear", total_steps: int = 1000,
                start: float = 1.0, max_norm: float | None = None,
                timesteps: Sequence[int] | None = None
                ) -> Callable[[torch.Tensor, int | torch.Tensor], torch.Tensor]:
    """The callable for `Diffusion.ddim_sample(x0_guidance=...)`.

    It maps (x̂0 normalised (B, T, 309), timestep) to strength × weight(t) × ∇ of each window's
    objective wrt its normalised x̂0 (same shape). `targets`: one set for every window, or one
    per window (long-form sampling). PlayingTargets choose the string from x̂0 itself at each
    call. `max_norm` caps each window's gradient norm (the objective is stiff near contact).
    `Diffusion.ddim_loop` passes its step index, not the timestep: give the sampler's
    `timesteps` (`Diffusion.ddim_timesteps(steps)`) and the index is mapped to its timestep
    before the schedule is read; without them the second argument is the timestep itself.
    """
    per_window = isinstance(targets, Sequence) and not isinstance(targets, PlayingTargets)

    def grad(x0_hat: torch.Tensor, t: int | torch.Tensor) -> torch.Tensor:
        batched = x0_hat.dim() == 3
        xb = x0_hat if batched else x0_hat[None]
        if timesteps is not None:
            t = int(timesteps[int(t)])
        w = guidance_weight(t, schedule, total_steps, start).to(xb.device, xb.dtype)
        w = w.reshape(-1, 1, 1) if w.dim() else w
        with torch.enable_grad():
            xn = xb.detach().requires_grad_(True)
            raw = normalizer.denormalize(xn)
            if per_window:
                if len(targets) != len(raw):
                    raise ValueError(f"{len(targets)} target sets for {len(raw)} windows")
                total = sum(objective(raw[i], tg, refresh=True)["total"]
                            for i, tg in enumerate(targets))
            else:
                # Each window's gradient is that of its own per-frame mean cost.
                total = objective(raw, targets, refresh=True)["total"] * len(raw)
            (g,) = torch.autograd.grad(total, xn)
        if max_norm is not None:
            norm = g.flatten(1).norm(dim=1).clamp_min(1e-12).reshape(-1, 1, 1)
            g = g * (max_norm / norm).clamp(max=1.0)
        g = strength * w * g
        return g if batched else g[0]

    return grad
