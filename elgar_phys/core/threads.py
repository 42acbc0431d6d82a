"""Torch thread counts: one per core this process may use, less the cores others keep busy."""

from __future__ import annotations

import contextlib
import os
import time

import torch


@contextlib.contextmanager
def torch_threads(n: int):
    """The check's torch work is many tiny batched 3×3 ops: one thread beats a contended pool."""
    before = torch.get_num_threads()
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def _cpu_times(cpus: set[int], stat: str) -> tuple[float, float] | None:
    """(busy, total) jiffies summed over `cpus` from the text of /proc/stat."""
    busy = total = 0.0
    seen = 0
    for line in stat.splitlines():
        name, _, rest = line.partition(" ")
        if not name.startswith("cpu") or name == "cpu" or int(name[3:]) not in cpus:
            continue
        fields = [float(x) for x in rest.split()]
        idle = fields[3] + (fields[4] if len(fields) > 4 else 0.0)  # idle + iowait
        used = sum(fields[:8])  # guest time is already inside user time
        busy += used - idle
        total += used
        seen += 1
    return (busy, total) if seen else None


def idle_cpus(interval_s: float = 0.05) -> float | None:
    """How many of the CPUs this process may run on sat idle over `interval_s` (this process
    waits meanwhile, so what is busy is others' work); None where /proc/stat is unreadable."""
    cpus = os.sched_getaffinity(0) if hasattr(os, "sched_getaffinity") else set()
    try:
        with open("/proc/stat") as f:
            first = _cpu_times(cpus, f.read())
        time.sleep(interval_s)
        with open("/proc/stat") as f:
            second = _cpu_times(cpus, f.read())
    except (OSError, ValueError):
        return None
    if first is None or second is None or second[1] <= first[1]:
        return None
    busy_share = (second[0] - first[0]) / (second[1] - first[1])
    return len(cpus) * min(max(1.0 - busy_share, 0.0), 1.0)


def threads_for_idle_cpus(interval_s: float = 0.05) -> int:
    """A torch thread per idle CPU, at least one. A pool thread that shares its core with
    another process waits for it at every one of the many small parallel regions of sampling,
    so a busy core costs more than its share unless the pool leaves it out."""
    usable = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (
        os.cpu_count() or 1)
    if usable == 1:  # nothing to choose: no need to wait for a count
        return 1
    idle = idle_cpus(interval_s)
    if idle is None:
        return usable
    return max(1, min(usable, int(idle + 0.5)))
