"""Training the denoiser: one process or many under torchrun (DDP), resumable exactly.

    train(TrainConfig(data=DATA, config="compact", out="runs/compact"))

on the command line `elgar-phys train` (elgar_phys.cli.train), under torchrun
`torchrun --standalone --nproc_per_node=8 -m elgar_phys.cli train --data DATA ...`.

Why the run is the same for any number of processes: the batch size is global; every epoch's
permutation is cut into whole global batches and rank r takes every world-th sample of each; the
diffusion timesteps, noise and condition dropout of a step are drawn for the whole global batch
from a generator seeded by (seed, step), and each rank takes its rows. So a step sees the same
samples with the same noise on 1 GPU or 8, and a resumed run draws exactly what the killed run
would have. What differs between world sizes is only dropout (per-rank RNG) and float reduction
order.

A checkpoint (elgar_phys.model.checkpoint) holds the model, its EMA, the optimizer, the step and
every rank's random states; the data position follows from the step.
"""

from __future__ import annotations

import copy
import hashlib
import json
import math
import os
import random
import shutil
import signal
import sys
import time
from collections.abc import Iterator, Sequence
from contextlib import nullcontext
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.distributed as dist
from torch import nn
from torch.utils.data import DataLoader, DistributedSampler

from elgar_phys.core import atomic
from elgar_phys.core.config import ConfigDict
from elgar_phys.errors import UsageError
from elgar_phys.model import checkpoint as ckpt
from elgar_phys.model.augment import augment_features

ABLATIONS = ("no_icl", "hicl", "hicl_bicl")
CHECKPOINTS_DIR = "checkpoints"
LATEST_FILE = "latest"
LOG_FILE = "log.jsonl"
FINAL_DIR = "final"
# Settings a resumed run must share with the run it continues (the rest may change: total
# steps, logging and checkpoint intervals, workers).
RESUME_INVARIANTS = ("config", "batch_size", "seed", "ablation", "w_hand", "w_bow",
                     "w_penetration", "window",
                     "hop", "lr", "betas", "weight_decay", "warmup_steps", "min_lr_ratio",
                     "ema_decay", "grad_clip", "dropout", "init_stats", "voice_variants",
                     "aug_timbre_dropout", "aug_gain_db", "aug_tilt_db", "aug_eq_db",
                     "aug_noise_floor_prob", "aug_share", "own_voice_repeats")


@dataclass
class TrainConfig(ConfigDict):
    data: str = ""  # dataset folder (elgar_phys.synth.dataset layout)
    out: str = "runs/default"  # run folder: log.jsonl, checkpoints/, final/
    config: str = "compact"  # DenoiserConfig.named: "compact", "paper", "tiny"
    dropout: float | None = None  # None: the named config's
    batch_size: int = 64  # global, over all processes (ELGAR: 64)
    lr: float = 2e-4
    betas: tuple[float, float] = (0.9, 0.99)
    weight_decay: float = 0.01
    warmup_steps: int = 1000
    steps: int = 90_000  # ELGAR: 90k steps at batch 64
    min_lr_ratio: float = 0.1  # cosine decay from lr to lr * this at the last step
    grad_clip: float = 1.0
    ema_decay: float = 0.9999
    bf16: bool = True  # bf16 autocast on CUDA (CPU always runs float32)
    checkpoint_every: int = 5000
    keep_checkpoints: int = 3
    val_every: int = 5000
    log_every: int = 50
    seed: int = 0
    ablation: str = "hicl_bicl"  # "no_icl" | "hicl" | "hicl_bicl" (ELGAR, Table 2)
    w_hand: float | None = None  # HICL weight override (None: the ablation's)
    w_bow: float | None = None  # BICL weight override
    w_penetration: float = 0.0  # every penetration class of x̂0 (model.penetration); 0: none
    window: int = 150
    hop: int = 30
    num_workers: int = 2
    device: str = "auto"  # "auto": CUDA when present
    val_windows: int = 64  # held-out windows for the validation loss
    val_sample_windows: int = 4  # windows sampled (DDIM) for FCD / BSD
    val_ddim_steps: int = 20
    val_guidance: float = 2.0
    resume: bool = True  # continue from the run folder's latest checkpoint if there is one
    # A fresh run's weights (model and EMA) from a checkpoint or export of the same shape, e.g.
    # the shipped model; optimizer and schedule start anew. Ignored when the run resumes.
    init_from: str | None = None
    # With init_from: normalise with that checkpoint's statistics rather than the set's, so a
    # fine-tune on a small set starts exactly as the checkpoint's model samples (a set of a
    # few minutes has stats of its own, and the model would first have to relearn its scale).
    init_stats: bool = False
    stop_at: int | None = None  # end this process at this step (scheduled stop; resume later)
    # End this process (with a checkpoint) this long after it began. Start-up (loading the
    # set, building the model) counts, so a call of fixed length keeps to its budget.
    time_limit_s: float | None = None
    progress: bool = True
    # torch.compile the denoiser's training forward (and its backward): the first steps pay
    # the compile; the same arithmetic to rounding, so a run may resume with it on or off.
    compile: bool = False
    # Train on every voice a set holds of each performance (its manifest's "variants"), not
    # only the one its features/ folder holds: each window appears once per voice, and its own
    # voice `own_voice_repeats` times, so the voices the set was built with keep their weight.
    voice_variants: bool = False
    own_voice_repeats: int = 1
    # Feature augmentation (elgar_phys.model.augment.AugmentConfig), per window.
    aug_timbre_dropout: float = 0.0
    aug_gain_db: float = 0.0
    aug_tilt_db: float = 0.0
    aug_eq_db: float = 0.0
    aug_noise_floor_prob: float = 0.0
    aug_share: float = 1.0  # share of the windows augmented at all

    def __post_init__(self) -> None:
        self.betas = tuple(float(b) for b in self.betas)  # type: ignore[assignment]
        if self.ablation not in ABLATIONS:
            raise UsageError(f"TrainConfig.ablation must be one of {', '.join(ABLATIONS)}")
        for name in ("batch_size", "steps", "checkpoint_every", "val_every", "log_every",
                     "window", "hop", "own_voice_repeats"):
            if getattr(self, name) < 1:
                raise UsageError(f"TrainConfig.{name} must be at least 1")
        if not 0.0 <= self.ema_decay < 1.0:
            raise UsageError("TrainConfig.ema_decay must be in [0, 1)")
        try:
            _ = self.augment  # AugmentConfig validates the ranges
        except ValueError as err:  # named by this config's fields (aug_<name>)
            raise UsageError(str(err).replace("AugmentConfig.", "TrainConfig.aug_")) from None

    @property
    def augment(self):
        from elgar_phys.model.augment import AugmentConfig

        return AugmentConfig(timbre_dropout=self.aug_timbre_dropout, gain_db=self.aug_gain_db,
                             tilt_db=self.aug_tilt_db, eq_db=self.aug_eq_db,
                             noise_floor_prob=self.aug_noise_floor_prob,
                             share=self.aug_share)


