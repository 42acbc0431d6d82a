#!/usr/bin/env python3
"""Time and peak memory of the big honest inputs: `check` of a long motion and `generate` of a
long recording, each as its own process.

    .venv/bin/python benchmarks/bench_memory.py [--minutes 30] [--steps 2] [--threads 2]

The motion is the demo performance repeated to the length asked; the recording is the demo
recording repeated likewise. Printed: one line per command with its wall time and the peak
resident memory of its process (getrusage of the child).
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def long_motion(path: Path, minutes: float) -> Path:
    from elgar_phys.motion.file import Motion, demo_motion_path, load_motion, save_motion

    demo = load_motion(demo_motion_path())
    reps = int(np.ceil(minutes * 60 * demo.fps / demo.num_frames))

    def tile(a):
        return None if a is None else np.concatenate([a] * reps)[: int(minutes * 60 * demo.fps)]

    motion = Motion(poses=tile(demo.poses), trans=tile(demo.trans), betas=demo.betas,
                    fps=demo.fps, gender=demo.gender, bow_dir=tile(demo.bow_dir),
                    f0=tile(demo.f0), contact_string=tile(demo.contact_string),
                    contact_fraction=tile(demo.contact_fraction))
    return save_motion(motion, path)


def long_recording(path: Path, minutes: float) -> Path:
    from elgar_phys.audio.decode import load_audio
    from elgar_phys.pipeline.generate import demo_audio_path
    from elgar_phys.synth.sound import write_wav

    samples, _ = load_audio(demo_audio_path(), sr=16000)
    n = int(minutes * 60 * 16000)
    return write_wav(path, np.resize(samples, n), 16000)


def measure(argv: list[str], threads: int) -> tuple[float, float, int]:
    """(wall s, peak RSS MB, exit code) of `elgar-phys argv` in a child process."""
    env = dict(os.environ, OMP_NUM_THREADS=str(threads), MKL_NUM_THREADS=str(threads))
    before = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    start = time.perf_counter()
    res = subprocess.run([sys.executable, "-m", "elgar_phys.cli", *argv], env=env,
                         stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    wall = time.perf_counter() - start
    peak = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    if res.returncode not in (0, 1):
        print(res.stderr.strip().splitlines()[-1] if res.stderr.strip() else "", file=sys.stderr)
    # ru_maxrss of the children is the largest of them so far: each command is measured after
    # the smaller ones, so the figure is its own unless an earlier one was larger.
    return wall, max(peak, before) / 1024, res.returncode


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=30.0)
    parser.add_argument("--steps", type=int, default=2, help="DDIM steps of the generate run")
    parser.add_argument("--threads", type=int, default=2)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        motion = long_motion(tmp / "long.npz", args.minutes)
        # Not beside the motion under its name: check would take it as the motion's audio.
        audio = long_recording(tmp / "recording.wav", args.minutes)
        runs = [("check", ["check", str(motion), "--json", str(tmp / "r.json")]),
                ("generate", ["generate", str(audio), "-o", str(tmp / "g.npz"),
                              "--steps", str(args.steps)])]
        for name, argv in runs:
            wall, peak_mb, code = measure(argv, args.threads)
            print(f"{name} of {args.minutes:g} min: {wall:.1f} s, peak {peak_mb / 1024:.2f} GB, "
                  f"exit {code}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
