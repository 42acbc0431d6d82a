"""Penetration and clearance of a posed performance, per pair class, batched in warp launches.

Each pair class is answered for all frames at once: capsules (and palm-box samples) of the body
and the bow against the exact, concave cello meshes by signed distance; capsule–capsule and
capsule–string clearances by segment–segment distance. Depths are metres, > 0 = penetration.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from elgar_phys.geometry.cello import CelloGeometry, default_cello
from elgar_phys.geometry.cello_mesh import cello_meshes
from elgar_phys.scene.primitives import PosedPrimitives, PrimitiveLayout

# Pair classes of the report, in display order.
PAIR_CLASSES: dict[str, str] = {
    "hand-cello_body": "hands against the cello body, bridge and tailpiece",
    "hand-fingerboard": "hands against the fingerboard, neck and scroll",
    "bow-cello": "bow stick and hair against any part of the cello",
    "bow-body": "bow against the performer (the right hand that holds it excepted)",
    "body-cello": "legs, torso, arms and head against the cello",
    "fingers-other_strings": "left fingers pressing into strings other than the played one",
    "self": "forearms and hands against the torso",
    "feet-floor": "feet below the floor",
    "body-chair": "pelvis and thighs sinking into the seat",
}

BODY_PARTS = ("body", "bridge", "tailpiece", "endpin")
NECK_PARTS = ("fingerboard", "neck", "scroll")
CAPSULE_SAMPLES = 9
# The sampled minimum of `sdf − r` along a capsule's axis misses the true one by about
# h² / (8 r) (h: sample spacing) where the axis passes a rounded or edged surface: the bow's
# 1-mm hair sampled 9 times over 0.75 m can cross the cello's edge between two samples
# unseen. Capsules are therefore queried in pieces short enough for this error.
SAMPLE_ERROR_M = 2.5e-4
MIN_RADIUS_M = 5e-4  # the radius that sets the sample spacing of zero-radius segments
# Points on a palm box's faces are queried at most this far apart, for the same reason.
BOX_SPACING_M = 0.003
POINT_TILE = 16  # ... and culled in runs of this many neighbours
SDF_REACH_M = 0.10
WINDING_ACCURACY = 1.0


def cello_sdfs(geom: CelloGeometry | None = None, device: str = "cpu") -> dict[str, object]:
    """Warp SDFs of the cello's part groups on `device` ("cpu", "cuda", "cuda:N"), built once
    per geometry and device."""
    from elgar_phys.scene.warp_runtime import warp_device

    return _cello_sdfs(geom or default_cello(), warp_device(device))


@lru_cache(maxsize=4)
def _cello_sdfs(geom: CelloGeometry, device: str) -> dict[str, object]:
    from elgar_phys.scene.kernels import MeshSDF

    meshes = cello_meshes(geom)
    # Every interior point of a part lies within half its thickness of the surface (the body:
    # 125 mm ribs + arches → < 90 mm), so this query radius keeps every sign right while the
    # BVH prunes far points early (about 10x faster than an unbounded search on the CPU).
    max_dist = SDF_REACH_M
    # Parts stay separate meshes (the SDF takes the minimum), so overlapping parts such as the
    # end pin entering the body never confuse the sign; far parts cost one pruned BVH visit.
    # Winding-number signs at accuracy 1.0 were exact on every near-surface test point and run
    # ~1.7x faster than at 2.0; Warp's normal-based sign was wrong near thin parts.
    def group(names, reach: float) -> MeshSDF:
        return MeshSDF.from_trimesh(*[meshes[k] for k in names], max_dist=reach,
                                    winding_accuracy=WINDING_ACCURACY, device=device)

    # Capsule queries reach `max_dist` past each capsule's radius (see kernels), so thick torso
    # capsules far from the cello read as clear rather than as saturated.
    return {"body": group(BODY_PARTS, max_dist), "neck": group(NECK_PARTS, max_dist),
            "all": group(meshes, max_dist)}


@dataclass
class ClassDepth:
    """Per-frame deepest penetration of a pair class and where it happened."""

    depth: np.ndarray  # (T,) m, > 0 = penetration, may be negative (clearance)
    part: np.ndarray  # (T,) index into `parts`: the primitive that is deepest
    parts: tuple[str, ...]

    @classmethod
    def concatenate(cls, blocks: list[ClassDepth]) -> ClassDepth:
        """Consecutive blocks of frames of one pair class as one."""
        return cls(np.concatenate([b.depth for b in blocks]),
                   np.concatenate([b.part for b in blocks]), blocks[0].parts)


def capsule_pieces(length: np.ndarray, radius: np.ndarray, samples: int = CAPSULE_SAMPLES,
                   error: float = SAMPLE_ERROR_M) -> np.ndarray:
    """(K,) number of equal pieces each capsule is queried in: sample spacing at most
    sqrt(8 r · error), so the sampled depth is within about `error` of the true one."""
    # Points (radius 0, length 0) are one piece; a bare segment is sampled as a thin capsule.
    spacing = np.sqrt(8.0 * np.maximum(np.asarray(radius, dtype=np.float64), MIN_RADIUS_M) * error)
    per_piece = max(samples - 1, 1) * spacing
    return np.maximum(1, np.ceil(np.asarray(length, dtype=np.float64) / per_piece)).astype(int)


def _split(a: np.ndarray, b: np.ndarray, r: np.ndarray, pieces: np.ndarray
           ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(T, K) capsules cut into `pieces` (K,) each: (a', b', r', owner) with K' = pieces.sum()."""
    owner = np.repeat(np.arange(len(pieces)), pieces)
    first = np.repeat(np.cumsum(pieces) - pieces, pieces)
    i = np.arange(len(owner)) - first
    t0 = (i / pieces[owner])[None, :, None]
    t1 = ((i + 1) / pieces[owner])[None, :, None]
    d = b[:, owner] - a[:, owner]
    return a[:, owner] + t0 * d, a[:, owner] + t1 * d, np.asarray(r)[owner], owner