def loss_weights_for(config: TrainConfig):
    """LossWeights of the ablation ("no_icl": geometric losses only; "hicl": + hand-instrument
    contact; "hicl_bicl": + bow-instrument contact), with explicit overrides on top."""
    from elgar_phys.model.losses import LossWeights

    weights = LossWeights()
    if config.ablation == "no_icl":
        weights = replace(weights, hand=0.0, bow=0.0)
    elif config.ablation == "hicl":
        weights = replace(weights, bow=0.0)
    if config.w_hand is not None:
        weights = replace(weights, hand=float(config.w_hand))
    if config.w_bow is not None:
        weights = replace(weights, bow=float(config.w_bow))
    if config.w_penetration:
        from elgar_phys.model.losses import PENETRATION_TERMS

        weights = replace(weights, **{name: float(config.w_penetration)
                                      for name in PENETRATION_TERMS})
    return weights


def lr_at(step: int, config: TrainConfig) -> float:
    """Linear warmup, then cosine decay to lr * min_lr_ratio at the last step. The schedule is a
    function of the step alone, so resuming needs nothing but the step."""
    if step < config.warmup_steps:
        return config.lr * (step + 1) / config.warmup_steps
    span = max(1, config.steps - config.warmup_steps)
    progress = min(1.0, (step - config.warmup_steps) / span)
    floor = config.lr * config.min_lr_ratio
    return floor + (config.lr - floor) * 0.5 * (1.0 + math.cos(math.pi * progress))


# --- processes ------------------------------------------------------------------------------

@dataclass
class Distributed:
    rank: int = 0
    world: int = 1
    local_rank: int = 0
    device: torch.device = field(default_factory=lambda: torch.device("cpu"))

    @property
    def is_main(self) -> bool:
        return self.rank == 0

    @property
    def active(self) -> bool:
        return self.world > 1

    def barrier(self) -> None:
        if self.active:
            dist.barrier()


def setup_distributed(device: str = "auto") -> Distributed:
    """Rank, world size and device from torchrun's environment (one process without it);
    NCCL on CUDA, gloo on CPU."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    rank = int(os.environ.get("RANK", "0"))
    local_rank = int(os.environ.get("LOCAL_RANK", "0"))
    use_cuda = torch.cuda.is_available() if device == "auto" else device.startswith("cuda")
    if use_cuda and not torch.cuda.is_available():
        raise UsageError(f"TrainConfig.device {device}: CUDA is not available")
    if use_cuda:
        dev = torch.device("cuda", local_rank if world > 1 or device in ("auto", "cuda")
                           else torch.device(device).index or 0)
        torch.cuda.set_device(dev)
    else:
        dev = torch.device("cpu")
    if world > 1 and not dist.is_initialized():
        dist.init_process_group("nccl" if use_cuda else "gloo", rank=rank, world_size=world)
    return Distributed(rank, world, local_rank, dev)


def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed % 2**32)  # noqa: NPY002  (global state third-party code draws from)
    torch.manual_seed(seed)


def step_generator(seed: int, step: int, device: torch.device) -> torch.Generator:
    """The generator of one training step's timesteps, noise and condition dropout."""
    g = torch.Generator(device=device)
    g.manual_seed((seed * 1_000_003 + step * 7919 + 17) % 2**63)
    return g


# --- data -----------------------------------------------------------------------------------

