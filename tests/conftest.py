"""Shared fixtures: the optional real reference sample beside the checkout."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
REFERENCE = ROOT.parent / "shared" / "reference"
SPD = REFERENCE / "spd_cello01"

os.environ.setdefault("WARP_CACHE_PATH", str(ROOT / ".cache" / "warp"))
os.environ.setdefault("MUJOCO_GL", "egl")


@pytest.fixture(scope="session")
def spd_dir() -> Path:
    if not (SPD / "cello01_smplx.npz").exists():
        pytest.skip("../shared/reference is absent")
    return SPD
