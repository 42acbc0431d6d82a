"""Atomic output: every file is written under a unique temporary name beside its target, then
renamed over it, so a reader sees the old file or the whole new one and never half of one.

The temporary file is made by `tempfile.mkstemp` (mode 0600); before the rename it gets the mode
a plain `open()` would have given (0666 less the user's umask), so outputs are shared as the
user's other files are.
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import IO, Any


def current_umask() -> int:
    """The process umask, read without changing it where the kernel reports it."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    mask = os.umask(0o022)  # elsewhere: set and restore at once
    os.umask(mask)
    return mask


def _temporary(path: Path) -> tuple[int, Path]:
    if path.is_dir():  # the rename would fail only after the work; say it by the output's name
        raise IsADirectoryError(errno.EISDIR, "is a folder, expected a file name", str(path))
    # The target's suffix is kept last: writers such as numpy's savez and matplotlib's savefig
    # choose the format (or append an extension) from the name.
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=f".tmp{path.suffix}",
                                   dir=path.parent)
    except OSError as err:  # named by the output, not by the temporary name
        raise OSError(err.errno, f"cannot write here ({err.strerror})", str(path)) from None
    return fd, Path(tmp)


def _publish(fd: int | None, tmp: Path, path: Path) -> None:
    mode = 0o666 & ~current_umask()
    if fd is not None:
        os.fchmod(fd, mode)
    else:
        os.chmod(tmp, mode)
    os.replace(tmp, path)


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """A temporary path beside `path` for a writer that takes a file name; renamed over `path`
    when the block ends without an exception, removed otherwise."""
    path = Path(path)
    fd, tmp = _temporary(path)
    os.close(fd)
    try:
        yield tmp
        _publish(None, tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


@contextlib.contextmanager
def atomic_open(path: str | os.PathLike, mode: str = "wb") -> Iterator[IO[Any]]:
    """`open(path, mode)` for writing ("w" or "wb"), published atomically on success."""
    if mode not in ("w", "wb"):
        raise ValueError(f"atomic_open writes whole files ('w' or 'wb'), not {mode!r}")
    path = Path(path)
    fd, tmp = _temporary(path)
    try:
        with os.fdopen(fd, mode) as f:
            yield f
            f.flush()
            os.fchmod(f.fileno(), 0o666 & ~current_umask())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_with(path: str | os.PathLike, write: Callable[[Path], object]) -> Path:
    """Call `write(temporary_path)` and publish its file at `path`."""
    with atomic_path(path) as tmp:
        write(tmp)
    return Path(path)


def write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    with atomic_open(path, "wb") as f:
        f.write(data)
    return Path(path)


def write_text(path: str | os.PathLike, text: str) -> Path:
    with atomic_open(path, "w") as f:
        f.write(text)
    return Path(path)


def write_json(path: str | os.PathLike, data: Any, **dump_options: Any) -> Path:
    return write_text(path, json.dumps(data, **dump_options))


def write_npy(path: str | os.PathLike, array: Any) -> Path:
    """`np.save` (never pickling) published atomically; the folder is made if missing."""
    import numpy as np

    Path(path).parent.mkdir(parents=True, exist_ok=True)
    with atomic_open(path, "wb") as f:
        np.save(f, array, allow_pickle=False)
    return Path(path)
