"""`elgar-phys info`: validate a motion file and summarise it."""

from __future__ import annotations

import argparse

from elgar_phys.cli._arguments import (
    load_motion_arg,
    motion_args,
)


def register(subparsers) -> None:
    p = subparsers.add_parser("info", help="validate a motion file and summarise it")
    motion_args(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    m = load_motion_arg(args)  # validated: gender is printable text, so it is shown as it is
    bow = "absent" if m.bow_dir is None else "present"
    print(f"{args.motion}: {m.num_frames} frames at {m.fps:g} fps ({m.duration_s:.2f} s), "
          f"gender {m.gender}, bow {bow}")
    return 0
