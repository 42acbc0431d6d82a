"""Many recordings: one `elgar-phys generate DIR` against one `elgar-phys generate` per file.

    .venv/bin/python benchmarks/bench_batch.py                  # 20 recordings of 3 s, DDIM 10
    .venv/bin/python benchmarks/bench_batch.py --count 5 --seconds 2 --steps 4 --no-check
    .venv/bin/python benchmarks/bench_batch.py --together 1 8 --no-check --no-single

The recordings are benchmarks/bench_generate.py's synthetic ones (the project's bowed voice, a
different seed each). Both sides run the same settings and the check of each motion against
its recording (unless --no-check), each side with a fresh pitch cache (ELGAR_PHYS_CACHE), so
neither reads f0 the other computed. Prints both wall times and their ratio; the separate
processes run one after another, as a shell loop would. What the batch saves is each
process's start (imports, model and CREPE loads, warp and MuJoCo set-up); the check's CREPE-full
f0 of every recording is the same work on both sides.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from bench_generate import synthetic_recording  # noqa: E402


def _generate(args: list[str], cache: Path) -> float:
    """Wall seconds of one `elgar-phys generate` process (its exit code 1, a failed check, is
    a finding, not a failure of the run)."""
    env = dict(os.environ, ELGAR_PHYS_CACHE=str(cache))
    cmd = [sys.executable, "-m", "elgar_phys.cli", "generate", *args, "-q"]
    start = time.perf_counter()
    proc = subprocess.run(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                          text=True)
    if proc.returncode not in (0, 1):
        raise SystemExit(f"{' '.join(cmd)} failed:\n{proc.stderr}")
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--count", type=int, default=20, help="recordings")
    parser.add_argument("--seconds", type=float, default=3.0, help="length of each")
    parser.add_argument("--steps", type=int, default=10, help="DDIM steps (both sides)")
    parser.add_argument("--no-check", action="store_true", help="generate only")
    parser.add_argument("--jobs", type=int, default=1, help="the batch's worker processes")
    parser.add_argument("--together", type=int, nargs="+", default=[1], metavar="N",
                        help="the batch's recordings per DDIM loop; one batch run each")
    parser.add_argument("--device", default="cpu", help="both sides' --device")
    parser.add_argument("--no-single", action="store_true",
                        help="time the batch runs only (no separate calls)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        src = tmp / "recordings"
        src.mkdir()
        for i in range(args.count):
            synthetic_recording(args.seconds, src / f"take{i:02d}.wav", seed=i)
        common = ["--steps", str(args.steps), "--device", args.device] + (
            ["--no-check"] if args.no_check else [])
        batches = {}
        for n in args.together:
            # A fresh pitch cache each: no run reads f0 that another computed.
            batches[n] = _generate([str(src), "-o", str(tmp / f"batch{n}"), "--jobs",
                                    str(args.jobs), "--together", str(n), *common],
                                   tmp / f"cache_batch{n}")
        single = 0.0
        if not args.no_single:
            (tmp / "single").mkdir()
            for wav in sorted(src.iterdir()):
                single += _generate([str(wav), "-o", str(tmp / "single" / f"{wav.stem}.npz"),
                                     *common], tmp / "cache_single")
    check = "without" if args.no_check else "with"
    print(f"{args.count} recordings of {args.seconds:g} s, DDIM {args.steps}, {check} the "
          f"check, {args.device}, {os.cpu_count()} CPU cores")
    for n, seconds in batches.items():
        ratio = f", {single / seconds:.2f}x the separate calls" if single else ""
        print(f"  one `generate DIR --jobs {args.jobs} --together {n}`: {seconds:7.1f} s{ratio}")
    if single:
        print(f"  {args.count} separate `generate` calls: {single:7.1f} s")


if __name__ == "__main__":
    main()
