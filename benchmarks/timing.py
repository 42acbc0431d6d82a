"""Timing helpers the benchmarks share.

`best_of` runs a callable a number of times (after optional warm-up calls) and keeps the best
wall-clock and the best process-CPU seconds; `sync` is called after each run so that work a
device queued (warp, CUDA) is inside the measurement. `add_repeats` and `add_threads` are the
`--repeats` and `--threads` options most benchmarks take, `set_torch_threads` applies the
latter, and `resident_peak_mb` reads a process's resident-set peak.

The benchmarks import this as `timing`: Python puts a script's own folder on `sys.path`.
"""

from __future__ import annotations

import argparse
import resource
import time
from collections.abc import Callable
from pathlib import Path
from typing import NamedTuple


class Best(NamedTuple):
    """The best of several runs, in seconds."""

    wall: float
    cpu: float


def best_of(fn: Callable[[], object], repeats: int, *, warmup: int = 0,
            sync: Callable[[], object] | None = None) -> Best:
    """Best wall and best process-CPU seconds of `repeats` calls of `fn`, after `warmup`
    untimed calls (compilation, caches)."""
    for _ in range(warmup):
        fn()
        if sync is not None:
            sync()
    walls, cpus = [], []
    for _ in range(max(1, repeats)):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        if sync is not None:
            sync()
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    return Best(min(walls), min(cpus))


def add_repeats(parser: argparse.ArgumentParser, default: int) -> None:
    """`--repeats N` (also spelt `--repeat`): timed runs, the best one counts."""
    parser.add_argument("--repeats", "--repeat", dest="repeats", type=int, default=default,
                        help=f"timed runs; the best counts (default {default})")


def add_threads(parser: argparse.ArgumentParser, default: int | None = None,
                help: str = "torch CPU threads") -> None:
    """`--threads N`; None leaves the library's default."""
    parser.add_argument("--threads", type=int, default=default, help=help)


def set_torch_threads(threads: int | None) -> None:
    """torch's intra-op threads, when a number is given."""
    if threads:
        import torch

        torch.set_num_threads(threads)


def resident_peak_mb() -> float:
    """This process's resident-set peak. VmHWM starts afresh at exec; ru_maxrss would carry the
    peak of the parent that forked the process."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
