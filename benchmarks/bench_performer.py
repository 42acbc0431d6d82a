"""Frames per second of the IK performer: clips solved one by one against one batched solve.

    .venv/bin/python benchmarks/bench_performer.py [--clips 4] [--iterations 100] [--device cuda]
        [--sdf grid|warp|auto] [--threads 1]

The clips are the demo passage (6.4 s) with its notes moved to other strings and positions.
"""

from __future__ import annotations

import argparse
import time

import torch
from timing import add_threads, set_torch_threads

from elgar_phys.synth.performer import (
    Note,
    PerformerConfig,
    demo_passage,
    passage_targets,
    perform,
    perform_batch,
    resolve_sdf,
)


def clip_notes(k: int) -> list[Note]:
    """The demo passage moved down k strings (where there is one) and up k semitones."""
    out = []
    for n in demo_passage():
        string = max(n.string - (k % 3), 0) if n.string >= 0 else n.string
        semis = n.semitones + (k % 4) if n.semitones > 0 else 0
        out.append(n._replace(string=string, semitones=semis))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--clips", type=int, default=4)
    ap.add_argument("--iterations", type=int, default=100)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--sdf", default="auto")
    add_threads(ap, 1)
    ap.add_argument("--skip-single", action="store_true", help="only the batched solve")
    args = ap.parse_args()
    set_torch_threads(args.threads)
    cfg = PerformerConfig(iterations=args.iterations, device=args.device, sdf=args.sdf)
    clips = [passage_targets(clip_notes(k)) for k in range(args.clips)]
    frames = sum(c.num_frames for c in clips)
    perform(clips[0], PerformerConfig(iterations=2, device=args.device, sdf=args.sdf))  # warm-up
    print(f"device {args.device}, sdf {resolve_sdf(cfg)}, {args.iterations} iterations, "
          f"{len(clips)} clips, {frames} frames")
    if not args.skip_single:
        t = time.perf_counter()
        for c in clips:
            perform(c, cfg)
        single = time.perf_counter() - t
        print(f"one by one: {single:.2f} s, {frames / single:.1f} frames/s")
    if args.device.startswith("cuda"):
        torch.cuda.synchronize()
        torch.cuda.reset_peak_memory_stats()
    t = time.perf_counter()
    perform_batch(clips, cfg)
    batched = time.perf_counter() - t
    print(f"batched:    {batched:.2f} s, {frames / batched:.1f} frames/s")
    if args.device.startswith("cuda"):
        print(f"peak GPU memory {torch.cuda.max_memory_allocated() / 2**30:.2f} GiB")


if __name__ == "__main__":
    main()
