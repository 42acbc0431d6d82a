"""A small on-disk cache of derived arrays (grid SDF, seated rest pose) keyed by their sources.

Some inputs of the performer can only be computed where warp and trimesh are installed (exact
mesh distances); the arrays they produce are small and are cached here so that a machine with
only numpy and torch can load them. The cache key hashes the source files and data the arrays
were derived from, so any change to the geometry makes a fresh key.
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Callable, Iterable
from pathlib import Path

import numpy as np

from elgar_phys.core.atomic import atomic_open

CACHE_ENV = "ELGAR_PHYS_CACHE"
USED: list[Path] = []  # files read or written by `cached_arrays` in this process


class CacheMissError(RuntimeError):
    """A cached array is missing and cannot be computed here (no warp / trimesh)."""


def cache_dir() -> Path:
    """`$ELGAR_PHYS_CACHE`, else `~/.cache/elgar-phys`."""
    env = os.environ.get(CACHE_ENV)
    return Path(env) if env else Path.home() / ".cache" / "elgar-phys"


def source_key(modules: Iterable[str], data_files: Iterable[str] = (), extra: str = "") -> str:
    """16 hex digits of SHA-256 over the named modules' source, package data files and `extra`."""
    import importlib.util
    from importlib import resources

    h = hashlib.sha256()
    for name in modules:
        # Found, not imported: a source may need packages (trimesh) this machine lacks.
        spec = importlib.util.find_spec(name) if "." in name else None
        if spec is None or spec.origin is None:
            raise ValueError(f"{name}: give a dotted module name")
        h.update(name.encode() + b"\0" + Path(spec.origin).read_bytes() + b"\0")
    for rel in data_files:
        h.update(rel.encode() + b"\0" + resources.files("elgar_phys").joinpath(rel).read_bytes())
    h.update(extra.encode())
    return h.hexdigest()[:16]


def save_arrays(path: Path, arrays: dict[str, np.ndarray], compress: bool = True) -> Path:
    """Write an .npz atomically (temporary file in the same folder, then rename)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_open(path, "wb") as f:
        (np.savez_compressed if compress else np.savez)(f, **arrays)
    return path


def cached_arrays(stem: str, key: str, compute: Callable[[], dict[str, np.ndarray]]
                  ) -> dict[str, np.ndarray]:
    """Arrays of `<cache>/<stem>-<key>.npz`, computed and written first when missing."""
    path = cache_dir() / f"{stem}-{key}.npz"
    USED.append(path)
    if path.exists():
        with np.load(path, allow_pickle=False) as data:
            return {k: data[k] for k in data.files}
    arrays = compute()
    save_arrays(path, arrays)
    return arrays


def have_warp() -> bool:
    """Whether exact mesh queries are possible here (warp and trimesh import)."""
    try:
        import trimesh  # noqa: F401
        import warp  # noqa: F401
    except ImportError:
        return False
    return True