class GlobalBatchSampler(DistributedSampler):
    """DistributedSampler whose global batches do not depend on the number of processes.

    Each epoch's permutation (seeded by seed + epoch) is cut to whole global batches; rank r
    takes positions r, r + world, ... of each, so global batch k is the same set of samples for
    any world size, in an order that matches the rows of the step's noise (`rows_of_rank`).
    `set_position(epoch, batch)` starts an epoch part-way, for resuming.
    """

    def __init__(self, dataset, global_batch: int, num_replicas: int = 1, rank: int = 0,
                 seed: int = 0):
        super().__init__(dataset, num_replicas=num_replicas, rank=rank, shuffle=True,
                         seed=seed, drop_last=True)
        if global_batch % num_replicas:
            raise UsageError(f"TrainConfig.batch_size {global_batch} is not divisible by the "
                             f"{num_replicas} processes")
        self.global_batch = global_batch
        self.local_batch = global_batch // num_replicas
        self.start_batch = 0

    @property
    def batches_per_epoch(self) -> int:
        return len(self.dataset) // self.global_batch

    def set_position(self, epoch: int, batch: int) -> None:
        self.set_epoch(epoch)
        self.start_batch = batch

    def __iter__(self) -> Iterator[int]:
        g = torch.Generator()
        g.manual_seed(self.seed + self.epoch)
        order = torch.randperm(len(self.dataset), generator=g)
        order = order[: self.batches_per_epoch * self.global_batch]
        mine = order[self.rank:: self.num_replicas]
        return iter(mine[self.start_batch * self.local_batch:].tolist())

    def __len__(self) -> int:
        return (self.batches_per_epoch - self.start_batch) * self.local_batch


def rows_of_rank(x: torch.Tensor, dist_info: Distributed) -> torch.Tensor:
    """The rows of a global-batch tensor that belong to this rank's local batch."""
    return x[dist_info.rank:: dist_info.world]


def manifest_sha256(root: Path) -> str:
    return hashlib.sha256((root / "manifest.json").read_bytes()).hexdigest()


def check_training_voices(manifest: dict, root: Path) -> None:
    """Refuse a set that holds a voice kept for evaluation (a soundfont not named for training)."""
    from elgar_phys.synth.voice_policy import assert_training_voices

    try:
        assert_training_voices(manifest)
    except ValueError as err:
        raise UsageError(f"{root}: {err}") from None


def read_manifest(root: Path) -> dict:
    file = root / "manifest.json"
    if not file.is_file():
        raise UsageError(f"{root}: not a dataset folder (no manifest.json)")
    try:
        return json.loads(file.read_text())
    except (OSError, json.JSONDecodeError) as err:
        raise UsageError(f"{file}: unreadable ({err})") from None


def to_device(batch: dict[str, torch.Tensor], device: torch.device) -> dict[str, torch.Tensor]:
    return {k: v.to(device, non_blocking=True) if isinstance(v, torch.Tensor) else v
            for k, v in batch.items()}


# --- model pieces ---------------------------------------------------------------------------

@dataclass
class Setup:
    """What a run builds once: model, EMA, optimizer, normalizers, losses, data."""

    model: nn.Module
    ema: nn.Module
    optimizer: torch.optim.Optimizer
    diffusion: Any
    losses: Any
    motion_norm: Any
    feature_norm: Any
    feature_spec: Any
    denoiser_config: Any
    loss_weights: Any
    train_set: Any
    val_set: Any
    manifest_hash: str


def build(config: TrainConfig, dist_info: Distributed) -> Setup:
    from elgar_phys.audio.features import FeatureSpec
    from elgar_phys.model.denoiser import Denoiser, DenoiserConfig
    from elgar_phys.model.diffusion import Diffusion, DiffusionConfig
    from elgar_phys.model.losses import MotionLosses
    from elgar_phys.model.normalizer import Normalizer
    from elgar_phys.model.windows import WindowDataset, load_stats

    root = Path(config.data)
    manifest = read_manifest(root)
    try:
        spec = FeatureSpec.from_dict(manifest["feature_spec"])
    except (KeyError, ValueError) as err:
        raise UsageError(f"{root / 'manifest.json'}: unusable feature spec ({err})") from None
    overrides: dict[str, Any] = {"audio_dim": spec.dim, "window": config.window}
    if config.dropout is not None:
        overrides["dropout"] = config.dropout
    try:
        denoiser_config = DenoiserConfig.named(config.config, **overrides)
    except ValueError as err:
        raise UsageError(str(err)) from None
    if config.init_stats:
        if not config.init_from:
            raise UsageError("TrainConfig.init_stats needs TrainConfig.init_from")
        init = ckpt.read_config(Path(config.init_from))
        motion_norm = Normalizer.from_dict(init["motion_normalizer"])
        feature_norm = Normalizer.from_dict(init["feature_normalizer"])
    else:
        stats = load_stats(root)
        motion_norm = Normalizer(stats["motion_mean"], stats["motion_std"])
        feature_norm = Normalizer(stats["feature_mean"], stats["feature_std"])
    if feature_norm.dim != spec.dim:
        source = config.init_from if config.init_stats else root
        raise UsageError(f"{source}: feature stats have {feature_norm.dim} channels, the feature "
                         f"spec {spec.dim}")
    check_training_voices(manifest, root)
    train_set = WindowDataset(root, "train", window=config.window, hop=config.hop,
                              variants=config.voice_variants,
                              own_repeats=config.own_voice_repeats)
    if len(train_set) < config.batch_size:
        raise UsageError(f"{root}: {len(train_set)} training windows, fewer than one batch "
                         f"of {config.batch_size}")
    try:
        val_set = WindowDataset(root, "val", window=config.window, hop=config.hop)
    except (ValueError, UsageError):
        val_set = None
    if val_set is not None and len(val_set) == 0:
        val_set = None
    model = Denoiser(denoiser_config).to(dist_info.device)
    ema = copy.deepcopy(model).eval().requires_grad_(False)
    weights = loss_weights_for(config)
    decay, no_decay = [], []
    for name, p in model.named_parameters():
        # Biases, norms and the learned null condition are not shrunk toward zero.
        (no_decay if p.ndim < 2 or "null_" in name else decay).append(p)
    optimizer = torch.optim.AdamW(
        [{"params": decay, "weight_decay": config.weight_decay},
         {"params": no_decay, "weight_decay": 0.0}],
        lr=config.lr, betas=config.betas,
        fused=dist_info.device.type == "cuda")
    return Setup(model, ema, optimizer, Diffusion(DiffusionConfig()),
                 MotionLosses(motion_norm, weights), motion_norm, feature_norm, spec,
                 denoiser_config, weights, train_set, val_set, manifest_sha256(root))