def capsule_depth(sdf, a: np.ndarray, b: np.ndarray, r: np.ndarray,
                    threads: int = 1) -> np.ndarray:
    """(T, K) penetration depth of K capsules in every frame, one launch per thread; each
    capsule's search starts from its result in the frame before. On a CUDA SDF the pieces
    are cut and measured on the device (`_capsule_depth_on_device`)."""
    if not sdf.device.is_cpu:
        return _capsule_depth_on_device(sdf, a, b, r)
    t, k = a.shape[:2]
    r = np.broadcast_to(np.asarray(r, dtype=np.float64), (k,))
    pieces = capsule_pieces(np.linalg.norm(b - a, axis=-1).max(axis=0, initial=0.0), r)
    pa, pb, pr, owner = _split(a, b, r, pieces)
    kk = len(owner)
    clearance = sdf.capsule_clearance(pa.reshape(-1, 3), pb.reshape(-1, 3),
                                      np.broadcast_to(pr, (t, kk)).reshape(-1),
                                      samples=CAPSULE_SAMPLES, threads=threads, per_frame=kk)
    starts = np.cumsum(pieces) - pieces
    return np.maximum.reduceat(-clearance.reshape(t, kk), starts, axis=1)


def _tiles(points: np.ndarray, tile: int) -> np.ndarray:
    """(T, Q, 3) points as (T · ⌈Q / tile⌉, tile, 3) runs of neighbours (a palm box's face grid
    is laid out row by row); each frame's last run is padded with its last point."""
    pad = (-points.shape[1]) % tile
    if pad:
        points = np.concatenate([points, np.repeat(points[:, -1:], pad, axis=1)], axis=1)
    return np.ascontiguousarray(points.reshape(-1, tile, 3))


def point_clearance(sdf, points: np.ndarray, band: float, tile: int = POINT_TILE
                    ) -> np.ndarray:
    """(T, Q) signed distance of points (T, Q, 3): exact wherever it is below `band`, elsewhere
    a lower bound that is not.

    A tile of `tile` neighbours whose bounding sphere lies farther than `band` from the
    surface, by one query at its centre (`point_set_clearance`), is not measured point by
    point. On a CUDA SDF every point is measured (`capsule_depth`).
    """
    t, q = points.shape[:2]
    if not sdf.device.is_cpu or t * q == 0:
        return -capsule_depth(sdf, points, points, np.zeros(q))
    sets = _tiles(points, tile)
    low = sdf.point_set_clearance(sets)
    out = np.repeat(low, tile).reshape(len(sets), tile)
    near = np.flatnonzero(low < band)
    if near.size:
        exact = sdf.signed_distance(sets[near].reshape(-1, 3)).sdf
        out[near] = np.asarray(exact, dtype=np.float64).reshape(-1, tile)
    return out.reshape(t, -1)[:, :q]


