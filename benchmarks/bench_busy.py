"""Generation on a busy machine: what one other process spinning on a core costs.

    .venv/bin/python benchmarks/bench_busy.py [--seconds 10] [--repeats 3]

For each OpenMP setting (the CLI's default, and the alternatives), a fresh process loads the
shipped model, generates once to warm up, then times the best of --repeats generations of a
synthetic recording (benchmarks/bench_generate.py's), first on a quiet machine, then beside one
process that spins on a core. The ratio is busy against quiet with the CLI's default; a busy
core should cost at most its share.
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

# Run in the timed process: the CLI package is imported first, as the `elgar-phys` command
# does, so any process setting it makes applies before torch starts its thread pool.
_TIMED = """
import sys, time
import elgar_phys.cli
from elgar_phys.pipeline.generate import generate
path, repeats = sys.argv[1], int(sys.argv[2])
generate(path, steps=50)
times = []
for _ in range(repeats):
    t = time.perf_counter()
    generate(path, steps=50)
    times.append(time.perf_counter() - t)
print(min(times))
"""


def _seconds(recording: Path, repeats: int, env: dict[str, str]) -> float:
    clean = {k: v for k, v in os.environ.items()
             if k not in ("OMP_WAIT_POLICY", "OMP_NUM_THREADS", "GOMP_SPINCOUNT")}
    proc = subprocess.run([sys.executable, "-c", _TIMED, str(recording), str(repeats)],
                          env={**clean, **env}, capture_output=True, text=True, check=True)
    return float(proc.stdout.split()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=10.0, help="length of the recording")
    parser.add_argument("--repeats", type=int, default=3, help="timed generations, best kept")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        recording = synthetic_recording(args.seconds, Path(tmp) / "take.wav")
        quiet = {name: _seconds(recording, args.repeats, env) for name, env in SETTINGS.items()}
        spinner = subprocess.Popen([sys.executable, "-c", "while True: pass"])
        try:
            busy = {name: _seconds(recording, args.repeats, env)
                    for name, env in SETTINGS.items()}
        finally:
            spinner.kill()
    base = quiet["cli default"]
    print(f"{args.seconds:g} s of audio, DDIM 50, shipped model, {os.cpu_count()} CPU cores, "
          f"best of {args.repeats}")
    print(f"{'setting':<26} {'quiet s':>8} {'busy s':>8} {'busy / quiet default':>21}")
    for name in SETTINGS:
        print(f"{name:<26} {quiet[name]:8.2f} {busy[name]:8.2f} {busy[name] / base:21.2f}")


if __name__ == "__main__":
    main()
