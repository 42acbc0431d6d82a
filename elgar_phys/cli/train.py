"""`elgar-phys train`: train or continue a run of the denoiser (elgar_phys.model.train).

Under torchrun it runs one process per GPU (DDP): `torchrun --standalone --nproc_per_node=8
-m elgar_phys.cli train --data DATA --config paper --out runs/paper ...`.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from elgar_phys.errors import UsageError

# TrainConfig fields whose flag is not "--" + the name with dashes (`flag_names`).
_OTHER_FLAGS = {"TrainConfig.time_limit_s": "--time-limit", "TrainConfig.bf16": "--no-bf16",
                "TrainConfig.resume=False": "--no-resume", "TrainConfig.resume": "--no-resume",
                "TrainConfig.progress": "--no-progress"}


def flag_names() -> dict[str, str]:
    """TrainConfig's fields as this command's flags, for the library's messages."""
    from dataclasses import fields

    from elgar_phys.model.train import TrainConfig

    names = {f"TrainConfig.{f.name}": "--" + f.name.replace("_", "-")
             for f in fields(TrainConfig)}
    return {**names, **_OTHER_FLAGS}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The TrainConfig fields as options."""
    from elgar_phys.model.train import ABLATIONS, TrainConfig

    d = TrainConfig()
    parser.add_argument("--data", type=Path, required=True, help="dataset folder")
    parser.add_argument("--out", type=Path, required=True, help="run folder")
    parser.add_argument("--config", default=d.config,
                        help="denoiser size: compact (CPU default), paper (~55 M), tiny")
    parser.add_argument("--ablation", choices=ABLATIONS, default=d.ablation,
                        help="loss set: geometric only, + HICL, + HICL + BICL")
    for name, kind, help_text in (
            ("batch_size", int, "global batch over all processes"),
            ("lr", float, "peak learning rate"),
            ("weight_decay", float, "AdamW weight decay"),
            ("warmup_steps", int, "linear warmup steps"),
            ("steps", int, "total optimizer steps"),
            ("min_lr_ratio", float, "final learning rate / peak (cosine decay)"),
            ("grad_clip", float, "gradient norm clip"),
            ("ema_decay", float, "EMA decay"),
            ("checkpoint_every", int, "steps between checkpoints"),
            ("keep_checkpoints", int, "checkpoints kept in the run folder"),
            ("val_every", int, "steps between validations"),
            ("log_every", int, "steps between log lines"),
            ("seed", int, "random seed"),
            ("window", int, "frames per training window"),
            ("hop", int, "frames between window starts"),
            ("num_workers", int, "data loader workers per process"),
            ("val_windows", int, "held-out windows for the validation loss"),
            ("val_sample_windows", int, "held-out windows sampled for FCD/BSD"),
            ("val_ddim_steps", int, "DDIM steps of the validation samples"),
            ("val_guidance", float, "guidance weight of the validation samples"),
    ):
        parser.add_argument("--" + name.replace("_", "-"), type=kind, default=getattr(d, name),
                            help=f"{help_text} (default {getattr(d, name)})")
    parser.add_argument("--betas", type=float, nargs=2, default=list(d.betas),
                        metavar=("B1", "B2"), help="AdamW betas")
    parser.add_argument("--dropout", type=float, default=None,
                        help="denoiser dropout (default: the named config's)")
    parser.add_argument("--w-hand", type=float, default=None, help="HICL weight override")
    parser.add_argument("--w-bow", type=float, default=None, help="BICL weight override")
    parser.add_argument("--w-penetration", type=float, default=d.w_penetration,
                        help="weight of every penetration class of x0_hat (0: none)")
    parser.add_argument("--device", default=d.device, help="auto | cpu | cuda")
    parser.add_argument("--no-bf16", action="store_true", help="float32 on CUDA too")
    parser.add_argument("--init-from", default=None, metavar="CHECKPOINT",
                        help="start a new run from these weights (e.g. the shipped model)")
    parser.add_argument("--init-stats", action="store_true",
                        help="with --init-from: keep that checkpoint's normalisation statistics")
    parser.add_argument("--no-resume", action="store_true",
                        help="start over even if the run folder has checkpoints")
    parser.add_argument("--stop-at", type=int, default=None,
                        help="end this process at this step (resume later with the same "
                             "command)")
    parser.add_argument("--time-limit", dest="time_limit_s", type=float, default=None,
                        metavar="SECONDS", help="end this process after this long, with a "
                        "checkpoint (resume later with the same command)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("--voice-variants", action="store_true",
                        help="train on every voice the set holds of each performance")
    parser.add_argument("--own-voice-repeats", type=int, default=1, metavar="N",
                        help="with --voice-variants: each window's own voice N times per "
                             "variant voice (default 1)")
    parser.add_argument("--aug-share", type=float, default=1.0,
                        help="share of the windows augmented at all (default 1)")
    for name, help_text in (
            ("aug_timbre_dropout", "probability of blanking a window's mel/chroma/polarity"),
            ("aug_gain_db", "level offset range of the log-mel, dB"),
            ("aug_tilt_db", "spectral tilt range across the mel bands, dB"),
            ("aug_eq_db", "peak of the random EQ bumps, dB"),
            ("aug_noise_floor_prob", "probability of a raised noise floor")):
        parser.add_argument("--" + name.replace("_", "-"), type=float, default=0.0,
                            help=f"{help_text} (default 0)")
    parser.add_argument("--compile", action="store_true",
                        help="torch.compile the denoiser for training (the first steps compile)")


def config_from_args(args: argparse.Namespace):
    """The TrainConfig of the parsed options; its errors name the flags."""
    from dataclasses import fields

    from elgar_phys.cli._arguments import flag_error
    from elgar_phys.model.train import TrainConfig

    if not Path(args.data).is_dir():
        raise UsageError(f"{args.data}: no such dataset folder")
    values = {f.name: getattr(args, f.name) for f in fields(TrainConfig)
              if hasattr(args, f.name)}
    values.update(data=str(args.data), out=str(args.out), bf16=not args.no_bf16,
                  resume=not args.no_resume, progress=not args.no_progress)
    try:
        return TrainConfig(**values)
    except ValueError as err:
        raise flag_error(err, flag_names()) from None


def run(args: argparse.Namespace) -> int:
    from elgar_phys.cli._arguments import flag_error
    from elgar_phys.model.train import train

    config = config_from_args(args)
    try:
        result = train(config)
    except UsageError as err:  # the run's own checks (init stats, batch split, resume)
        raise flag_error(err, flag_names()) from None
    if int(os.environ.get("RANK", "0")) == 0:
        where = result.final or result.last_checkpoint
        print(f"step {result.step}: {where}")
    return 0


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "train", help="train the denoiser on a dataset folder (DDP under torchrun)",
        description="Train or continue a run; a killed run continues exactly from its latest "
                    "checkpoint with the same command.")
    add_arguments(p)
    p.set_defaults(func=run)