@torch.no_grad()
def update_ema(ema: nn.Module, model: nn.Module, decay: float) -> None:
    ema_params = list(ema.parameters())
    params = [p.detach() for p in model.parameters()]
    torch._foreach_lerp_(ema_params, params, 1.0 - decay)
    for b_ema, b in zip(ema.buffers(), model.buffers(), strict=True):
        b_ema.copy_(b)


def ema_decay_at(step: int, decay: float) -> float:
    """EMA decay warmed up over the first steps, so early weights do not dominate."""
    return min(decay, (1.0 + step) / (10.0 + step))


def autocast(config: TrainConfig, device: torch.device):
    if config.bf16 and device.type == "cuda":
        return torch.autocast("cuda", dtype=torch.bfloat16)
    return nullcontext()


def diffusion_inputs(s: Setup, batch: dict[str, torch.Tensor], g: torch.Generator,
                     global_batch: int, dist_info: Distributed, cond_drop: float,
                     augment=None):
    """(x0, x_t, t, audio, drop) for this rank's rows of the global batch."""
    x0 = s.motion_norm.normalize(batch["motion"])
    dev = x0.device
    steps = s.diffusion.config.steps
    t = rows_of_rank(torch.randint(0, steps, (global_batch,), generator=g, device=dev),
                     dist_info)
    noise = rows_of_rank(torch.randn((global_batch, *x0.shape[1:]), generator=g, device=dev),
                         dist_info)
    drop = rows_of_rank(torch.rand(global_batch, generator=g, device=dev) < cond_drop,
                        dist_info)
    features = batch["features"]
    if augment is not None:
        mean = torch.as_tensor(s.feature_norm.mean, dtype=features.dtype, device=dev)
        features = augment_features(features, s.feature_spec, mean, augment, g,
                                    rows=slice(dist_info.rank, None, dist_info.world),
                                    draw_rows=global_batch)
    audio = s.feature_norm.normalize(features)
    return x0, s.diffusion.q_sample(x0, t, noise), t, audio, drop


def loss_terms(s: Setup, model: nn.Module, batch: dict[str, torch.Tensor], g: torch.Generator,
               global_batch: int, dist_info: Distributed, config: TrainConfig,
               cond_drop: float, augment=None) -> dict[str, torch.Tensor]:
    x0, x_t, t, audio, drop = diffusion_inputs(s, batch, g, global_batch, dist_info, cond_drop,
                                               augment)
    with autocast(config, x0.device):
        x0_hat = model(x_t, t, audio, drop_cond=drop)
    return s.losses(x0_hat.float(), x0, batch)


# --- checkpoints of a run -------------------------------------------------------------------

def step_dir(out: Path, step: int) -> Path:
    return out / CHECKPOINTS_DIR / f"step_{step:07d}"


def latest_checkpoint(out: Path) -> Path | None:
    """The newest complete checkpoint of a run (named in checkpoints/latest)."""
    root = out / CHECKPOINTS_DIR
    marker = root / LATEST_FILE
    if marker.is_file():
        candidate = root / marker.read_text().strip()
        if (candidate / ckpt.CONFIG_FILE).is_file():
            return candidate
    done = sorted(p for p in root.glob("step_*") if (p / ckpt.CONFIG_FILE).is_file())
    return done[-1] if done else None


def model_configs(s: Setup) -> dict:
    from elgar_phys.model.diffusion import SamplingConfig

    # A run's checkpoints sample at the code's defaults; the weight a model samples best at is
    # found by evaluating it afterwards and written into its export's config.json.
    return {"denoiser": s.denoiser_config.to_dict(),
            "diffusion": ckpt.diffusion_config_to_dict(s.diffusion.config),
            "loss_weights": s.loss_weights.to_dict(), "sampling": SamplingConfig().to_dict()}


