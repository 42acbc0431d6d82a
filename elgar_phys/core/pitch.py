"""Pitch arithmetic: cents between frequencies."""

from __future__ import annotations

import numpy as np


def cents(f: np.ndarray, f_ref: np.ndarray) -> np.ndarray:
    """1200 log2(f / f_ref) in cents; NaN where either is NaN or not positive."""
    f = np.asarray(f, dtype=np.float64)
    f_ref = np.asarray(f_ref, dtype=np.float64)
    ok = (f > 0) & (f_ref > 0)
    ratio = np.where(ok, f, 1.0) / np.where(ok, f_ref, 1.0)
    return np.where(ok, 1200.0 * np.log2(ratio), np.nan)


def within_cents(f: np.ndarray, f_ref: np.ndarray, tol_cents: float = 50.0) -> np.ndarray:
    """Where f is within ±tol_cents of f_ref; False where either is NaN or not positive."""
    return np.nan_to_num(np.abs(cents(f, f_ref)), nan=np.inf) <= tol_cents
