"""Time and size of every export format for a long motion.

    python benchmarks/bench_export.py [--frames 5400] [--repeat 2]

The built-in demo motion is tiled back and forth to `--frames` (5400 = 3 minutes at 30 fps)
with 1 mrad of noise on every angle (USD's crate stores a repeated value once, so exact
repeats would understate its size), and written in each format the installed packages allow
(glTF needs pygltflib, USD usd-core), plain and with the capsule body; wall seconds (best of
`--repeat`) and megabytes are printed.
The cello meshes are built once before timing, as every export after the first reuses them.
"""

from __future__ import annotations

import argparse
import importlib.util
import tempfile
from dataclasses import replace
from pathlib import Path

import numpy as np
from timing import add_repeats, best_of

from elgar_phys.export import ExportOptions, write_export
from elgar_phys.motion.file import Motion, demo_motion_path, load_motion


def tiled(motion: Motion, frames: int, noise_rad: float = 1e-3) -> Motion:
    """`motion` played forward and back until it has `frames` frames, every angle jittered."""
    order = np.concatenate([np.arange(motion.num_frames), np.arange(motion.num_frames)[::-1]])
    index = np.resize(order, frames)
    jitter = np.random.default_rng(0).normal(0.0, noise_rad, (frames, motion.poses.shape[1]))
    return replace(motion, poses=motion.poses[index] + jitter, trans=motion.trans[index],
                   bow_dir=None if motion.bow_dir is None else motion.bow_dir[index],
                   f0=None, contact_string=None, contact_fraction=None)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=5400)
    add_repeats(parser, 2)
    args = parser.parse_args()
    motion = tiled(load_motion(demo_motion_path()), args.frames)
    suffixes = [".bvh"]
    if importlib.util.find_spec("pygltflib"):
        suffixes.append(".glb")
    if importlib.util.find_spec("pxr"):
        suffixes += [".usdc", ".usda"]
    from elgar_phys.geometry.cello_mesh import cello_meshes

    cello_meshes()
    print(f"{motion.num_frames} frames at {motion.fps:g} fps")
    print(f"{'format':<8} {'capsules':<9} {'seconds':>8} {'MB':>7}")
    with tempfile.TemporaryDirectory() as tmp:
        for suffix in suffixes:
            for capsules in (False, True):
                if capsules and suffix == ".bvh":
                    continue
                path = Path(tmp) / f"out{suffix}"
                options = ExportOptions(capsules=capsules)
                best = best_of(lambda p=path, o=options: write_export(motion, p, o),
                               args.repeats).wall
                print(f"{suffix:<8} {'yes' if capsules else 'no':<9} {best:8.2f} "
                      f"{path.stat().st_size / 1e6:7.1f}")


if __name__ == "__main__":
    main()
