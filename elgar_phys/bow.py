"""The bow: dimensions, and where it sits given the right hand and a frog→tip direction.

The bow line frog→tip is the line of the hair (the paper's bow-string distance is measured to
it); the stick runs above the hair on the side the caller names (the cello's
`bow_stick_side`: off the strings, tilted toward the fingerboard).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class BowGeometry:
    # Frog→tip length of the playing hair line, m (ELGAR's fixed bow length; a cello bow is
    # ~730 mm overall with ~600–620 mm of hair).
    length: float = 0.75
    hair_width: float = 0.011
    hair_thickness: float = 0.002
    stick_radius_frog: float = 0.0055
    stick_radius_tip: float = 0.004
    # Stick height above the hair at the frog and at the tip.
    stick_offset_frog: float = 0.022
    stick_offset_tip: float = 0.010
    frog_size: tuple[float, float, float] = (0.045, 0.010, 0.012)  # along, across, height halves


def bow_frame(bow_dir: np.ndarray, up_hint: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotations whose x axis is `bow_dir` and z axis the stick side.

    The stick side is `up_hint` (e.g. `CelloGeometry.bow_stick_side`) made orthogonal to the bow;
    a bow parallel to the hint falls back to world z, then world y.
    """
    x = np.asarray(bow_dir, dtype=np.float64)
    x = x / np.linalg.norm(x, axis=-1, keepdims=True)
    hint = np.broadcast_to(np.asarray(up_hint, dtype=np.float64), x.shape)
    z = hint - (hint * x).sum(-1, keepdims=True) * x
    for fallback in (np.array([0.0, 0.0, 1.0]), np.array([0.0, 1.0, 0.0])):
        weak = np.linalg.norm(z, axis=-1, keepdims=True) < 1e-6
        alt = fallback - (fallback * x).sum(-1, keepdims=True) * x
        z = np.where(weak, alt, z)
    z = z / np.linalg.norm(z, axis=-1, keepdims=True)
    y = np.cross(z, x)
    return np.stack([x, y, z], -1)


@dataclass(frozen=True)
class BowSegment:
    """A bow part as a capsule in the bow frame (x frog→tip, z toward the stick)."""

    name: str
    start: tuple[float, float, float]
    end: tuple[float, float, float]
    radius: float


def bow_segments(bow: BowGeometry) -> tuple[BowSegment, ...]:
    """Hair ribbon (its centre line, half its thickness) and stick, as used by every query."""
    L = bow.length
    return (
        BowSegment("hair", (0.0, 0.0, 0.0), (L, 0.0, 0.0), bow.hair_thickness / 2),
        BowSegment("stick", (-0.03, 0.0, bow.stick_offset_frog),
                   (L + 0.012, 0.0, bow.stick_offset_tip), bow.stick_radius_frog),
    )
