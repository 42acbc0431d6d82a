"""`elgar-phys synth`: build (or resume) the synthetic training set."""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from elgar_phys.errors import UsageError


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "synth", help="build the synthetic dataset (scores -> IK performer -> audio -> features)",
        description="Build the synthetic dataset in OUT: clip i is drawn from the seed and i, so "
                    "a build is deterministic and an interrupted one resumes where it stopped. "
                    "--prepare only fills the cache of derived geometry (grid SDF, seated pose) "
                    "that machines without warp/trimesh need.")
    p.add_argument("--out", type=Path, help="dataset folder (created)")
    p.add_argument("--hours", type=float, default=2.0, help="total length (default 2)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--clip-seconds", type=float, default=30.0)
    p.add_argument("--jobs", type=int, default=0,
                   help="worker processes for scores, audio and features (0: cores - 1)")
    p.add_argument("--device", default="cpu", help="the performer's torch device (cuda)")
    p.add_argument("--iterations", type=int, default=None,
                   help="IK iterations per solve (default: the performer's)")
    p.add_argument("--batch-frames", type=int, default=30000,
                   help="frames solved together on the device (default 30000)")
    p.add_argument("--hover-mm", type=float, default=None,
                   help="height of the higher fingers over the string (default: the "
                        "performer's, 20; the sets of stages 1-3: 13)")
    p.add_argument("--sdf", choices=("auto", "warp", "grid"), default="auto",
                   help="cello distances: the cached grid SDF (auto: the shipped model's "
                        "sets) or exact warp queries (CPU)")
    p.add_argument("--cache", type=Path, default=None,
                   help="cache folder of derived geometry (default $ELGAR_PHYS_CACHE or "
                        "~/.cache/elgar-phys)")
    p.add_argument("--prepare", action="store_true",
                   help="only compute the cached geometry (needs warp and trimesh) and exit")
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from elgar_phys.core.cache import CACHE_ENV, CacheMissError, cache_dir
    from elgar_phys.synth.dataset import BuildConfig, build_dataset, prepare_cache
    from elgar_phys.synth.performer import PerformerConfig

    if args.cache is not None:
        os.environ[CACHE_ENV] = str(args.cache.resolve())  # the workers inherit it
    if args.prepare:
        try:
            files = prepare_cache()
        except CacheMissError as err:
            raise UsageError(str(err)) from None
        print(f"cache {cache_dir()}:")
        for f in files:
            print(f"  {f.name}  {f.stat().st_size / 1e6:.1f} MB")
        return 0
    if args.out is None:
        raise UsageError("synth needs --out DIR (or --prepare)")
    if args.hours <= 0 or args.clip_seconds <= 0:
        raise UsageError("--hours and --clip-seconds must be positive")
    if args.batch_frames < 1 or args.jobs < 0:
        raise UsageError("--batch-frames must be >= 1 and --jobs >= 0")
    if args.device.startswith("cuda"):
        import torch

        if not torch.cuda.is_available():
            raise UsageError(f"--device {args.device}: CUDA is not available here")
    performer = PerformerConfig(sdf=args.sdf, progress=not args.no_progress)
    if args.iterations is not None:
        if args.iterations < 1:
            raise UsageError("--iterations must be >= 1")
        performer = replace(performer, iterations=args.iterations)
    if args.hover_mm is not None:
        # The solve keeps tips hover_slack_m below it, and the check counts 8 mm as touching.
        if not 12.0 <= args.hover_mm <= 60.0:
            raise UsageError("--hover-mm must be in [12, 60]")
        performer = replace(performer, hover_m=args.hover_mm / 1e3)
    cfg = BuildConfig(hours=args.hours, seed=args.seed, clip_seconds=args.clip_seconds,
                      jobs=args.jobs, device=args.device, batch_frames=args.batch_frames,
                      performer=performer, progress=not args.no_progress)
    try:
        manifest = build_dataset(args.out, cfg)
    except CacheMissError as err:
        raise UsageError(str(err)) from None
    print(f"wrote {manifest}")
    return 0