def save_run_checkpoint(s: Setup, config: TrainConfig, dist_info: Distributed, step: int
                        ) -> Path:
    """Every rank writes its random states into a temporary folder, rank 0 the rest, then the
    folder is renamed into place: a kill at any moment leaves the previous checkpoint intact."""
    out = Path(config.out)
    final = step_dir(out, step)
    tmp = final.with_name(f".tmp-{final.name}")
    if dist_info.is_main:
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir(parents=True)
    dist_info.barrier()
    ckpt.save_rank_rng(tmp, dist_info.rank)
    dist_info.barrier()
    if dist_info.is_main:
        extra = {"step": step, "data_manifest_sha256": s.manifest_hash,
                 "train_config": config.to_dict()}
        ckpt.save_checkpoint(tmp, s.model, model_configs(s), s.feature_spec,
                             {"motion": s.motion_norm, "features": s.feature_norm}, extra,
                             ema_state=s.ema.state_dict())
        ckpt.save_training_state(tmp, s.optimizer, {"step": step, "world_size": dist_info.world})
        shutil.rmtree(final, ignore_errors=True)
        os.replace(tmp, final)
        marker = out / CHECKPOINTS_DIR / LATEST_FILE
        atomic.write_text(marker, final.name)
        prune_checkpoints(out, config.keep_checkpoints)
    dist_info.barrier()
    return final


def prune_checkpoints(out: Path, keep: int) -> None:
    done = sorted(p for p in (out / CHECKPOINTS_DIR).glob("step_*") if p.is_dir())
    for old in done[:-keep] if keep > 0 else []:
        shutil.rmtree(old, ignore_errors=True)


AUDIO_INPUT = "audio_encoder.proj.0.weight"  # the one tensor that sees feature columns


def init_weights(path: Path, s: Setup, dist_info: Distributed) -> None:
    """Model and EMA from the EMA weights of checkpoint `path` (a training checkpoint or an
    export), which must have this run's denoiser shape and features, or features of an older
    version whose columns lead this run's: the new columns' input weights then start at zero,
    so the run starts as the checkpoint's model and learns what the new columns add."""
    from elgar_phys.audio.features import FeatureSpec

    data = ckpt.read_config(path)
    ckpt.require_feature_version(data)
    old_spec = FeatureSpec.from_dict(data["feature_spec"])
    widened = old_spec != s.feature_spec
    if widened and not old_spec.leads(s.feature_spec):
        raise UsageError(f"{path}: its features (version {old_spec.version}, {old_spec.dim} "
                         f"columns) are not a leading part of this run's "
                         f"(version {s.feature_spec.version}, {s.feature_spec.dim})")
    shape = {k: v for k, v in s.denoiser_config.to_dict().items() if k != "dropout"}
    theirs = {k: v for k, v in data["denoiser"].items() if k != "dropout"}
    if widened:
        theirs["audio_dim"] = shape["audio_dim"]
    if theirs != shape:
        raise UsageError(f"{path}: its denoiser ({data['denoiser']}) is not this run's "
                         f"({shape})")
    tensors = ckpt.verified_tensors(path, data, ckpt.EMA_FILE, dist_info.device)
    model = ckpt.unwrap(s.model)
    expected = model.state_dict()
    state = {k: v.to(expected[k].dtype) if k in expected else v
             for k, v in tensors.items()}  # an export holds float16
    if widened:
        old = state[AUDIO_INPUT]
        state[AUDIO_INPUT] = torch.cat(
            [old, old.new_zeros(old.shape[0], s.feature_spec.dim - old.shape[1])], dim=1)
        if dist_info.is_main:
            print(f"init from {path}: features version {old_spec.version} -> "
                  f"{s.feature_spec.version}, {s.feature_spec.dim - old_spec.dim} new input "
                  f"columns start at zero", file=sys.stderr)
    ckpt.load_weights(model, state, path / ckpt.EMA_FILE)
    ckpt.load_weights(s.ema, state, path / ckpt.EMA_FILE)


def resume_from(path: Path, s: Setup, config: TrainConfig, dist_info: Distributed) -> int:
    """Load model, EMA, optimizer and this rank's random states; returns the step."""
    data = ckpt.read_config(path)
    previous = data.get("train_config", {})
    changed = [k for k in RESUME_INVARIANTS
               if k in previous and _jsonable(previous[k]) != _jsonable(getattr(config, k))]
    if changed:
        raise UsageError(f"{path}: cannot resume with changed settings {changed} "
                         f"(use a new TrainConfig.out, or TrainConfig.resume=False to start "
                         f"over)")
    if data.get("data_manifest_sha256") not in (None, s.manifest_hash):
        raise UsageError(f"{path}: was trained on another dataset (manifest hash differs)")
    dev = dist_info.device
    ckpt.load_weights(ckpt.unwrap(s.model), ckpt.verified_tensors(path, data, ckpt.MODEL_FILE,
                                                                  dev), path / ckpt.MODEL_FILE)
    ckpt.load_weights(s.ema, ckpt.verified_tensors(path, data, ckpt.EMA_FILE, dev),
                      path / ckpt.EMA_FILE)
    state = ckpt.load_training_state(path, s.optimizer, dev)
    step = int(state["step"])
    if int(state.get("world_size", 1)) == dist_info.world:
        ckpt.load_rank_rng(path, dist_info.rank)
    else:
        # Data order and diffusion noise follow from the step; only dropout streams change.
        if dist_info.is_main:
            print(f"resuming a {state.get('world_size')}-process run with {dist_info.world} "
                  "processes: dropout draws differ from the original run", file=sys.stderr)
        seed_everything(config.seed + 1_000 * dist_info.rank + step)
    return step


