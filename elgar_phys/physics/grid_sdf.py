"""The cello's signed distance sampled on a two-level grid, queried by trilinear interpolation.

A coarse grid (`coarse_m`) covers the instrument and a margin around it; every coarse cell
within `band_m` of the surface also holds a fine brick (`bricks` samples a side), so that the
distances where contacts happen are interpolated at fine spacing while the file stays small.
The samples come from the exact mesh SDF (warp) once and are cached as float16 (see `cache.py`);
queries are plain torch (differentiable in the points, any device), so the performer runs where
neither warp nor trimesh is installed.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import torch

from elgar_phys.core.cache import CacheMissError, cached_arrays, have_warp, source_key
from elgar_phys.geometry.cello import CelloGeometry, default_cello

GRID_FORMAT = 1


@dataclass(frozen=True)
class GridSpec:
    """Sampling of the grid SDF (metres)."""

    coarse_m: float = 0.01
    bricks: int = 4  # fine cells per coarse cell edge: 2.5 mm
    band_m: float = 0.008  # fine bricks wherever the surface may be this close
    clip_m: float = 0.15  # distances saturate here; the grid reaches this far past the meshes


def _grid_key(spec: GridSpec) -> str:
    return source_key(("elgar_phys.geometry.cello", "elgar_phys.geometry.cello_mesh",
                       "elgar_phys.physics.grid_sdf"),
                      ("data/cello_keypoints.json",),
                      f"{GRID_FORMAT}{sorted(asdict(spec).items())}")


def build_grid_arrays(geom: CelloGeometry | None = None, spec: GridSpec = GridSpec()
                      ) -> dict[str, np.ndarray]:
    """Sample the exact SDF of all cello meshes (needs warp and trimesh)."""
    from elgar_phys.geometry.cello_mesh import cello_meshes
    from elgar_phys.scene.kernels import MeshSDF

    meshes = list(cello_meshes(geom or default_cello()).values())
    sdf = MeshSDF.from_trimesh(*meshes, max_dist=spec.clip_m)
    verts = np.concatenate([m.vertices for m in meshes])
    h = spec.coarse_m
    lo = verts.min(0) - spec.clip_m
    n = np.ceil((verts.max(0) + spec.clip_m - lo) / h).astype(np.int64) + 1
    axes = [lo[i] + h * np.arange(n[i]) for i in range(3)]
    nodes = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    coarse = np.asarray(sdf.signed_distance(nodes).sdf, dtype=np.float64).reshape(*n)
    coarse = np.clip(coarse, -spec.clip_m, spec.clip_m)
    # A point of a cell lies within h·√3/2 of one of its corners (and the SDF is 1-Lipschitz).
    a = np.abs(coarse)
    corner_min = a[:-1, :-1, :-1]
    for dx in (0, 1):
        for dy in (0, 1):
            for dz in (0, 1):
                corner_min = np.minimum(corner_min, a[dx:n[0] - 1 + dx, dy:n[1] - 1 + dy,
                                                      dz:n[2] - 1 + dz])
    active = corner_min < spec.band_m + h * np.sqrt(3) / 2
    table = np.full(active.shape, -1, dtype=np.int32)
    cells = np.argwhere(active)
    table[active] = np.arange(len(cells), dtype=np.int32)
    b = spec.bricks
    u = np.arange(b + 1)
    local = np.stack(np.meshgrid(u, u, u, indexing="ij"), -1).reshape(-1, 3)
    # Neighbouring bricks share their faces: query each fine node once.
    nodes = (cells[:, None] * b + local[None]).reshape(-1, 3)
    fine_dims = (n - 1) * b + 1
    flat = (nodes[:, 0] * fine_dims[1] + nodes[:, 1]) * fine_dims[2] + nodes[:, 2]
    unique, inverse = np.unique(flat, return_inverse=True)
    ijk = np.stack(np.unravel_index(unique, tuple(fine_dims)), -1)
    values = np.empty(len(unique), dtype=np.float64)
    for s in range(0, len(unique), 400_000):
        pts = lo + ijk[s:s + 400_000] * (h / b)
        values[s:s + 400_000] = np.asarray(sdf.signed_distance(pts).sdf, dtype=np.float64)
    fine = np.clip(values, -spec.clip_m, spec.clip_m)[inverse].astype(np.float16)
    fine = fine.reshape(len(cells), -1)
    return dict(origin=lo, coarse_m=np.float64(h), bricks=np.int64(b),
                clip_m=np.float64(spec.clip_m), coarse=coarse.astype(np.float16), table=table,
                fine=fine.reshape(len(cells), b + 1, b + 1, b + 1))


def _trilinear(values: torch.Tensor, dims: tuple[int, int, int], base: torch.Tensor,
               idx: torch.Tensor, frac: torch.Tensor) -> torch.Tensor:
    """Interpolate `values` (flat) of grids with `dims` nodes, offset `base` per point, at
    integer node `idx` (N, 3) plus `frac` (N, 3) in [0, 1]."""
    sy, sx = dims[2], dims[1] * dims[2]
    flat = base + idx[:, 0] * sx + idx[:, 1] * sy + idx[:, 2]
    # The eight corners in one gather, x-major, then three lerps: few operations, since at a
    # few thousand points per query their count, forward and backward, sets the cost.
    corners = torch.tensor([dx * sx + dy * sy + dz for dx in (0, 1) for dy in (0, 1)
                            for dz in (0, 1)], device=flat.device)
    v = values[flat[:, None] + corners].view(-1, 2, 2, 2).to(frac.dtype)
    fx, fy, fz = frac.unbind(-1)
    v = v[:, 0] + fx[:, None, None] * (v[:, 1] - v[:, 0])
    v = v[:, 0] + fy[:, None] * (v[:, 1] - v[:, 0])
    return v[:, 0] + fz * (v[:, 1] - v[:, 0])


class GridSDF:
    """Trilinear signed distance of the cello from cached samples (torch, differentiable)."""

    def __init__(self, arrays: dict[str, np.ndarray], device: torch.device | str = "cpu",
                 dtype: torch.dtype = torch.float32):
        self.device, self.dtype = torch.device(device), dtype
        like = dict(dtype=dtype, device=self.device)
        self.origin = torch.as_tensor(np.asarray(arrays["origin"]), **like)
        self.h = float(arrays["coarse_m"])
        self.b = int(arrays["bricks"])
        self.clip = float(arrays["clip_m"])
        coarse = np.asarray(arrays["coarse"])
        self.dims = tuple(int(x) for x in coarse.shape)
        self.coarse = torch.as_tensor(coarse.astype(np.float32).reshape(-1), **like)
        self.table = torch.as_tensor(np.asarray(arrays["table"]).reshape(-1).astype(np.int64),
                                     device=self.device)
        fine = np.asarray(arrays["fine"])
        self.fine = torch.as_tensor(fine.astype(np.float32).reshape(-1), **like)
        self.num_bricks = len(fine)

    @classmethod
    def cached(cls, geom: CelloGeometry | None = None, spec: GridSpec = GridSpec(),
               device: torch.device | str = "cpu", dtype: torch.dtype = torch.float32
               ) -> GridSDF:
        """The grid of the cello's meshes from the cache, sampled first where warp exists."""
        if geom is not None and geom is not default_cello():
            raise ValueError("the grid SDF is cached for the default cello only")
        return cls(grid_arrays(spec), device, dtype)

    def to(self, device: torch.device | str | None = None, dtype: torch.dtype | None = None
           ) -> GridSDF:
        out = object.__new__(GridSDF)
        out.__dict__.update(self.__dict__)
        out.device, out.dtype = torch.device(device or self.device), dtype or self.dtype
        for name in ("origin", "coarse", "fine"):
            setattr(out, name, getattr(self, name).to(out.device, out.dtype))
        out.table = self.table.to(out.device)
        return out

    def __call__(self, points: torch.Tensor) -> torch.Tensor:
        """Signed distance (...,) of `points` (..., 3), `clip` outside the grid."""
        shape = points.shape[:-1]
        p = points.reshape(-1, 3).to(self.dtype)
        u = (p - self.origin) / self.h
        n = torch.as_tensor(self.dims, device=p.device)
        inside = ((u >= 0) & (u <= (n - 1).to(u.dtype))).all(-1)
        cell = torch.minimum(u.detach().floor().long().clamp_min(0), n - 2)
        frac = (u - cell.to(u.dtype)).clamp(0.0, 1.0)
        coarse = _trilinear(self.coarse, self.dims, torch.zeros_like(cell[:, 0]), cell, frac)
        cells = (n[0] - 1, n[1] - 1, n[2] - 1)
        brick = self.table[(cell[:, 0] * cells[1] + cell[:, 1]) * cells[2] + cell[:, 2]]
        has = brick >= 0
        g = frac * self.b
        sub = torch.minimum(g.detach().floor().long(), torch.full_like(cell, self.b - 1))
        m = self.b + 1
        fine = _trilinear(self.fine, (m, m, m), brick.clamp_min(0) * m**3, sub,
                          (g - sub.to(g.dtype)).clamp(0.0, 1.0))
        d = torch.where(has, fine, coarse)
        d = torch.where(inside, d, torch.full_like(d, self.clip))
        return d.reshape(shape).to(points.dtype)


def grid_arrays(spec: GridSpec = GridSpec()) -> dict[str, np.ndarray]:
    """The cached grid arrays of the default cello (sampled and written first where warp is
    installed)."""
    def compute() -> dict[str, np.ndarray]:
        if not have_warp():
            raise CacheMissError(
                "no cached grid SDF for this cello geometry: run `elgar-phys synth --prepare` "
                "where warp and trimesh are installed and copy the cache folder here "
                "($ELGAR_PHYS_CACHE)")
        return build_grid_arrays(default_cello(), spec)

    return cached_arrays("cello_grid_sdf", _grid_key(spec), compute)
