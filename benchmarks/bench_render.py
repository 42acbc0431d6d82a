"""Frames per second of `elgar-phys render` to H.264 video, with today's settings and the former.

    .venv/bin/python benchmarks/bench_render.py [--seconds 10] [--repeats 2]
        [--width 1280] [--height 720]

The motion is the built-in demo performance tiled back and forth to `--seconds`. Each repeat
renders it once with `RenderConfig()` and once with the settings the renderer had before
(x264 preset "medium", the floor's reflection, capsules of 28 slices and 16 stacks), one after
the other, so that both meet the same load; the best of each counts. What is timed is
`render_video`: rasterising, reading the pixels back and encoding, not the process's start.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_refine import tiled_demo  # noqa: E402
from timing import add_repeats  # noqa: E402

from elgar_phys.render.viewer import RenderConfig, render_video  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=10.0, help="length of the motion")
    parser.add_argument("--width", type=int, default=1280)
    parser.add_argument("--height", type=int, default=720)
    add_repeats(parser, 2)
    args = parser.parse_args()
    motion = tiled_demo(max(2, int(round(args.seconds * 30))))
    now = RenderConfig(width=args.width, height=args.height)
    before = replace(now, preset="medium", reflection=True, capsule_slices=28,
                     capsule_stacks=16)
    configs = {"now": now, "before": before}
    best = dict.fromkeys(configs, float("inf"))
    with tempfile.TemporaryDirectory() as tmp:
        render_video(tiled_demo(2), Path(tmp) / "warm.mp4", now)  # GL context, imports
        for _ in range(max(1, args.repeats)):
            for name, config in configs.items():
                t0 = time.perf_counter()
                render_video(motion, Path(tmp) / f"{name}.mp4", config)
                best[name] = min(best[name], time.perf_counter() - t0)
    print(f"{motion.num_frames} frames at {args.width}x{args.height}, best of {args.repeats}")
    for name, seconds in best.items():
        print(f"{name:7s} {seconds:6.2f} s  {motion.num_frames / seconds:5.1f} frames/s")
    print(f"speed-up {best['before'] / best['now']:.2f}x")


if __name__ == "__main__":
    main()
