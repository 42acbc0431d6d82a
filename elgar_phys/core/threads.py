"""Torch thread counts for the many tiny ops of geometry checks."""

from __future__ import annotations

import contextlib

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
