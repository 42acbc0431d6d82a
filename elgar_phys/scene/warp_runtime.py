"""One place that configures and starts NVIDIA Warp, so all callers share one cache and device."""

from __future__ import annotations

import os
from pathlib import Path

import warp as wp

from elgar_phys.core.native_stderr import native_stderr_muted
from elgar_phys.errors import UsageError

_initialized = False


def _cache_dir() -> str:
    env = os.environ.get("WARP_CACHE_PATH")
    if env:
        return env
    return str(Path.home() / ".cache" / "elgar-phys" / "warp")


def init_warp() -> None:
    """Start Warp once with a project-local kernel cache and no banner; later calls are no-ops.

    The cache directory only takes effect if Warp has not already been initialised elsewhere.
    """
    global _initialized
    if _initialized:
        return
    wp.config.kernel_cache_dir = _cache_dir()
    wp.config.quiet = True  # Warp < 1.10
    if hasattr(wp.config, "log_level"):  # newer Warp gates the banner by log level instead
        wp.config.log_level = wp.LOG_WARNING
    if _has_cuda_driver():
        wp.init()
    else:
        with native_stderr_muted():  # its "no CUDA driver" notice is expected here
            wp.init()
    _initialized = True


def _has_cuda_driver() -> bool:
    import ctypes.util

    return ctypes.util.find_library("cuda") is not None or Path("/usr/lib/wsl/lib").exists()


def default_device() -> str:
    """Return ``"cuda"`` when a CUDA device is usable, else ``"cpu"``."""
    init_warp()
    return "cuda" if wp.is_cuda_available() else "cpu"


def warp_device(device: object = None) -> str:
    """Warp's name for a torch-style device ("cpu", "cuda", "cuda:N", or a ``torch.device``);
    None: `default_device()`.

    A CUDA device warp cannot reach (no driver, too few devices) is a UsageError: the same
    name torch accepts must not fall back to the CPU unannounced.
    """
    init_warp()
    if device is None:
        return default_device()
    name = str(device)
    if name == "cpu":
        return "cpu"
    kind, _, index = name.partition(":")
    if kind != "cuda" or (index and not index.isdigit()):
        raise UsageError(f"device {name}: not a device name (cpu, cuda, cuda:N)")
    if not wp.is_cuda_available():
        raise UsageError(f"device {name}: warp finds no CUDA device on this machine")
    count = wp.get_cuda_device_count()
    if index and int(index) >= count:
        raise UsageError(f"device {name}: warp sees {count} CUDA device(s)")
    return name
