"""Sampling time and resident peak against `chunk_windows` / `batch_windows`, on the CPU.

    .venv/bin/python benchmarks/bench_sampling_memory.py [--minutes 5] [--steps 3] \
        [--settings 256/64 64/64 64/16]

Each setting samples the same random features (the shipped model, DDIM `--steps`) in a child
process of its own, which prints its wall time and its peak (VmHWM of its own address space,
so the parent's size does not leak in). The motion does not depend on `batch_windows`;
`chunk_windows` changes where chunks start, so a long sample changes with it.
"""

from __future__ import annotations

import argparse
import subprocess
import sys

CHILD = """
import sys, time
import numpy as np, torch
from elgar_phys.pipeline import generate as gen
from elgar_phys.model.checkpoint import load_checkpoint
frames, steps, chunk, batch = (int(v) for v in sys.argv[1:5])
model = load_checkpoint(gen.resolve_checkpoint(None), "cpu")
feats = np.random.default_rng(0).standard_normal((frames, model.feature_spec.dim))
config = gen.GenerateConfig(steps=steps, chunk_windows=chunk, batch_windows=batch)
start = time.perf_counter()
gen.sample_motion_vectors(model, feats.astype(np.float32), config)
wall = time.perf_counter() - start
hwm = next(int(line.split()[1]) for line in open("/proc/self/status") if line.startswith("VmHWM"))
print(f"{wall:.2f} {hwm / 1024:.0f}")
"""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=5.0)
    ap.add_argument("--steps", type=int, default=3)
    ap.add_argument("--settings", nargs="+", default=["256/64", "64/64", "64/16"],
                    help="chunk_windows/batch_windows pairs")
    args = ap.parse_args()
    frames = int(round(args.minutes * 60 * 30))
    print(f"{frames} frames of random features, DDIM {args.steps}")
    print(f"{'chunk/batch':>11s}  {'sampling s':>10s}  {'peak MB':>8s}")
    for setting in args.settings:
        chunk, batch = (int(v) for v in setting.split("/"))
        out = subprocess.run([sys.executable, "-c", CHILD, str(frames), str(args.steps),
                              str(chunk), str(batch)], capture_output=True, text=True,
                             check=True).stdout.split()
        print(f"{setting:>11s}  {float(out[0]):10.1f}  {float(out[1]):8.0f}", flush=True)


if __name__ == "__main__":
    main()