def near_point_queries(sdf, points: np.ndarray, band: float, tile: int = POINT_TILE):
    """(flat indices into the T·Q points (T, Q, 3) whose signed distance is below `band`, the
    exact query result at them, None where there are none): `point_clearance` and a query of
    the near points in one, each near point queried once on the CPU."""
    t, q = points.shape[:2]
    if not sdf.device.is_cpu or t * q == 0:
        near = np.flatnonzero(point_clearance(sdf, points, band, tile).reshape(-1) < band)
        if not near.size:
            return near, None
        res = sdf.signed_distance(points.reshape(-1, 3)[near])
        keep = np.flatnonzero(np.asarray(res.sdf) < band)
        return near[keep], result_rows(res, keep)
    sets = _tiles(points, tile)
    per_frame = sets.shape[0] // t
    close = np.flatnonzero(sdf.point_set_clearance(sets) < band)
    if not close.size:
        return close, None
    res = sdf.signed_distance(sets[close].reshape(-1, 3))
    # Tile k, place e is frame k // per_frame, point (k % per_frame) · tile + e (a padded
    # place repeats the frame's last point and is left out).
    k = np.repeat(close, tile)
    point = (k % per_frame) * tile + np.tile(np.arange(tile), len(close))
    keep = np.flatnonzero((point < q) & (np.asarray(res.sdf) < band))
    flat = (k // per_frame) * q + point
    return flat[keep], result_rows(res, keep)


def result_rows(res, rows: np.ndarray):
    """The `rows` of a query result (`SDFResult`), as numpy arrays."""
    return type(res)(*(np.asarray(a)[rows] for a in res))


def _capsule_depth_on_device(sdf, a, b, r) -> np.ndarray:
    """`capsule_depth` with the pieces (frames × pieces, the bulk of its host work) made,
    queried and reduced to capsules in torch on the SDF's CUDA device."""
    import torch

    dev = sdf.torch_device
    a = torch.as_tensor(a, dtype=torch.float64, device=dev)
    b = torch.as_tensor(b, dtype=torch.float64, device=dev)
    t, k = a.shape[:2]
    r = np.broadcast_to(np.asarray(r, dtype=np.float64), (k,))
    length = (b - a).norm(dim=-1).amax(dim=0).cpu().numpy() if t else np.zeros(k)
    pieces = capsule_pieces(length, r)
    owner = np.repeat(np.arange(k), pieces)
    i = np.arange(len(owner)) - np.repeat(np.cumsum(pieces) - pieces, pieces)
    t0 = torch.as_tensor(i / pieces[owner], device=dev)[None, :, None]
    t1 = torch.as_tensor((i + 1) / pieces[owner], device=dev)[None, :, None]
    own = torch.as_tensor(owner, device=dev)
    base, d = a[:, own], b[:, own] - a[:, own]
    kk = len(owner)
    radius = torch.as_tensor(r[owner], device=dev).expand(t, kk).reshape(-1)
    clear = sdf.capsule_clearance_torch((base + t0 * d).reshape(-1, 3),
                                        (base + t1 * d).reshape(-1, 3), radius,
                                        samples=CAPSULE_SAMPLES, per_frame=kk)
    depth = torch.full((t, k), -torch.inf, dtype=torch.float64, device=dev)
    depth.scatter_reduce_(1, own.expand(t, kk), -clear.reshape(t, kk), reduce="amax")
    return depth.cpu().numpy()


def box_face_weights(local: np.ndarray, spacing: float = BOX_SPACING_M) -> np.ndarray:
    """(Q, P) weights that carry P points of one box (its corners among them, in the box's own
    axes) to Q points on its faces at most `spacing` apart: any rigid placement of the P
    points, times these weights, places the Q points the same way (trilinear in the corners)."""
    lo, hi = local.min(0), local.max(0)
    corners = np.array([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)], float)
    corner_idx = [int(np.argmin(np.abs(local - (lo + c * (hi - lo))).sum(1))) for c in corners]
    counts = np.maximum(2, np.ceil((hi - lo) / spacing).astype(int) + 1)
    grid = []
    for axis in range(3):
        u, v = (a for a in range(3) if a != axis)
        gu, gv = np.meshgrid(np.linspace(0, 1, counts[u]), np.linspace(0, 1, counts[v]))
        for side in (0.0, 1.0):
            q = np.zeros((gu.size, 3))
            q[:, axis], q[:, u], q[:, v] = side, gu.ravel(), gv.ravel()
            grid.append(q)
    q = np.unique(np.round(np.concatenate(grid), 12), axis=0)
    w_corner = np.prod(np.where(corners[None] > 0, q[:, None], 1.0 - q[:, None]), axis=-1)
    weights = np.zeros((len(q), len(local)))
    weights[:, corner_idx] = w_corner
    return weights


