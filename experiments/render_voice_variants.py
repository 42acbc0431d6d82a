#!/usr/bin/env python3
"""Sound a synthetic set's performances again with other voices, and add them to a built set.

    render_voice_variants.py render --seed 12 --hours 1 --out VARIANTS [--voices sf:timgm6mb ...]
    render_voice_variants.py merge --data SET --variants VARIANTS

`render` needs no motion (the plan of every clip follows from the seed), so it runs where
FluidSynth and the training soundfonts are installed; `merge` runs where the set was built.
"""

from __future__ import annotations

import argparse
import sys

from elgar_phys.errors import UsageError
from elgar_phys.synth.variants import VariantConfig, merge_variants, render_variants


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    render = sub.add_parser("render", help="render the variants' features")
    d = VariantConfig()
    render.add_argument("--seed", type=int, required=True, help="the set's seed")
    render.add_argument("--hours", type=float, default=d.hours)
    render.add_argument("--clip-seconds", type=float, default=d.clip_seconds)
    render.add_argument("--voices", nargs="+", default=list(d.voices))
    render.add_argument("--per-clip", type=int, default=d.per_clip)
    render.add_argument("--no-conditions", action="store_true",
                        help="clean audio (no room, microphone or noise)")
    render.add_argument("--jobs", type=int, default=d.jobs)
    render.add_argument("--out", required=True)
    merge = sub.add_parser("merge", help="add a variants folder to a built set")
    merge.add_argument("--data", required=True)
    merge.add_argument("--variants", required=True)
    args = parser.parse_args(argv)
    try:
        if args.command == "render":
            cfg = VariantConfig(seed=args.seed, hours=args.hours, clip_seconds=args.clip_seconds,
                                voices=tuple(args.voices), per_clip=args.per_clip,
                                conditions=not args.no_conditions, jobs=args.jobs)
            print(render_variants(args.out, cfg))
        else:
            print(merge_variants(args.data, args.variants))
    except (UsageError, ValueError) as err:
        print(f"render_voice_variants: error: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