def _jsonable(v: Any) -> Any:
    return json.loads(json.dumps(list(v) if isinstance(v, tuple) else v))


# --- logging --------------------------------------------------------------------------------

class JsonLog:
    """log.jsonl of the run (rank 0); on resume, lines past the resumed step are dropped so the
    log reads as one uninterrupted run."""

    def __init__(self, path: Path, resume_step: int | None, enabled: bool):
        self.path, self.enabled = path, enabled
        if not enabled:
            return
        path.parent.mkdir(parents=True, exist_ok=True)
        if resume_step is None:
            atomic.write_text(path, "")
        elif path.exists():
            kept = [line for line in path.read_text().splitlines()
                    if line.strip() and json.loads(line).get("step", 0) <= resume_step]
            atomic.write_text(path, "".join(line + "\n" for line in kept))

    def write(self, record: dict) -> None:
        if self.enabled:
            with open(self.path, "a") as f:
                f.write(json.dumps(record, sort_keys=True) + "\n")


def wall_steps_per_s(record: dict, batch_size: int) -> float:
    """Wall-clock steps per second of a train log line: its samples_per_s counts the steps'
    own time, its wait_fraction the rest of the window (loading, logging, saving)."""
    return record["samples_per_s"] * (1.0 - record.get("wait_fraction", 0.0)) / batch_size


def reduce_mean(values: dict[str, torch.Tensor], dist_info: Distributed) -> dict[str, float]:
    """Mean over ranks of each loss term (= the global batch mean: local batches are equal)."""
    names = sorted(values)
    stacked = torch.stack([values[n].detach().float() for n in names])
    if dist_info.active:
        dist.all_reduce(stacked)
        stacked /= dist_info.world
    return dict(zip(names, stacked.tolist(), strict=True))


# --- validation -----------------------------------------------------------------------------

def _val_indices(n: int, count: int) -> list[int]:
    return sorted({int(i) for i in np.linspace(0, n - 1, min(n, count))})


def _collate(items: Sequence[dict]) -> dict[str, torch.Tensor]:
    return {k: torch.stack([torch.as_tensor(it[k]) for it in items]) for k in items[0]}


@torch.no_grad()
def validate(s: Setup, config: TrainConfig, device: torch.device) -> dict[str, float]:
    """Held-out diffusion loss (EMA weights, fixed noise) and check-style metrics (FCD, BSD,
    implied pitch) from the FK positions of a short DDIM sample of a few windows."""
    if s.val_set is None:
        return {}
    ema = s.ema.eval()
    idx = _val_indices(len(s.val_set), config.val_windows)
    losses = mean_loss_terms(s, config, ema, s.val_set, idx, device)
    out = {f"val_{k}": v for k, v in losses.items()}
    out.update(sample_metrics(s, config, ema, device))
    return out


@torch.no_grad()
def mean_loss_terms(s: Setup, config: TrainConfig, model: nn.Module, dataset,
                    indices: Sequence[int], device: torch.device) -> dict[str, float]:
    """The loss terms of `model` averaged over `dataset[indices]`, with noise and timesteps
    fixed by the run's seed (the same draws on every call)."""
    solo = Distributed(device=device)
    totals: dict[str, float] = {}
    for start in range(0, len(indices), 16):
        chunk = indices[start:start + 16]
        batch = to_device(_collate([dataset[i] for i in chunk]), device)
        g = step_generator(config.seed + 99_991, start, device)
        terms = loss_terms(s, model, batch, g, len(chunk), solo, config, cond_drop=0.0)
        for k, v in terms.items():
            totals[k] = totals.get(k, 0.0) + float(v) * len(chunk)
    return {k: v / len(indices) for k, v in totals.items()}


def checkpoint_on_set(model_dir: Path, data: Path, device: str, **overrides: Any
                      ) -> tuple[Setup, TrainConfig]:
    """A Setup on set `data` that holds checkpoint `model_dir`'s weights (model and EMA),
    statistics and run settings (named config, loss weights, window), to measure it there."""
    saved = ckpt.read_config(model_dir)
    config = TrainConfig.from_dict({
        **saved.get("train_config", {}), "data": str(data), "batch_size": 1,
        "init_from": str(model_dir), "init_stats": True, "device": device, "num_workers": 0,
        "window": int(saved["denoiser"]["window"]), **overrides})
    dist_info = Distributed(device=torch.device(device))
    s = build(config, dist_info)
    init_weights(model_dir, s, dist_info)
    return s, config


