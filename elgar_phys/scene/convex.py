"""Convex pieces of the cello body for MuJoCo, which collides every mesh as its convex hull.

The body's cross-sections across its long axis are convex (the arches crown at the bridge), but
its outline is not: the C-bouts curve inward, and a hull of a long slab across them bridges the
recess with solid that the exact shell (what the warp kernels query) does not have. Here the
slabs are cut where the outline and arches bend, each as long as its hull stays within
`tolerance_m` of the exact body, so a slab is short at the C-bouts' corners and long over the
bouts. Everything follows from `CelloGeometry`; nothing needs a decomposition library.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import TYPE_CHECKING

import numpy as np

from elgar_phys.geometry.cello import CelloGeometry, default_cello

if TYPE_CHECKING:
    import trimesh


@dataclass(frozen=True)
class PieceConfig:
    tolerance_m: float = 3e-4  # how far a piece's hull may stand outside the exact body
    stations: int = 9  # cross-sections each hull spans
    section_points: int = 64  # points per top and back outline of a cross-section
    grid: int = 384  # candidate piece ends along the body


def _section_world(geom: CelloGeometry, v: float, n: int) -> np.ndarray:
    bf = geom.body_frame
    local = geom.body_section_local(v, n)
    return bf.to_world(local[:, 0], local[:, 1], local[:, 2])


def _outside(geom: CelloGeometry, local: np.ndarray) -> np.ndarray:
    """How far body-frame points (..., 3) lie outside the body, measured along the outline's
    normal or the arch's: zero inside, and near the exact distance for the small overshoots
    of a hull."""
    x, v, z = local[..., 0], local[..., 1], local[..., 2]
    inside_v = (v >= 0.0) & (v <= geom.body_length)
    w = geom.body_half_width(v)
    top = geom.top_surface_z(np.clip(x, -w, w), v)
    # The back mirrors the top's arch about the ribs (the same profile, its own height).
    back = geom.rib_height + (-top) * (geom.back_arch_height / geom.top_arch_height)
    out = np.maximum.reduce([np.abs(x) - w, top - z, z - back, np.zeros_like(x)])
    return np.where(inside_v, out, np.inf)


def _span_points(geom: CelloGeometry, v0: float, v1: float, config: PieceConfig) -> np.ndarray:
    """Body-frame points on the sections of [v0, v1] and on the rulings between them."""
    steps = np.linspace(0.0, 1.0, config.stations)
    secs = np.stack([geom.body_section_local(v, config.section_points)
                     for v in v0 + steps * (v1 - v0)])  # (S, 2n, 3)
    s = np.linspace(0.0, 1.0, 9)[:, None, None, None]
    # Straight lines between neighbouring stations and between the end sections: the hull holds
    # both, and where the outline curves inward they leave the body first.
    lines = [secs[:-1][None] * (1 - s) + secs[1:][None] * s,
             (secs[0] * (1 - s[..., 0, :, :]) + secs[-1] * s[..., 0, :, :])[:, None]]
    return np.concatenate([seg.reshape(-1, 3) for seg in lines])


def _excess(geom: CelloGeometry, v0: float, v1: float, config: PieceConfig) -> float:
    return float(_outside(geom, _span_points(geom, v0, v1, config)).max())


def piece_spans(geom: CelloGeometry | None = None, config: PieceConfig = PieceConfig()
                ) -> tuple[tuple[float, float], ...]:
    """(start, end) along the body (from its lower end) of every piece: each as long as its
    hull's excess stays within the tolerance, the next starting at its middle.

    MuJoCo's depth is how far a shape must move to leave one piece, so a shape near a piece's
    end could leave through it and read shallower than it is; with pieces overlapping by half,
    every point lies in a piece that extends a quarter of its length beyond it on both sides.
    """
    return _spans(geom or default_cello(), config)


@lru_cache(maxsize=4)
def _spans(geom: CelloGeometry, config: PieceConfig) -> tuple[tuple[float, float], ...]:
    grid = np.linspace(0.0, geom.body_length, config.grid + 1)
    spans = []
    i = 0
    while True:
        # The longest span within the tolerance (a longer span's hull only grows).
        lo, hi = i + 1, config.grid
        while lo < hi:
            mid = (lo + hi + 1) // 2
            if _excess(geom, grid[i], grid[mid], config) <= config.tolerance_m:
                lo = mid
            else:
                hi = mid - 1
        j = lo
        spans.append((float(grid[i]), float(grid[j])))
        if j >= config.grid:
            return tuple(spans)
        i = max(i + 1, (i + j) // 2)


def body_pieces(geom: CelloGeometry | None = None, config: PieceConfig = PieceConfig()
                ) -> list[trimesh.Trimesh]:
    """Convex hulls of the body over its `piece_spans`, world frame."""
    import trimesh

    geom = geom or default_cello()
    steps = np.linspace(0.0, 1.0, config.stations)
    parts = []
    for v0, v1 in piece_spans(geom, config):
        # The rounded ends widen like sqrt(distance): sections crowd toward them.
        s = steps**2 if v0 == 0.0 else (1 - (1 - steps) ** 2 if v1 >= geom.body_length else steps)
        pts = np.concatenate([_section_world(geom, v, config.section_points)
                              for v in v0 + s * (v1 - v0)])
        parts.append(trimesh.convex.convex_hull(pts))
    return parts