def _boxes_vs_sdf(sdf, p: np.ndarray, weights: list[np.ndarray], threads: int = 1
                  ) -> np.ndarray:
    """(T, B) deepest surface point of B boxes (p: (T, B, P, 3) points of each box, carried
    onto a dense grid of its faces by its `weights` (Q, P), so that an edge of the cello
    pressing into a face between the given points is seen).

    A box whose bounding sphere holds no surface (by one query at its centre) is skipped.
    On a CUDA SDF the face points are made and measured on the device (`_boxes_on_device`).
    """
    if not sdf.device.is_cpu:
        return _boxes_on_device(sdf, p, weights)
    t = p.shape[0]
    # In tiles of neighbouring face points, so that only the part of a box near the surface
    # is measured point by point; a culled tile's bound is positive, so a depth stays exact.
    return np.stack([-sdf.point_set_clearance(
        _tiles(np.einsum("qp,tpk->tqk", w, p[:, i]), POINT_TILE), threads=threads
    ).reshape(t, -1).min(axis=1) for i, w in enumerate(weights)], axis=1)


def _boxes_on_device(sdf, p: np.ndarray, weights: list[np.ndarray]) -> np.ndarray:
    """`_boxes_vs_sdf` on the SDF's CUDA device: the dense face points (frames × points) are
    the bulk of the check's host work and its largest upload, so torch makes them there."""
    import torch

    dev = sdf.torch_device
    pt = torch.as_tensor(p, dtype=torch.float64, device=dev)
    return np.stack([-sdf.point_set_clearance_torch(
        torch.einsum("qp,tpk->tqk", torch.as_tensor(w, dtype=torch.float64, device=dev),
                     pt[:, i])) for i, w in enumerate(weights)], axis=1)


def _deepest(depths: list[np.ndarray], names: list[tuple[str, ...]]) -> ClassDepth:
    d = np.concatenate(depths, axis=1)
    parts = tuple(n for group in names for n in group)
    return ClassDepth(d.max(axis=1), d.argmax(axis=1), parts)


def _segment_pairs_depth(a0, a1, ra, b0, b1, rb, device: str = "cpu") -> np.ndarray:
    """(T, N, M) capsule–capsule penetration depth, all pairs per frame, one launch."""
    from elgar_phys.scene.kernels import segment_distance

    t, n = a0.shape[:2]
    m = b0.shape[1]
    rep = lambda x: np.repeat(x[:, :, None], m, 2).reshape(-1, 3)  # noqa: E731
    til = lambda x: np.repeat(x[:, None], n, 1).reshape(-1, 3)  # noqa: E731
    res = segment_distance(rep(a0), rep(a1), til(b0), til(b1), device=device)
    dist = np.asarray(res.distance, dtype=np.float64).reshape(t, n, m)
    return ra[None, :, None] + rb[None, None, :] - dist


