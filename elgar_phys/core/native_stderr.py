"""Muting native libraries that print to file descriptor 2 behind Python's back."""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Iterator


@contextlib.contextmanager
def native_stderr_muted() -> Iterator[None]:
    """Silence fd 2 for the duration of a native call.

    libsndfile's mp3 decoder and Warp's CUDA probe print notices straight to fd 2, which would
    break the CLI's one-line errors. The redirect is process-wide, so wrap native calls only.
    """
    sys.stderr.flush()
    try:
        saved = os.dup(2)
    except OSError:  # no fd 2 to mute
        yield
        return
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 2)
        yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)
        os.close(devnull)
