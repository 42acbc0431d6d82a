"""Generation on a busy machine: what one other process spinning on a core costs.

    .venv/bin/python benchmarks/bench_busy.py [--seconds 10] [--repeats 3] [--rounds 1] \
        [--settings "cli default" "1 thread" ...]

For each OpenMP setting (the CLI's default, and the alternatives), a fresh process loads the
shipped model, generates once to warm up, then times the best of --repeats generations of a
synthetic recording (benchmarks/bench_generate.py's), first on a quiet machine, then beside one
process that spins on a core. The ratio is busy against quiet with the first setting (the CLI's
default unless told); a busy core should cost at most its share. The CLI gives torch one thread
per idle core, so its threads are printed too.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
from pathlib import Path

from bench_generate import synthetic_recording

# Each setting is the environment of a fresh process; "cli default" leaves the OpenMP
# variables as the command line leaves them (unset).
SETTINGS = {
    "cli default": {},
    "OMP_WAIT_POLICY=ACTIVE": {"OMP_WAIT_POLICY": "ACTIVE"},
    "OMP_WAIT_POLICY=PASSIVE": {"OMP_WAIT_POLICY": "PASSIVE"},
    "GOMP_SPINCOUNT=10000": {"GOMP_SPINCOUNT": "10000"},
    "GOMP_SPINCOUNT=100000": {"GOMP_SPINCOUNT": "100000"},
    "1 thread": {"OMP_NUM_THREADS": "1"},
}

# Run in the timed process: the CLI package is imported first and chooses the threads, as the
# `elgar-phys` command does before its work starts.
_TIMED = """
import sys, time
import elgar_phys.cli
from elgar_phys.pipeline.generate import generate
elgar_phys.cli.configure_threads("cpu")
path, repeats = sys.argv[1], int(sys.argv[2])
generate(path, steps=50)
times = []
for _ in range(repeats):
    t = time.perf_counter()
    generate(path, steps=50)
    times.append(time.perf_counter() - t)
import torch
print(torch.get_num_threads(), min(times))
"""


def _seconds(recording: Path, repeats: int, env: dict[str, str]) -> tuple[int, float]:
    """(torch threads, best seconds) of a fresh process."""
    clean = {k: v for k, v in os.environ.items()
             if k not in ("OMP_WAIT_POLICY", "OMP_NUM_THREADS", "GOMP_SPINCOUNT")}
    proc = subprocess.run([sys.executable, "-c", _TIMED, str(recording), str(repeats)],
                          env={**clean, **env}, capture_output=True, text=True, check=True)
    threads, seconds = proc.stdout.split()[-2:]
    return int(threads), float(seconds)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=10.0, help="length of the recording")
    parser.add_argument("--repeats", type=int, default=3, help="timed generations, best kept")
    parser.add_argument("--rounds", type=int, default=1,
                        help="quiet and busy passes over the settings, alternating; the best "
                             "of each is kept (a shared machine's noise is in one pass)")
    parser.add_argument("--settings", nargs="+", choices=list(SETTINGS), default=list(SETTINGS))
    args = parser.parse_args()
    quiet: dict[str, tuple[int, float]] = {}
    busy: dict[str, tuple[int, float]] = {}

    def keep(into: dict, name: str, result: tuple[int, float]) -> None:
        if name not in into or result[1] < into[name][1]:
            into[name] = result

    with tempfile.TemporaryDirectory() as tmp:
        recording = synthetic_recording(args.seconds, Path(tmp) / "take.wav")
        for _ in range(args.rounds):
            for name in args.settings:
                keep(quiet, name, _seconds(recording, args.repeats, SETTINGS[name]))
            spinner = subprocess.Popen([sys.executable, "-c", "while True: pass"])
            try:
                for name in args.settings:
                    keep(busy, name, _seconds(recording, args.repeats, SETTINGS[name]))
            finally:
                spinner.kill()
    base = quiet[args.settings[0]][1]
    print(f"{args.seconds:g} s of audio, DDIM 50, shipped model, {os.cpu_count()} CPU cores, "
          f"best of {args.repeats} x {args.rounds} rounds; ratios against {args.settings[0]} quiet")
    print(f"{'setting':<26} {'quiet s':>8} {'busy s':>8} {'busy / quiet':>13} "
          f"{'threads quiet, busy':>20}")
    for name in args.settings:
        (tq, q), (tb, b) = quiet[name], busy[name]
        print(f"{name:<26} {q:8.2f} {b:8.2f} {b / base:13.2f} {f'{tq}, {tb}':>20}")


if __name__ == "__main__":
    main()