def penetration_by_class(posed: PosedPrimitives, layout: PrimitiveLayout,
                         played_string: np.ndarray, geom: CelloGeometry | None = None,
                         threads: int = 1, device: str = "cpu") -> dict[str, ClassDepth]:
    """Deepest penetration per frame of every pair class but the chair (see `replay`).

    ``threads``: CPU threads that share each mesh query's frames (1: one launch each);
    ``device``: where the warp queries run ("cpu", "cuda", "cuda:N")."""
    from elgar_phys.scene.warp_runtime import warp_device

    geom = geom or default_cello()
    device = warp_device(device)
    sdfs = cello_sdfs(geom, device)
    a = posed.capsule_a.detach().cpu().numpy()
    b = posed.capsule_b.detach().cpu().numpy()
    r = layout.capsule_radius
    palms = posed.palm_points.detach().cpu().numpy()
    t = a.shape[0]
    names = layout.capsule_names
    out: dict[str, ClassDepth] = {}

    hand = layout.capsules(groups=("hand",))
    palm_names = ("left_palm", "right_palm")
    weights = [box_face_weights(local) for local in layout.palm_points_local]
    for cls, key in (("hand-cello_body", "body"), ("hand-fingerboard", "neck")):
        caps = capsule_depth(sdfs[key], a[:, hand], b[:, hand], r[hand], threads)
        palm = _boxes_vs_sdf(sdfs[key], palms, weights, threads)
        out[cls] = _deepest([caps, palm], [tuple(names[i] for i in hand), palm_names])

    rest = layout.capsules(groups=("torso", "arm", "leg", "foot", "head"))
    out["body-cello"] = _deepest(
        [capsule_depth(sdfs["all"], a[:, rest], b[:, rest], r[rest], threads)],
        [tuple(names[i] for i in rest)])

    if posed.bow_a is not None:
        ba = posed.bow_a.detach().cpu().numpy()
        bb = posed.bow_b.detach().cpu().numpy()
        br = layout.bow_radius
        out["bow-cello"] = _deepest([capsule_depth(sdfs["all"], ba, bb, br, threads)],
                                    [layout.bow_names])
        holder = layout.capsules(exclude=("right_index", "right_middle", "right_ring",
                                          "right_pinky", "right_thumb"))
        pair = _segment_pairs_depth(ba, bb, br, a[:, holder], b[:, holder], r[holder],
                                    device)
        flat = pair.reshape(t, -1)
        combo = tuple(f"{bn}/{names[i]}" for bn in layout.bow_names for i in holder)
        out["bow-body"] = ClassDepth(flat.max(1), flat.argmax(1), combo)

    fingers = layout.capsules(groups=("hand",), side="left")
    s0 = np.broadcast_to(geom.nut, (t, 4, 3))
    s1 = np.broadcast_to(geom.bridge, (t, 4, 3))
    pair = _segment_pairs_depth(a[:, fingers], b[:, fingers], r[fingers], s0, s1,
                                np.asarray(geom.string_radius), device)
    played = np.asarray(played_string)
    other = np.ones((t, 4), dtype=bool)
    has = played >= 0
    other[np.flatnonzero(has), played[has]] = False
    pair = np.where(other[:, None, :], pair, -np.inf)
    flat = pair.reshape(t, -1)
    combo = tuple(f"{names[i]}/{s}" for i in fingers for s in "CGDA")
    out["fingers-other_strings"] = ClassDepth(flat.max(1), flat.argmax(1), combo)

    arms = layout.capsules(groups=("hand",)).tolist() + [
        i for i, n in enumerate(names) if n.endswith("_elbow")]
    arms = np.asarray(arms)
    torso = np.asarray([i for i, n in enumerate(names) if n in ("spine1", "spine2", "spine3",
                                                                  "chest", "pelvis")])
    pair = _segment_pairs_depth(a[:, arms], b[:, arms], r[arms], a[:, torso], b[:, torso],
                                r[torso], device)
    flat = pair.reshape(t, -1)
    out["self"] = ClassDepth(flat.max(1), flat.argmax(1),
                             tuple(f"{names[i]}/{names[j]}" for i in arms for j in torso))

    feet = layout.capsules(groups=("foot",))
    low = np.minimum(a[:, feet, 2], b[:, feet, 2]) - r[feet]
    out["feet-floor"] = ClassDepth(-low.min(1), low.argmin(1), tuple(names[i] for i in feet))

    return out


def string_clearance(posed: PosedPrimitives, layout: PrimitiveLayout,
                     geom: CelloGeometry | None = None, device: str = "cpu"
                     ) -> np.ndarray | None:
    """(T, 4) distance from the bow hair line to each string's axis, m (None without a bow)."""
    from elgar_phys.scene.kernels import segment_distance

    if posed.bow_a is None:
        return None
    geom = geom or default_cello()
    hair = layout.bow_names.index("hair")
    a = posed.bow_a[:, hair].detach().cpu().numpy()
    b = posed.bow_b[:, hair].detach().cpu().numpy()
    t = a.shape[0]
    res = segment_distance(np.repeat(a, 4, 0), np.repeat(b, 4, 0),
                           np.tile(geom.nut, (t, 1)), np.tile(geom.bridge, (t, 1)),
                           device=device)
    return np.asarray(res.distance, dtype=np.float64).reshape(t, 4)
