"""Peak memory of `elgar-phys generate` against the length of the recording.

    .venv/bin/python benchmarks/bench_long_generate.py [--minutes 1 5 30] [--steps 50]

Each length is a synthetic recording (benchmarks/bench_generate.py's wandering notes) generated
and checked by the command line tool in a child process, whose resident-set peak comes from
`os.wait4`. Every stage works in blocks (60-s feature blocks; `GenerateConfig.chunk_windows`
windows sampled at once; the check's `chunk_frames`), so past the first block only per-frame
results grow with the length. DDIM steps do not change the memory (every step of a chunk runs
on the same tensors), so `--steps` can be lowered to bound the time of long runs; the wall
time is printed with the step count.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent


def write_recording(seconds: float, path: Path) -> None:
    """benchmarks/bench_generate.py's synthetic recording, written by a child process of its own.

    This process must stay small: the generating child is spawned from it, and Linux carries
    the parent's resident high-water mark into the child's `ru_maxrss` at exec.
    """
    code = ("import sys; sys.path.insert(0, sys.argv[1]); "
            "from bench_generate import synthetic_recording; "
            "synthetic_recording(float(sys.argv[2]), sys.argv[3])")
    subprocess.run([sys.executable, "-c", code, str(HERE), str(seconds), str(path)],
                   check=True)


def generate_peak(wav: Path, out: Path, steps: int, check: bool) -> tuple[float, float, int]:
    """(wall s, peak resident MB, exit code) of one `elgar-phys generate` run."""
    cmd = [sys.executable, "-m", "elgar_phys.cli", "generate", str(wav), "-o", str(out),
           "--steps", str(steps)] + ([] if check else ["--no-check"])
    # stderr to a file, not a pipe: a full pipe would block the child while we wait on it.
    with tempfile.TemporaryFile() as err:
        start = time.perf_counter()
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=err)
        _, status, usage = os.wait4(proc.pid, 0)
        wall = time.perf_counter() - start
        code = os.waitstatus_to_exitcode(status)
        if code not in (0, 1):  # 1: the motion was written but failed its check
            err.seek(0)
            sys.stderr.write(err.read().decode(errors="replace")[-2000:])
    return wall, usage.ru_maxrss / 1024, code


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, nargs="+", default=[1.0, 5.0, 30.0])
    ap.add_argument("--steps", type=int, default=50, help="DDIM steps")
    ap.add_argument("--no-check", action="store_true", help="skip the check summary")
    args = ap.parse_args()
    print(f"{'audio min':>9s}  {'frames':>7s}  {'wall s':>8s}  {'peak MB':>8s}  exit  "
          f"(DDIM {args.steps}, check {'off' if args.no_check else 'on'})", flush=True)
    with tempfile.TemporaryDirectory() as tmp:
        for minutes in args.minutes:
            wav = Path(tmp) / f"{minutes:g}min.wav"
            write_recording(minutes * 60.0, wav)
            out = Path(tmp) / f"{minutes:g}min.npz"
            wall, peak, code = generate_peak(wav, out, args.steps, not args.no_check)
            frames = len(np.load(out, allow_pickle=False)["poses"]) if out.exists() else 0
            print(f"{minutes:9g}  {frames:7d}  {wall:8.1f}  {peak:8.0f}  {code:4d}", flush=True)
            wav.unlink()


if __name__ == "__main__":
    main()
