"""The CLI's torch threads: one per idle core, read from /proc/stat."""

from __future__ import annotations

import os

import pytest
import torch

from elgar_phys.core import threads

STAT = """cpu  900 0 300 1800 0 0 0 0 0 0
cpu0 400 0 100 500 0 0 0 0 0 0
cpu1 500 0 200 1300 0 0 0 0 0 0
intr 12345
"""


def test_cpu_times_sum_the_cpus_asked_for():
    assert threads._cpu_times({0}, STAT) == (500.0, 1000.0)
    assert threads._cpu_times({0, 1}, STAT) == (1200.0, 3000.0)
    assert threads._cpu_times({7}, STAT) is None


def test_idle_cpus_reads_a_share_of_this_processs_cpus():
    idle = threads.idle_cpus(0.02)
    if idle is None:
        pytest.skip("no /proc/stat here")
    assert 0.0 <= idle <= len(os.sched_getaffinity(0))


@pytest.mark.parametrize(("idle", "want"), [(0.0, 1), (0.4, 1), (0.6, 1), (1.6, 2), (None, 2)])
def test_one_thread_per_idle_core(monkeypatch, idle, want):
    monkeypatch.setattr(threads.os, "sched_getaffinity", lambda pid: {0, 1}, raising=False)
    monkeypatch.setattr(threads, "idle_cpus", lambda interval_s=0.05: idle)
    assert threads.threads_for_idle_cpus() == want


def test_the_cli_leaves_an_explicit_thread_count_alone(monkeypatch):
    from elgar_phys import cli

    before = torch.get_num_threads()
    monkeypatch.setattr(threads, "threads_for_idle_cpus", lambda interval_s=0.05: 1)
    try:
        monkeypatch.setenv("OMP_NUM_THREADS", "3")
        torch.set_num_threads(2)
        cli.configure_threads("cpu")
        assert torch.get_num_threads() == 2
        monkeypatch.delenv("OMP_NUM_THREADS")
        cli.configure_threads("cuda")
        assert torch.get_num_threads() == 2
        cli.configure_threads("cpu")
        assert torch.get_num_threads() == 1
    finally:
        torch.set_num_threads(before)
