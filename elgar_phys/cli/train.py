"""`elgar-phys train`: the same options as `python -m elgar_phys.model.train` (torchrun works too)."""

from __future__ import annotations

import argparse


def _run(args: argparse.Namespace) -> int:
    from elgar_phys.model.train import run

    return run(args)


def register(subparsers) -> None:
    from elgar_phys.model.train import add_arguments

    p = subparsers.add_parser(
        "train", help="train the denoiser on a dataset folder (DDP under torchrun)",
        description="Train or continue a run; a killed run continues exactly from its latest "
                    "checkpoint with the same command.")
    add_arguments(p)
    p.set_defaults(func=_run)