def all_windows(root: Path, window: int, hop: int, splits: Sequence[str] = ("train", "val",
                                                                             "test")):
    """The windows of every split of set `root` that has clips, one dataset after another."""
    from torch.utils.data import ConcatDataset

    from elgar_phys.model.windows import WindowDataset

    parts = []
    for split in splits:
        try:
            parts.append(WindowDataset(root, split, window=window, hop=hop))
        except (UsageError, ValueError):  # a split with no clips
            continue
    return ConcatDataset(parts)


@torch.no_grad()
def sample_metrics(s: Setup, config: TrainConfig, model: nn.Module, device: torch.device
                   ) -> dict[str, float]:
    from elgar_phys.audio.targets import targets_from_f0
    from elgar_phys.check.measure import position_metrics
    from elgar_phys.motion.file import from_model_vector
    from elgar_phys.motion.positions import motion_positions

    if config.val_sample_windows < 1:
        return {}
    idx = _val_indices(len(s.val_set), config.val_sample_windows)
    batch = _collate([s.val_set[i] for i in idx])
    audio = s.feature_norm.normalize(batch["features"].to(device))
    g = torch.Generator(device=device)
    g.manual_seed(config.seed + 4242)
    with autocast(config, device):
        x0 = s.diffusion.ddim_sample(model, audio, steps=config.val_ddim_steps,
                                     guidance=config.val_guidance, generator=g)
    motion_vec = s.motion_norm.denormalize(x0.float()).cpu().double()
    sums: dict[str, list[float]] = {"fcd_mm": [], "bsd_mm": [], "implied_pitch_accuracy": []}
    for b in range(len(idx)):
        n = int(batch["valid"][b].sum())
        motion = from_model_vector(motion_vec[b, :n])
        targets = targets_from_f0(batch["f0"][b, :n].numpy(), batch["voiced"][b, :n].numpy())
        summary, _ = position_metrics(motion_positions(motion)[0], targets)
        for k in sums:
            v = summary.get(k)
            if v is not None and np.isfinite(v):
                sums[k].append(float(v))
    return {f"val_{k}": float(np.mean(v)) for k, v in sums.items() if v}


# --- the loop -------------------------------------------------------------------------------

class StopRequest:
    """A wall-clock budget and SIGTERM (preemption, torchrun shutting down): either ends the
    run at the next check with a checkpoint. Ranks agree through an all-reduce of the flag."""

    def __init__(self, time_limit_s: float | None, started: float | None = None):
        started = time.monotonic() if started is None else started  # a time.monotonic()
        self.deadline = None if time_limit_s is None else started + time_limit_s
        self.signalled = False
        self._previous = None
        try:
            self._previous = signal.signal(signal.SIGTERM, self._on_signal)
        except ValueError:  # not the main thread: no handler, the budget still applies
            pass

    def _on_signal(self, signum, frame) -> None:
        self.signalled = True

    def restore(self) -> None:
        if self._previous is not None:
            signal.signal(signal.SIGTERM, self._previous)

    def requested(self, dist_info: Distributed) -> bool:
        local = self.signalled or (self.deadline is not None and time.monotonic() > self.deadline)
        if not dist_info.active:
            return local
        flag = torch.tensor([float(local)], device=dist_info.device)
        dist.all_reduce(flag, op=dist.ReduceOp.MAX)
        return bool(flag.item())


@dataclass
class TrainResult:
    step: int
    out: Path
    last_checkpoint: Path | None
    final: Path | None  # the EMA-only float16 export, when the run reached its last step
    model: nn.Module | None = None  # this process's trained denoiser (unwrapped)


def train(config: TrainConfig) -> TrainResult:
    """Train (or continue) the run in `config.out`; works alone or under torchrun."""
    dist_info = setup_distributed(config.device)
    try:
        return _train(config, dist_info)
    finally:
        if dist_info.active and dist.is_initialized():
            dist.destroy_process_group()


def _train(config: TrainConfig, dist_info: Distributed) -> TrainResult:
    from torch.nn.parallel import DistributedDataParallel

    started = time.monotonic()
    out = Path(config.out)
    if dist_info.device.type == "cuda":
        torch.backends.cuda.matmul.allow_tf32 = True
        torch.backends.cudnn.allow_tf32 = True
    seed_everything(config.seed + 1_000 * dist_info.rank)
    s = build(config, dist_info)
    start = latest_checkpoint(out) if config.resume else None
    step = resume_from(start, s, config, dist_info) if start is not None else 0
    if start is None and config.init_from:
        init_weights(Path(config.init_from), s, dist_info)
    if dist_info.is_main:
        out.mkdir(parents=True, exist_ok=True)
        atomic.write_text(out / "train_config.json", json.dumps(config.to_dict(), indent=1))
    log = JsonLog(out / LOG_FILE, step if start is not None else None, dist_info.is_main)
    model: nn.Module = s.model
    if dist_info.active:
        # A local batch whose rows all train on the null condition skips the audio encoder,
        # so its parameters may go without gradients on one rank for a step.
        model = DistributedDataParallel(
            s.model, device_ids=[dist_info.device.index] if dist_info.device.type == "cuda"
            else None, find_unused_parameters=True)
    if config.compile:
        model = torch.compile(model)  # checkpoints and the EMA keep reading s.model
    sampler = GlobalBatchSampler(s.train_set, config.batch_size, dist_info.world,
                                 dist_info.rank, config.seed)
    loader_gen = torch.Generator()
    loader = DataLoader(s.train_set, batch_size=sampler.local_batch, sampler=sampler,
                        num_workers=config.num_workers, drop_last=True,
                        pin_memory=dist_info.device.type == "cuda", generator=loader_gen)
    stop = min(config.steps, config.stop_at if config.stop_at is not None else config.steps)
    last_ckpt = start
    bar = _progress(config, dist_info, step)
    stop_request = StopRequest(config.time_limit_s, started)
    check_every = max(1, min(10, config.log_every))
    model.train()
    try:
        step, last_ckpt = _loop(s, config, dist_info, model, loader, loader_gen, sampler, log,
                                bar, step, stop, last_ckpt, stop_request, check_every)
    finally:
        stop_request.restore()
    if bar is not None:
        bar.close()
    final = None
    if step >= config.steps and last_ckpt is not None:
        final = out / FINAL_DIR
        if dist_info.is_main:
            ckpt.export_checkpoint(last_ckpt, final)
        dist_info.barrier()
    return TrainResult(step, out, last_ckpt, final, s.model)


