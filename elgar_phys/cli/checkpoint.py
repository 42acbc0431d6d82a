"""`elgar-phys checkpoint export SRC DST`: a training checkpoint in its shipped form."""

from __future__ import annotations

import argparse
from pathlib import Path

from elgar_phys.cli._arguments import check_output
from elgar_phys.errors import UsageError


def register(subparsers) -> None:
    p = subparsers.add_parser("checkpoint", help="convert a training checkpoint")
    sub = p.add_subparsers(dest="action", required=True)
    export = sub.add_parser("export", help="EMA-only float16 copy of a checkpoint, as shipped")
    export.add_argument("src", type=Path, help="a training checkpoint folder")
    export.add_argument("dst", type=Path, help="the folder to write")
    export.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from elgar_phys.model.checkpoint import CheckpointError, export_checkpoint

    check_output(args.dst, args.src, folder=True)
    try:
        out = export_checkpoint(args.src, args.dst)
    except CheckpointError as err:
        raise UsageError(str(err)) from None
    size = sum(f.stat().st_size for f in out.iterdir() if f.is_file())
    print(f"wrote {out} ({size / 1e6:.1f} MB)")
    return 0
