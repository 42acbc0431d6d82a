"""Logging and progress bars: one place decides what goes to stderr.

Library modules log through `logging.getLogger(__name__)` (all under "elgar_phys") and draw
progress with `bar()`; the command line calls `configure(verbosity)` once. Bars appear only on a
terminal and not when quiet, so a log file or a pipe never fills with redrawn lines; messages
at INFO show on a terminal (or with -v anywhere), warnings always.
"""

from __future__ import annotations

import logging
import sys
from collections.abc import Callable, Iterable
from typing import Any

ROOT = "elgar_phys"

# None: not configured, bars follow the terminal; False: quiet (no bars at all).
_bars: bool | None = None


def stderr_is_terminal() -> bool:
    try:
        return sys.stderr.isatty()
    except (AttributeError, ValueError):  # replaced or closed streams
        return False


def configure(verbosity: int = 0) -> None:
    """Set the package's log level and the bars: verbosity < 0 (-q) warnings only and no
    bars; 0 INFO on a terminal, warnings only elsewhere; 1 (-v) INFO anywhere; 2 (-vv) DEBUG."""
    global _bars
    _bars = verbosity >= 0
    if verbosity < 0:
        level = logging.WARNING
    elif verbosity == 0:
        level = logging.INFO if stderr_is_terminal() else logging.WARNING
    else:
        level = logging.INFO if verbosity == 1 else logging.DEBUG
    logger = logging.getLogger(ROOT)
    logger.setLevel(level)
    if not any(getattr(h, "elgar_phys", False) for h in logger.handlers):
        handler = _StderrHandler(sys.stderr)
        handler.elgar_phys = True
        handler.setFormatter(logging.Formatter("%(message)s"))
        logger.addHandler(handler)
    logger.propagate = False


class _StderrHandler(logging.StreamHandler):
    """Writes to the sys.stderr of the moment (tests and redirections replace it), never to
    one held since it was made, which may be closed by now."""

    @property
    def stream(self):
        return sys.stderr

    @stream.setter
    def stream(self, value) -> None:
        pass


def bars_enabled() -> bool:
    """Whether progress bars are drawn: stderr is a terminal and output is not quiet."""
    return _bars is not False and stderr_is_terminal()


def bar(iterable: Iterable | None = None, **tqdm_options: Any):
    """A tqdm bar on stderr, disabled unless `bars_enabled()` (or by `disable=True`)."""
    from tqdm import tqdm

    tqdm_options.setdefault("leave", False)
    disable = bool(tqdm_options.pop("disable", False)) or not bars_enabled()
    return tqdm(iterable, disable=disable, file=sys.stderr, **tqdm_options)


class StageBars:
    """A `progress(stage, done, total)` callback drawing one bar per stage; a context manager
    that closes them."""

    def __init__(self, prefix: str = "") -> None:
        self.prefix = prefix
        self.bars: dict[str, Any] = {}

    def __enter__(self) -> StageBars:
        return self

    def __call__(self, stage: str, done: int, total: int) -> None:
        b = self.bars.get(stage)
        if b is None:
            b = self.bars[stage] = bar(total=total, desc=f"{self.prefix}{stage}")
        b.update(done - b.n)

    def close(self) -> None:
        for b in self.bars.values():
            b.close()
        self.bars.clear()

    def __exit__(self, *exc: object) -> None:
        self.close()


ProgressCallback = Callable[[str, int, int], None]