def _loop(s: Setup, config: TrainConfig, dist_info: Distributed, model: nn.Module, loader,
          loader_gen: torch.Generator, sampler: GlobalBatchSampler, log: JsonLog, bar,
          step: int, stop: int, last_ckpt: Path | None, stop_request: StopRequest,
          check_every: int) -> tuple[int, Path | None]:
    per_epoch = sampler.batches_per_epoch
    cond_drop = float(s.diffusion.config.cond_drop)
    augment = config.augment if config.augment.active else None
    window_terms: list[dict[str, torch.Tensor]] = []
    train_time, window_start = 0.0, step
    window_clock = time.perf_counter()  # wall time of the window: loading, logging included
    while step < stop:
        epoch, first = divmod(step, per_epoch)
        sampler.set_position(epoch, first)
        loader_gen.manual_seed(config.seed + epoch)
        for batch in loader:
            tick = time.perf_counter()
            for group in s.optimizer.param_groups:
                group["lr"] = lr_at(step, config)
            batch = to_device(batch, dist_info.device)
            g = step_generator(config.seed, step, dist_info.device)
            terms = loss_terms(s, model, batch, g, config.batch_size, dist_info, config,
                               cond_drop, augment)
            s.optimizer.zero_grad(set_to_none=True)
            terms["total"].backward()
            grad_norm = torch.nn.utils.clip_grad_norm_(model.parameters(), config.grad_clip)
            s.optimizer.step()
            update_ema(s.ema, s.model, ema_decay_at(step, config.ema_decay))
            step += 1
            window_terms.append({**{k: v.detach() for k, v in terms.items()},
                                 "grad_norm": grad_norm.detach()})
            if dist_info.device.type == "cuda" and step % config.log_every == 0:
                torch.cuda.synchronize()
            train_time += time.perf_counter() - tick
            if step % check_every == 0 and step < stop and stop_request.requested(dist_info):
                if dist_info.is_main:
                    print(f"stopping at step {step} (time limit or SIGTERM); the same command "
                          "resumes", file=sys.stderr)
                stop = step
            if step % config.log_every == 0 or step == stop:
                wall = time.perf_counter() - window_clock
                record = _log_record(window_terms, dist_info, step, lr_at(step - 1, config),
                                     (step - window_start) * config.batch_size / train_time)
                # Wall time outside the steps: the loader's, and any checkpoint or validation
                # since the last record. Where it is large, loader workers (or fewer runs per
                # machine) buy speed and a faster GPU does not.
                record["wait_fraction"] = max(0.0, 1.0 - train_time / max(wall, 1e-9))
                log.write(record)
                if bar is not None:
                    bar.set_postfix(loss=f"{record['total']:.4f}",
                                    sps=f"{record['samples_per_s']:.0f}")
                window_terms, train_time, window_start = [], 0.0, step
                window_clock = time.perf_counter()
            if bar is not None:
                bar.update(1)
            if step % config.val_every == 0 or step == config.steps:
                if dist_info.is_main:
                    metrics = validate(s, config, dist_info.device)
                    if metrics:
                        log.write({"step": step, "split": "val", **metrics})
                dist_info.barrier()
                model.train()
            if step % config.checkpoint_every == 0 or step == stop:
                last_ckpt = save_run_checkpoint(s, config, dist_info, step)
            if step >= stop:
                break
    return step, last_ckpt


def _progress(config: TrainConfig, dist_info: Distributed, step: int):
    if not (config.progress and dist_info.is_main):
        return None
    from tqdm import tqdm

    return tqdm(total=config.steps, initial=step, desc="train", dynamic_ncols=True)


def _log_record(window: list[dict[str, torch.Tensor]], dist_info: Distributed, step: int,
                lr: float, samples_per_s: float) -> dict:
    means = {k: torch.stack([w[k].float() for w in window]).mean() for k in window[0]}
    record: dict[str, Any] = {"step": step, "split": "train", "lr": lr,
                              "samples_per_s": samples_per_s}
    record.update(reduce_mean(means, dist_info))
    return record
