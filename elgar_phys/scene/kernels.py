"""Batched distance queries as Warp kernels: mesh SDF, capsule-vs-mesh and segment-vs-segment.

A whole performance (every frame, every finger/bow/body primitive) is answered in one launch, on
CUDA when present and on the CPU otherwise. Each query has three entry points:

* a numpy one (``signed_distance``, ``segment_distance`` ...) for checks and reports;
* a ``*_wp`` one taking and returning ``wp.array`` so it can be recorded on a ``wp.Tape``;
* torch autograd wrappers (``sdf_torch``, ``segment_distance_torch``) for refinement.

Gradients use Danskin's theorem: the minimising closest point / segment parameters are held
constant while the distance is differentiated, which is exact wherever the minimiser is unique
(away from medial axes and exact ties) and avoids differentiating through the BVH search.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterable
from concurrent.futures import ThreadPoolExecutor
from typing import Any, NamedTuple

import numpy as np
import torch
import warp as wp

from elgar_phys.scene.warp_runtime import default_device, init_warp

# |d1 x d2|^2 / (|d1|^2 |d2|^2) below this counts as parallel: the distance error from skipping the
# interior solution is then at most ~1e-6 of the segment length.
_PARALLEL_EPS = 1.0e-12
# Below this distance (m) the direction p - closest is noise; use the face normal instead.
_SURFACE_EPS = 1.0e-6
# Slack (m) on bounds that prune work, far above float32 rounding at the scene's scale (~1e-7 m),
# so pruning never changes a result.
_BOUND_EPS = 1.0e-5
_FAR = 1.0e30
# Axis samples one capsule-clearance thread keeps bounds for (more: the two-pass fallback).
_MAX_CLEARANCE_SAMPLES = 16
_sample_vec = wp.types.vector(length=_MAX_CLEARANCE_SAMPLES, dtype=float)
# Capsules one clearance thread takes in sequence, each search starting from the last result.
_HINT_RUN = 32

Array = np.ndarray | wp.array


class SDFResult(NamedTuple):
    """Signed distance (negative inside), closest surface point and outward SDF gradient."""

    sdf: Array
    closest: Array
    normal: Array


class CapsuleResult(NamedTuple):
    """Capsule clearance ``min_t sdf(axis(t)) - radius`` (negative = penetration depth).

    ``t`` is the minimising axis parameter in [0, 1]; ``closest`` and ``normal`` belong to the
    axis point there.
    """

    distance: Array
    t: Array
    closest: Array
    normal: Array


class SegmentResult(NamedTuple):
    """Closest distance between segments and the parameters s (first) and t (second) in [0, 1]."""

    distance: Array
    s: Array
    t: Array


# --------------------------------------------------------------------------------------------
# Warp functions
# --------------------------------------------------------------------------------------------


@wp.func
def _stop_vec2(x: wp.vec2) -> wp.vec2:
    return x


@wp.func_grad(_stop_vec2)
def _stop_vec2_grad(x: wp.vec2, adj_ret: wp.vec2):
    pass


@wp.func
def _point_segment_param(p: wp.vec3, q0: wp.vec3, d: wp.vec3, dd: float) -> float:
    if dd <= 0.0:
        return 0.0
    return wp.clamp(wp.dot(p - q0, d) / dd, 0.0, 1.0)


@wp.func
def _closest_on_segment(p: wp.vec3, a: wp.vec3, b: wp.vec3) -> wp.vec3:
    d = b - a
    return a + _point_segment_param(p, a, d, wp.dot(d, d)) * d


@wp.func
def _closest_on_triangle(p: wp.vec3, a: wp.vec3, b: wp.vec3, c: wp.vec3) -> wp.vec3:
    """Closest point via plane projection and edge projections.

    Warp's own float32 barycentrics drift tangentially by ~1e-5 m on long thin triangles; that
    barely moves the distance but tilts the gradient ``(p - c) / d`` badly near the surface.
    """
    n = wp.cross(b - a, c - a)
    nn = wp.dot(n, n)
    if nn > 0.0:
        q = p - n * (wp.dot(p - a, n) / nn)
        inside_bc = wp.dot(wp.cross(b - q, c - q), n) >= 0.0
        inside_ca = wp.dot(wp.cross(c - q, a - q), n) >= 0.0
        inside_ab = wp.dot(wp.cross(a - q, b - q), n) >= 0.0
        if inside_bc and inside_ca and inside_ab:
            return q
    best = _closest_on_segment(p, a, b)
    cand = _closest_on_segment(p, b, c)
    if wp.length_sq(p - cand) < wp.length_sq(p - best):
        best = cand
    cand = _closest_on_segment(p, c, a)
    if wp.length_sq(p - cand) < wp.length_sq(p - best):
        best = cand
    return best


@wp.func
def _closest_on_face(mesh: wp.uint64, face: int, p: wp.vec3) -> wp.vec3:
    a = wp.mesh_eval_position(mesh, face, 1.0, 0.0)
    b = wp.mesh_eval_position(mesh, face, 0.0, 1.0)
    c = wp.mesh_eval_position(mesh, face, 0.0, 0.0)
    return _closest_on_triangle(p, a, b, c)


@wp.func_native("return wp::mesh_query_winding_number(mesh, p, accuracy);")
def _winding_number(mesh: wp.uint64, p: wp.vec3, accuracy: float) -> float:
    """Warp's fast winding number on its own (its Python API only offers it fused with a
    closest-point search), so the sign is computed only where a point could be inside."""
    ...


@wp.func
def _depth_bound(
    slab_dirs: wp.array2d(dtype=wp.vec3),
    slab_lo: wp.array2d(dtype=float),
    slab_hi: wp.array2d(dtype=float),
    m: int,
    p: wp.vec3,
) -> float:
    """Deepest that p could lie inside mesh m, from slabs that hold the whole mesh.

    From an interior point, a ray along any slab direction leaves the mesh before it leaves
    the slab, so the surface is no farther than the nearer slab face; negative: p is outside.
    """
    bound = float(_FAR)
    for k in range(slab_dirs.shape[1]):
        x = wp.dot(slab_dirs[m, k], p)
        bound = wp.min(bound, wp.min(x - slab_lo[m, k], slab_hi[m, k] - x))
    return bound + _BOUND_EPS


@wp.func
def _closest_on_meshes(
    mesh_ids: wp.array(dtype=wp.uint64),
    slab_dirs: wp.array2d(dtype=wp.vec3),
    slab_lo: wp.array2d(dtype=float),
    slab_hi: wp.array2d(dtype=float),
    p: wp.vec3,
    max_dist: float,
    target: float,
    accuracy: float,
) -> tuple[wp.vec3, wp.vec3, float, float]:
    """Closest point and its face normal over all meshes (by signed distance, i.e. union), the
    sign of p there (0 when nothing lies within ``max_dist``) and a lower bound of the union.

    Exact whenever the union lies below ``target``: each mesh is searched only as far as a
    value below ``target`` can lie (or as deep as p could be inside it), which prunes the BVH
    search far more than ``max_dist`` does. Pass ``target >= max_dist`` for the plain query.
    """
    closest = p
    face_normal = wp.vec3(0.0)
    best_sign = float(0.0)  # noqa: UP018 - Warp needs a typed, mutable loop variable
    best_val = float(max_dist)
    lower = float(max_dist)
    for m in range(mesh_ids.shape[0]):
        depth = _depth_bound(slab_dirs, slab_lo, slab_hi, m, p)
        reach = wp.min(max_dist, wp.max(target, depth))
        if reach > 0.0:
            if accuracy > 0.0:
                q = wp.mesh_query_point_no_sign(mesh_ids[m], p, reach)
            else:  # angle-weighted normals: exact for watertight meshes and much cheaper
                q = wp.mesh_query_point_sign_normal(mesh_ids[m], p, reach)
            if q.result:
                c = _closest_on_face(mesh_ids[m], q.face, p)
                dist = wp.length(p - c)
                sign = q.sign
                if accuracy > 0.0:
                    # Farther than p could be deep inside: outside, no winding number needed.
                    sign = 1.0
                    if dist <= depth:
                        if _winding_number(mesh_ids[m], p, accuracy) > 0.5:
                            sign = -1.0
                val = sign * dist
                lower = wp.min(lower, val)
                if best_sign == 0.0 or val < best_val:
                    closest = c
                    face_normal = wp.mesh_eval_face_normal(mesh_ids[m], q.face)
                    best_sign = sign
                    best_val = val
            else:  # nothing nearer than the reach, and p is not that deep inside
                lower = wp.min(lower, reach)
        else:  # p is outside this mesh and no value below the target can come from it
            lower = wp.min(lower, 0.0)
    return closest, face_normal, best_sign, lower


# Constant for differentiation (Danskin). This also matters for correctness: Warp's reverse pass
# does not replay dynamic loops, so the loop's selection must live behind a custom adjoint.
@wp.func_grad(_closest_on_meshes)
def _closest_on_meshes_grad(
    mesh_ids: wp.array(dtype=wp.uint64),
    slab_dirs: wp.array2d(dtype=wp.vec3),
    slab_lo: wp.array2d(dtype=float),
    slab_hi: wp.array2d(dtype=float),
    p: wp.vec3,
    max_dist: float,
    target: float,
    accuracy: float,
    adj_closest: wp.vec3,
    adj_face_normal: wp.vec3,
    adj_sign: float,
    adj_lower: float,
):
    pass


@wp.func
def _union_sdf(closest: wp.vec3, face_normal: wp.vec3, sign: float, p: wp.vec3,
               max_dist: float) -> tuple[float, wp.vec3]:
    """Signed distance and outward gradient from the closest point; (max_dist, 0) if none."""
    sdf = float(max_dist)
    normal = wp.vec3(0.0)
    if sign != 0.0:
        d = p - closest
        dist = wp.length(d)
        if dist > _SURFACE_EPS:
            sdf = sign * dist
            normal = d * (sign / dist)
        else:
            normal = face_normal
            sdf = wp.dot(d, normal)
    return sdf, normal


@wp.func
def _mesh_sdf(
    mesh_ids: wp.array(dtype=wp.uint64),
    slab_dirs: wp.array2d(dtype=wp.vec3),
    slab_lo: wp.array2d(dtype=float),
    slab_hi: wp.array2d(dtype=float),
    p: wp.vec3,
    max_dist: float,
    accuracy: float,
) -> tuple[float, wp.vec3, wp.vec3]:
    """Union SDF (negative inside) with closest point and outward gradient; points beyond
    ``max_dist`` get (max_dist, p, 0)."""
    closest, face_normal, sign, lower = _closest_on_meshes(
        mesh_ids, slab_dirs, slab_lo, slab_hi, p, max_dist, max_dist, accuracy)
    sdf, normal = _union_sdf(closest, face_normal, sign, p, max_dist)
    return sdf, closest, normal


@wp.func
def _mesh_sdf_below(
    mesh_ids: wp.array(dtype=wp.uint64),
    slab_dirs: wp.array2d(dtype=wp.vec3),
    slab_lo: wp.array2d(dtype=float),
    slab_hi: wp.array2d(dtype=float),
    p: wp.vec3,
    max_dist: float,
    target: float,
    accuracy: float,
) -> wp.vec2:
    """(sdf, lower bound of sdf): the sdf is exact (as `_mesh_sdf`) when it lies below
    ``target``; above it, only the bound is meaningful. Not differentiable."""
    closest, face_normal, sign, lower = _closest_on_meshes(
        mesh_ids, slab_dirs, slab_lo, slab_hi, p, max_dist, target, accuracy)
    sdf, normal = _union_sdf(closest, face_normal, sign, p, max_dist)
    return wp.vec2(sdf, wp.min(lower, sdf))


@wp.func
def _segment_params(p0: wp.vec3, p1: wp.vec3, q0: wp.vec3, q1: wp.vec3) -> wp.vec2:
    """Minimising (s, t): the interior line-line solution if it lies in the unit square, else the
    best of the four endpoint-vs-segment candidates. Robust for parallel and point segments."""
    d1 = p1 - p0
    d2 = q1 - q0
    a = wp.dot(d1, d1)
    e = wp.dot(d2, d2)

    t = _point_segment_param(p0, q0, d2, e)
    best = wp.vec2(0.0, t)
    best_sq = wp.length_sq(p0 - (q0 + t * d2))

    t = _point_segment_param(p1, q0, d2, e)
    dsq = wp.length_sq(p1 - (q0 + t * d2))
    if dsq < best_sq:
        best = wp.vec2(1.0, t)
        best_sq = dsq

    s = _point_segment_param(q0, p0, d1, a)
    dsq = wp.length_sq(p0 + s * d1 - q0)
    if dsq < best_sq:
        best = wp.vec2(s, 0.0)
        best_sq = dsq

    s = _point_segment_param(q1, p0, d1, a)
    dsq = wp.length_sq(p0 + s * d1 - q1)
    if dsq < best_sq:
        best = wp.vec2(s, 1.0)
        best_sq = dsq

    # Cross-product form of the line-line solution keeps precision for near-parallel lines.
    n = wp.cross(d1, d2)
    nn = wp.dot(n, n)
    if nn > _PARALLEL_EPS * a * e:
        r = p0 - q0
        s = wp.dot(n, wp.cross(d2, r)) / nn
        t = wp.dot(n, wp.cross(d1, r)) / nn
        if s >= 0.0 and s <= 1.0 and t >= 0.0 and t <= 1.0:
            dsq = wp.length_sq(p0 + s * d1 - (q0 + t * d2))
            if dsq < best_sq:
                best = wp.vec2(s, t)
    return best


@wp.func
def _segment_distance(p0: wp.vec3, p1: wp.vec3, q0: wp.vec3, q1: wp.vec3) -> wp.vec3:
    """(distance, s, t) with the parameters held constant for the gradient."""
    st = _stop_vec2(_segment_params(p0, p1, q0, q1))
    d = wp.length(p0 + st[0] * (p1 - p0) - (q0 + st[1] * (q1 - q0)))
    return wp.vec3(d, st[0], st[1])


@wp.func
def _axis_param(k: int, samples: int) -> float:
    if samples == 1:
        return 0.5
    return float(k) / float(samples - 1)


# --------------------------------------------------------------------------------------------
# Kernels
# --------------------------------------------------------------------------------------------


@wp.kernel
def _sdf_kernel(
    mesh_ids: wp.array(dtype=wp.uint64),
    slab_dirs: wp.array2d(dtype=wp.vec3),
    slab_lo: wp.array2d(dtype=float),
    slab_hi: wp.array2d(dtype=float),
    points: wp.array(dtype=wp.vec3),
    max_dist: float,
    accuracy: float,
    sdf: wp.array(dtype=float),
    closest: wp.array(dtype=wp.vec3),
    normal: wp.array(dtype=wp.vec3),
):
    i = wp.tid()
    s, c, n = _mesh_sdf(mesh_ids, slab_dirs, slab_lo, slab_hi, points[i], max_dist, accuracy)
    sdf[i] = s
    closest[i] = c
    normal[i] = n


@wp.kernel
def _capsule_sample_kernel(
    mesh_ids: wp.array(dtype=wp.uint64),
    slab_dirs: wp.array2d(dtype=wp.vec3),
    slab_lo: wp.array2d(dtype=float),
    slab_hi: wp.array2d(dtype=float),
    a: wp.array(dtype=wp.vec3),
    b: wp.array(dtype=wp.vec3),
    radius: wp.array(dtype=float),
    samples: int,
    max_dist: float,
    accuracy: float,
    value: wp.array2d(dtype=float),
    closest: wp.array2d(dtype=wp.vec3),
    normal: wp.array2d(dtype=wp.vec3),
):
    i, k = wp.tid()
    t = _axis_param(k, samples)
    # Reach past the radius, so a thick capsule far from every surface reads as clear.
    s, c, n = _mesh_sdf(mesh_ids, slab_dirs, slab_lo, slab_hi, a[i] + t * (b[i] - a[i]),
                        max_dist + radius[i], accuracy)
    value[i, k] = s - radius[i]
    closest[i, k] = c
    normal[i, k] = n


@wp.func
def _row_argmin(value: wp.array2d(dtype=float), i: int, samples: int) -> int:
    best = int(0)  # noqa: UP018 - Warp needs a typed, mutable loop variable
    best_val = value[i, 0]
    for k in range(1, samples):
        v = value[i, k]
        if v < best_val:
            best_val = v
            best = k
    return best


# The index is piecewise constant; the custom adjoint also keeps Warp's reverse pass from
# skipping the dynamic loop.
@wp.func_grad(_row_argmin)
def _row_argmin_grad(value: wp.array2d(dtype=float), i: int, samples: int, adj_ret: int):
    pass


@wp.kernel
def _capsule_min_kernel(
    value: wp.array2d(dtype=float),
    closest: wp.array2d(dtype=wp.vec3),
    normal: wp.array2d(dtype=wp.vec3),
    samples: int,
    out_distance: wp.array(dtype=float),
    out_t: wp.array(dtype=float),
    out_closest: wp.array(dtype=wp.vec3),
    out_normal: wp.array(dtype=wp.vec3),
):
    i = wp.tid()
    best = _row_argmin(value, i, samples)
    out_distance[i] = value[i, best]
    out_t[i] = _axis_param(best, samples)
    out_closest[i] = closest[i, best]
    out_normal[i] = normal[i, best]


@wp.func
def _capsule_samples_min(
    mesh_ids: wp.array(dtype=wp.uint64),
    slab_dirs: wp.array2d(dtype=wp.vec3),
    slab_lo: wp.array2d(dtype=float),
    slab_hi: wp.array2d(dtype=float),
    a: wp.vec3,
    b: wp.vec3,
    r: float,
    c: float,
    samples: int,
    max_dist: float,
    accuracy: float,
) -> float:
    """The capsule kernels' minimum over axis samples of ``sdf - r``, given the value ``c`` at
    the axis midpoint: samples are taken best first by a Lipschitz lower bound (the SDF changes
    no faster than the distance along the axis); each is searched only as far as could beat the
    best so far, and samples whose bound cannot are never searched."""
    reach = max_dist + r
    axis = b - a
    length = wp.length(axis) * (1.0 + _BOUND_EPS)
    lower = _sample_vec()
    done = _sample_vec()
    best = float(_FAR)
    k = int(samples // 2)
    # The first sample lies within |t - 1/2| * length of the centre, so its value is below this.
    target = c + wp.abs(_axis_param(k, samples) - 0.5) * length + 2.0 * _BOUND_EPS
    while k >= 0:
        t = _axis_param(k, samples)
        v = _mesh_sdf_below(mesh_ids, slab_dirs, slab_lo, slab_hi, a + t * axis, reach, target,
                            accuracy)
        if v[0] >= target and best == _FAR:
            target = _FAR  # the centre's bound did not hold (a sign flip): search in full
            continue
        if v[0] < target and v[0] - r < best:
            best = v[0] - r
        lower[k] = v[1]
        done[k] = 1.0
        # Next: the unsearched sample with the lowest bound, if that bound could still win.
        target = best + r + _BOUND_EPS
        k = int(-1)  # noqa: UP018 - Warp needs a typed, mutable loop variable
        next_bound = target
        for j in range(samples):
            if done[j] == 0.0:
                tj = _axis_param(j, samples)
                lj = c - wp.abs(tj - 0.5) * length - _BOUND_EPS
                for e in range(samples):
                    if done[e] != 0.0:
                        lj = wp.max(lj, lower[e] - wp.abs(tj - _axis_param(e, samples)) * length)
                if lj < next_bound:
                    next_bound = lj
                    k = j
    return best


@wp.kernel(enable_backward=False)
def _capsule_clearance_kernel(
    mesh_ids: wp.array(dtype=wp.uint64),
    slab_dirs: wp.array2d(dtype=wp.vec3),
    slab_lo: wp.array2d(dtype=float),
    slab_hi: wp.array2d(dtype=float),
    a: wp.array(dtype=wp.vec3),
    b: wp.array(dtype=wp.vec3),
    radius: wp.array(dtype=float),
    centre: wp.array(dtype=wp.vec3),
    bound: wp.array(dtype=wp.float64),
    stride: int,
    run: int,
    samples: int,
    max_dist: float,
    centre_reach: float,
    accuracy: float,
    centre_sdf: wp.array(dtype=float),
    clearance: wp.array(dtype=float),
):
    """One thread per run of ``run`` capsules ``stride`` apart (one body part over consecutive
    frames): for each, the culling query at its centre, then, if its bounding sphere holds
    surface, the same minimum over axis samples as the sample and min kernels.

    The previous capsule's closest surface point bounds the distance from this centre, so its
    search starts that tight; without one it searches the bounding sphere first, and again to
    ``centre_reach`` (for the culled capsule's bound) only when that finds nothing.
    """
    block, lane = wp.tid()
    n = centre.shape[0]
    hint = wp.vec3(0.0)
    have_hint = bool(False)  # noqa: UP018 - Warp needs a typed, mutable loop variable
    for step in range(run):
        i = (block * run + step) * stride + lane
        if i < n:
            p = centre[i]
            target = float(bound[i]) + _BOUND_EPS
            if have_hint:  # a surface point: the union's value lies below this
                target = wp.min(centre_reach, wp.length(p - hint) + 2.0 * _BOUND_EPS)
            closest, face_normal, sign, lower = _closest_on_meshes(
                mesh_ids, slab_dirs, slab_lo, slab_hi, p, centre_reach, target, accuracy)
            c, normal = _union_sdf(closest, face_normal, sign, p, centre_reach)
            if c >= target:
                closest, face_normal, sign, lower = _closest_on_meshes(
                    mesh_ids, slab_dirs, slab_lo, slab_hi, p, centre_reach, centre_reach,
                    accuracy)
                c, normal = _union_sdf(closest, face_normal, sign, p, centre_reach)
            have_hint = sign != 0.0
            hint = closest
            centre_sdf[i] = c
            clearance[i] = c
            if wp.float64(c) <= bound[i]:
                clearance[i] = _capsule_samples_min(
                    mesh_ids, slab_dirs, slab_lo, slab_hi, a[i], b[i], radius[i], c, samples,
                    max_dist, accuracy)


@wp.kernel(enable_backward=False)
def _point_set_clearance_kernel(
    mesh_ids: wp.array(dtype=wp.uint64),
    slab_dirs: wp.array2d(dtype=wp.vec3),
    slab_lo: wp.array2d(dtype=float),
    slab_hi: wp.array2d(dtype=float),
    points: wp.array2d(dtype=wp.vec3),
    centre: wp.array(dtype=wp.vec3),
    bound: wp.array(dtype=wp.float64),
    max_dist: float,
    accuracy: float,
    centre_sdf: wp.array(dtype=float),
    clearance: wp.array(dtype=float),
):
    """One thread per point set (a box's surface samples): the culling query at its centre,
    then, if its bounding sphere holds surface, the lowest SDF over its points, each searched
    only as far as could beat the best so far and skipped when the centre's value rules it out.
    """
    i = wp.tid()
    cv = _mesh_sdf_below(mesh_ids, slab_dirs, slab_lo, slab_hi, centre[i], max_dist, max_dist,
                         accuracy)
    c = cv[0]
    centre_sdf[i] = c
    clearance[i] = c
    if wp.float64(c) > bound[i]:
        return
    best = float(_FAR)
    for k in range(points.shape[1]):
        p = points[i, k]
        target = best + _BOUND_EPS
        if c - wp.length(p - centre[i]) - _BOUND_EPS < target:
            v = _mesh_sdf_below(mesh_ids, slab_dirs, slab_lo, slab_hi, p, max_dist, target,
                                accuracy)
            if v[0] < best:
                best = v[0]
    clearance[i] = best


@wp.kernel
def _segment_kernel(
    p0: wp.array(dtype=wp.vec3),
    p1: wp.array(dtype=wp.vec3),
    q0: wp.array(dtype=wp.vec3),
    q1: wp.array(dtype=wp.vec3),
    distance: wp.array(dtype=float),
    s: wp.array(dtype=float),
    t: wp.array(dtype=float),
):
    i = wp.tid()
    r = _segment_distance(p0[i], p1[i], q0[i], q1[i])
    distance[i] = r[0]
    s[i] = r[1]
    t[i] = r[2]


@wp.kernel
def _segment_pairs_kernel(
    a0: wp.array(dtype=wp.vec3),
    a1: wp.array(dtype=wp.vec3),
    b0: wp.array(dtype=wp.vec3),
    b1: wp.array(dtype=wp.vec3),
    distance: wp.array2d(dtype=float),
    s: wp.array2d(dtype=float),
    t: wp.array2d(dtype=float),
):
    i, j = wp.tid()
    r = _segment_distance(a0[i], a1[i], b0[j], b1[j])
    distance[i, j] = r[0]
    s[i, j] = r[1]
    t[i, j] = r[2]


# --------------------------------------------------------------------------------------------
# Helpers
# --------------------------------------------------------------------------------------------


def _as_points(x: Any, name: str) -> np.ndarray:
    arr = np.ascontiguousarray(x, dtype=np.float32)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"{name} must have shape (N, 3), got {arr.shape}")
    return arr


def _vec3(x: Any, name: str, device: wp.Device) -> wp.array:
    return wp.array(_as_points(x, name), dtype=wp.vec3, device=device)


def _on_device(device: str | None, **points: Any) -> list[wp.array]:
    """Each named (N, 3) input as a vec3 array on `device` (default: the project's), in order."""
    init_warp()
    dev = wp.get_device(device or default_device())
    return [_vec3(x, name, dev) for name, x in points.items()]


def _needs_grad(*arrays: wp.array) -> bool:
    return any(a.requires_grad for a in arrays)


def _check_same_length(*arrays: wp.array) -> int:
    n = arrays[0].shape[0]
    if any(a.shape[0] != n for a in arrays):
        raise ValueError(f"inputs must have equal length, got {[a.shape[0] for a in arrays]}")
    return n


def _to_numpy(result: tuple) -> Any:
    return type(result)(*(f.numpy() for f in result))


def _bounding_slabs(vertices: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Unit directions (the world axes and the vertices' principal axes, (6, 3) float32) and
    each direction's vertex extent lo, hi (6,): slabs that hold the whole mesh."""
    v = np.asarray(vertices, dtype=np.float64)
    axes = np.linalg.svd(v - v.mean(axis=0), full_matrices=False)[2] if len(v) > 1 else np.eye(3)
    dirs = np.concatenate([np.eye(3), axes]).astype(np.float32)
    proj = v @ dirs.astype(np.float64).T
    return dirs, proj.min(axis=0).astype(np.float32), proj.max(axis=0).astype(np.float32)


def run_in_chunks(fn: Callable[[int, int], None], n: int, threads: int, granule: int = 1
                  ) -> None:
    """Call ``fn(lo, hi)`` on contiguous parts of ``range(n)`` that start at multiples of
    ``granule``, from ``threads`` threads."""
    units = -(-n // granule)
    parts = max(1, min(int(threads), units))
    edges = [min(n, granule * int(e)) for e in np.linspace(0, units, parts + 1).round()]
    if parts == 1:
        fn(0, n)
        return
    with ThreadPoolExecutor(parts) as pool:
        for f in [pool.submit(fn, lo, hi) for lo, hi in zip(edges[:-1], edges[1:], strict=True)]:
            f.result()


# --------------------------------------------------------------------------------------------
# Mesh SDF
# --------------------------------------------------------------------------------------------


class MeshSDF:
    """Signed distance to the union of one or more closed triangle meshes.

    The sign comes from the generalised winding number (``winding_accuracy`` > 0), robust even
    for slightly imperfect meshes, or, with ``winding_accuracy=None``, from angle-weighted face
    normals: exact for watertight meshes (concave C-bouts included) and several times cheaper
    near the surface. Queries farther than ``max_dist`` from
    every mesh report ``sdf = max_dist`` (outside), ``closest = point`` and a zero normal; keep
    ``max_dist`` above the meshes' half thickness so inside points are never truncated.
    """

    def __init__(
        self,
        parts: Iterable[tuple[np.ndarray, np.ndarray]],
        *,
        max_dist: float = 10.0,
        winding_accuracy: float | None = 2.0,
        device: str | None = None,
    ) -> None:
        init_warp()
        self.device = wp.get_device(device or default_device())
        self.max_dist = float(max_dist)
        # A non-positive accuracy tells the kernels to sign by normals.
        self.winding_accuracy = -1.0 if winding_accuracy is None else float(winding_accuracy)
        self._meshes: list[wp.Mesh] = []
        parts_list = [(_as_points(vertices, "vertices"), faces) for vertices, faces in parts]
        for v, faces in parts_list:
            f = np.ascontiguousarray(faces, dtype=np.int32)
            if f.ndim != 2 or f.shape[1] != 3 or f.size == 0:
                raise ValueError(f"faces must have shape (F, 3), got {f.shape}")
            if f.min() < 0 or f.max() >= len(v):
                raise ValueError("face indices out of range")
            self._meshes.append(
                wp.Mesh(
                    points=wp.array(v, dtype=wp.vec3, device=self.device),
                    indices=wp.array(f.reshape(-1), dtype=wp.int32, device=self.device),
                    support_winding_number=True,
                )
            )
        if not self._meshes:
            raise ValueError("MeshSDF needs at least one mesh")
        self._ids = wp.array([m.id for m in self._meshes], dtype=wp.uint64, device=self.device)
        dirs, lo, hi = zip(*(_bounding_slabs(v) for v, _ in parts_list), strict=True)
        self._mesh_args = (
            self._ids,
            wp.array(np.stack(dirs), dtype=wp.vec3, device=self.device),
            wp.array(np.stack(lo), dtype=float, device=self.device),
            wp.array(np.stack(hi), dtype=float, device=self.device),
        )

    @classmethod
    def from_trimesh(cls, *meshes: Any, **kwargs: Any) -> MeshSDF:
        """Build from ``trimesh.Trimesh`` objects (their ``vertices``/``faces``)."""
        return cls([(m.vertices, m.faces) for m in meshes], **kwargs)

    @property
    def num_meshes(self) -> int:
        return len(self._meshes)

    def signed_distance_wp(self, points: wp.array, max_dist: float | None = None) -> SDFResult:
        """Warp-array query (recordable on a ``wp.Tape``); ``points`` is a (N,) vec3 array.
        ``max_dist`` overrides the instance's query radius for this call."""
        n = points.shape[0]
        grad = _needs_grad(points)
        out = SDFResult(
            wp.empty(n, dtype=float, device=self.device, requires_grad=grad),
            wp.empty(n, dtype=wp.vec3, device=self.device, requires_grad=grad),
            wp.empty(n, dtype=wp.vec3, device=self.device, requires_grad=grad),
        )
        wp.launch(
            _sdf_kernel,
            dim=n,
            inputs=[*self._mesh_args, points,
                    self.max_dist if max_dist is None else float(max_dist), self.winding_accuracy],
            outputs=list(out),
            device=self.device,
        )
        return out

    def signed_distance(self, points: np.ndarray, max_dist: float | None = None) -> SDFResult:
        """Signed distance of (N, 3) points: returns sdf (N,), closest (N, 3), normal (N, 3)."""
        return _to_numpy(self.signed_distance_wp(_vec3(points, "points", self.device), max_dist))

    def capsule_signed_distance_wp(
        self, a: wp.array, b: wp.array, radius: wp.array, samples: int = 8
    ) -> CapsuleResult:
        """Warp-array capsule query; one launch over N x samples axis points, then a min-reduce."""
        if samples < 1:
            raise ValueError("samples must be >= 1")
        n = _check_same_length(a, b, radius)
        grad = _needs_grad(a, b, radius)

        def empty(shape: Any, dtype: Any) -> wp.array:
            return wp.empty(shape, dtype=dtype, device=self.device, requires_grad=grad)

        value = empty((n, samples), float)
        closest = empty((n, samples), wp.vec3)
        normal = empty((n, samples), wp.vec3)
        wp.launch(
            _capsule_sample_kernel,
            dim=(n, samples),
            inputs=[*self._mesh_args, a, b, radius, samples, self.max_dist, self.winding_accuracy],
            outputs=[value, closest, normal],
            device=self.device,
        )
        out = CapsuleResult(empty(n, float), empty(n, float), empty(n, wp.vec3), empty(n, wp.vec3))
        wp.launch(
            _capsule_min_kernel,
            dim=n,
            inputs=[value, closest, normal, samples],
            outputs=list(out),
            device=self.device,
        )
        return out

    def capsule_signed_distance(
        self, a: np.ndarray, b: np.ndarray, radius: np.ndarray | float, samples: int = 8
    ) -> CapsuleResult:
        """Capsules with axis a->b (N, 3) and radius (N,) or scalar, sampled at ``samples``
        evenly spaced axis points (endpoints included)."""
        a_wp = _vec3(a, "a", self.device)
        r = np.broadcast_to(np.asarray(radius, dtype=np.float32), (a_wp.shape[0],))
        r_wp = wp.array(np.ascontiguousarray(r), dtype=float, device=self.device)
        return _to_numpy(
            self.capsule_signed_distance_wp(a_wp, _vec3(b, "b", self.device), r_wp, samples)
        )

    def capsule_clearance(
        self, a: np.ndarray, b: np.ndarray, radius: np.ndarray | float, samples: int = 8,
        threads: int = 1, per_frame: int = 1,
    ) -> np.ndarray:
        """(N,) capsule clearance like ``capsule_signed_distance(...).distance``, faster for
        batches where most capsules are far from the mesh (a whole performance).

        One query at each capsule's centre first: a capsule whose bounding sphere (half length
        + radius) holds no surface and whose centre is outside cannot touch the mesh, and its
        reported clearance is the lower bound ``sdf(centre) − bound``; only the rest are sampled.
        Exact wherever the capsule touches or penetrates; elsewhere a positive lower bound. Not
        differentiable (use ``capsule_signed_distance_wp`` on a tape). On the CPU, ``threads``
        launches run side by side on parts of the batch (Warp releases the GIL in a launch).
        Capsules ``per_frame`` apart (the same body part in consecutive frames of a (T, K)
        batch flattened) start their searches from each other's results, which changes only
        the speed.
        """
        if samples < 1:
            raise ValueError("samples must be >= 1")
        a = _as_points(a, "a").astype(np.float64)
        b = _as_points(b, "b").astype(np.float64)
        r = np.broadcast_to(np.asarray(radius, dtype=np.float64), (len(a),))
        bound = 0.5 * np.linalg.norm(b - a, axis=1) + r
        # The centre query reaches as far as the largest bounding sphere, so long and thick
        # capsules can be culled too (their samples would each search that far).
        reach = max(self.max_dist, float(bound.max(initial=0.0)))
        centre = 0.5 * (a + b)
        if samples > _MAX_CLEARANCE_SAMPLES:
            c = np.asarray(self.signed_distance(centre, reach).sdf, dtype=np.float64)
            out = c - bound
            near = np.flatnonzero(c <= bound)
            if near.size:
                res = self.capsule_signed_distance(a[near], b[near], r[near], samples)
                out[near] = np.asarray(res.distance, dtype=np.float64)
            return out
        dev = self.device

        def inputs(lo: int, hi: int) -> list:
            return [_vec3(a[lo:hi], "a", dev), _vec3(b[lo:hi], "b", dev),
                    wp.array(r[lo:hi].astype(np.float32), dtype=float, device=dev),
                    _vec3(centre[lo:hi], "centre", dev),
                    wp.array(bound[lo:hi], dtype=wp.float64, device=dev),
                    stride, _HINT_RUN, samples, self.max_dist, reach, self.winding_accuracy]

        stride = max(1, int(per_frame))
        return self._culled_launch(
            _capsule_clearance_kernel, inputs, bound, threads, granule=stride * _HINT_RUN,
            dim=lambda m: (-(-m // (stride * _HINT_RUN)), min(stride, m)))

    def point_set_clearance(self, points: np.ndarray, threads: int = 1) -> np.ndarray:
        """(N,) lowest signed distance over each of N point sets (N, P, 3), e.g. samples on a
        box: like ``signed_distance(points).sdf.min(axis=1)`` where that lies below the bounding
        sphere of the set, elsewhere the positive lower bound ``sdf(centre) − bound``."""
        pts = np.asarray(points)
        if pts.ndim != 3 or pts.shape[2] != 3 or pts.shape[1] < 1:
            raise ValueError(f"points must have shape (N, P, 3), got {pts.shape}")
        centre = pts.mean(axis=1)
        bound = np.linalg.norm(pts - centre[:, None], axis=-1).max(axis=1).astype(np.float64)
        dev = self.device

        def inputs(lo: int, hi: int) -> list:
            return [wp.array(np.ascontiguousarray(pts[lo:hi], dtype=np.float32), dtype=wp.vec3,
                             device=dev),
                    _vec3(centre[lo:hi], "centre", dev),
                    wp.array(bound[lo:hi], dtype=wp.float64, device=dev), self.max_dist,
                    self.winding_accuracy]

        return self._culled_launch(_point_set_clearance_kernel, inputs, bound, threads)

    @property
    def torch_device(self) -> torch.device:
        """The torch device that shares this SDF's memory."""
        return torch.device(wp.device_to_torch(self.device))

    def capsule_clearance_torch(self, a: torch.Tensor, b: torch.Tensor, radius: torch.Tensor,
                                samples: int = 8, per_frame: int = 1) -> torch.Tensor:
        """`capsule_clearance` of (N, 3) ends and (N,) radii held by torch: bounds, centres
        and the float32 inputs are made where the tensors live, so a batch on this SDF's CUDA
        device never crosses to the host; (N,) float64 on that device."""
        if samples < 1:
            raise ValueError("samples must be >= 1")
        dev = self.torch_device
        # Ends rounded to float32 first, as the numpy path's: the culling test compares the
        # centre's distance with the bound, and a bound off by rounding can flip it.
        a = a.to(dev, torch.float32).double()
        b = b.to(dev, torch.float32).double()
        r = torch.as_tensor(radius, dtype=torch.float64, device=dev).expand(len(a)).contiguous()
        n = len(a)
        if n == 0:
            return torch.zeros(0, dtype=torch.float64, device=dev)
        if samples > _MAX_CLEARANCE_SAMPLES:
            out = self.capsule_clearance(a.cpu().numpy(), b.cpu().numpy(), r.cpu().numpy(),
                                         samples)
            return torch.as_tensor(out, device=dev)
        bound = (0.5 * (b - a).norm(dim=1) + r).contiguous()
        reach = max(self.max_dist, float(bound.max()))  # as in capsule_clearance
        stride = max(1, int(per_frame))
        # Held here until the results are read: the warp views do not own this memory.
        a32, b32, r32 = a.float().contiguous(), b.float().contiguous(), r.float().contiguous()
        c32 = (0.5 * (a + b)).float().contiguous()
        with _torch_stream(a, self.device):
            inputs = [wp.from_torch(a32, dtype=wp.vec3), wp.from_torch(b32, dtype=wp.vec3),
                      wp.from_torch(r32), wp.from_torch(c32, dtype=wp.vec3),
                      wp.from_torch(bound, dtype=wp.float64), stride, _HINT_RUN, samples,
                      self.max_dist, reach, self.winding_accuracy]
            c_wp = wp.empty(n, dtype=float, device=self.device)
            out_wp = wp.empty(n, dtype=float, device=self.device)
            wp.launch(_capsule_clearance_kernel,
                      dim=(-(-n // (stride * _HINT_RUN)), min(stride, n)),
                      inputs=[*self._mesh_args, *inputs], outputs=[c_wp, out_wp],
                      device=self.device)
            c = wp.to_torch(c_wp).double()
            out = torch.where(c <= bound, wp.to_torch(out_wp).double(), c - bound)
        return out

    def point_set_clearance_torch(self, points: torch.Tensor) -> np.ndarray:
        """`point_set_clearance` of (N, P, 3) points held by torch: the centres, bounds and
        float32 points are made where the tensor lives and reach warp without a host copy
        when that is this SDF's device (float64 in, as the numpy path takes them)."""
        if points.dim() != 3 or points.shape[2] != 3 or points.shape[1] < 1:
            raise ValueError(f"points must have shape (N, P, 3), got {tuple(points.shape)}")
        pts = points.to(self.torch_device, torch.float64)
        centre = pts.mean(dim=1)
        bound = (pts - centre[:, None]).norm(dim=-1).amax(dim=1).contiguous()
        n = pts.shape[0]
        # Held here until the results are read: the warp views do not own this memory.
        p32, c32 = pts.float().contiguous(), centre.float().contiguous()
        with _torch_stream(pts, self.device):
            args = [wp.from_torch(p32, dtype=wp.vec3), wp.from_torch(c32, dtype=wp.vec3),
                    wp.from_torch(bound, dtype=wp.float64), self.max_dist,
                    self.winding_accuracy]
            c_wp = wp.empty(n, dtype=float, device=self.device)
            out_wp = wp.empty(n, dtype=float, device=self.device)
            wp.launch(_point_set_clearance_kernel, dim=n, inputs=[*self._mesh_args, *args],
                      outputs=[c_wp, out_wp], device=self.device)
            c = c_wp.numpy().astype(np.float64)
            clearance = out_wp.numpy().astype(np.float64)
        b = bound.cpu().numpy()
        return np.where(c <= b, clearance, c - b)

    def _culled_launch(self, kernel: Any, inputs: Callable[[int, int], list], bound: np.ndarray,
                       threads: int, granule: int = 1,
                       dim: Callable[[int], Any] = lambda m: m) -> np.ndarray:
        """Run a culling clearance kernel (outputs: centre SDF, clearance of the sampled) over
        ``len(bound)`` items in chunks (launch shape ``dim(items)``, chunks starting at multiples
        of ``granule``); culled items get the lower bound ``sdf(centre) − bound``."""
        n = len(bound)
        centre_sdf = np.empty(n, dtype=np.float32)
        clearance = np.empty(n, dtype=np.float32)

        def run(lo: int, hi: int) -> None:
            c_wp = wp.empty(hi - lo, dtype=float, device=self.device)
            out_wp = wp.empty(hi - lo, dtype=float, device=self.device)
            wp.launch(kernel, dim=dim(hi - lo), inputs=[*self._mesh_args, *inputs(lo, hi)],
                      outputs=[c_wp, out_wp], device=self.device)
            centre_sdf[lo:hi] = c_wp.numpy()
            clearance[lo:hi] = out_wp.numpy()

        run_in_chunks(run, n, threads if self.device.is_cpu else 1, granule)
        c = centre_sdf.astype(np.float64)
        return np.where(c <= bound, clearance.astype(np.float64), c - bound)


# --------------------------------------------------------------------------------------------
# Segment distances
# --------------------------------------------------------------------------------------------


def _launch_segments(kernel, shape: int | tuple[int, int], *ends: wp.array) -> SegmentResult:
    """Distance, s and t of a segment kernel over `shape`, with gradients if any input has one."""
    grad = _needs_grad(*ends)
    device = ends[0].device
    out = SegmentResult(
        *(wp.empty(shape, dtype=float, device=device, requires_grad=grad) for _ in range(3))
    )
    wp.launch(kernel, dim=shape, inputs=list(ends), outputs=list(out), device=device)
    return out


def segment_distance_wp(p0: wp.array, p1: wp.array, q0: wp.array, q1: wp.array) -> SegmentResult:
    """Row-wise segment distance on warp vec3 arrays (recordable on a ``wp.Tape``)."""
    init_warp()
    return _launch_segments(_segment_kernel, _check_same_length(p0, p1, q0, q1), p0, p1, q0, q1)


def segment_distance(
    p0: np.ndarray, p1: np.ndarray, q0: np.ndarray, q1: np.ndarray, device: str | None = None
) -> SegmentResult:
    """Closest distance between segments p0->p1 and q0->q1, row by row, all (N, 3)."""
    return _to_numpy(segment_distance_wp(*_on_device(device, p0=p0, p1=p1, q0=q0, q1=q1)))


def segment_distance_pairs_wp(
    a0: wp.array, a1: wp.array, b0: wp.array, b1: wp.array
) -> SegmentResult:
    """All-pairs segment distance on warp arrays; results are (N, M)."""
    init_warp()
    shape = (_check_same_length(a0, a1), _check_same_length(b0, b1))
    return _launch_segments(_segment_pairs_kernel, shape, a0, a1, b0, b1)


def segment_distance_pairs(
    a0: np.ndarray, a1: np.ndarray, b0: np.ndarray, b1: np.ndarray, device: str | None = None
) -> SegmentResult:
    """Distance of every segment a0[i]->a1[i] (N) to every segment b0[j]->b1[j] (M): (N, M)."""
    return _to_numpy(segment_distance_pairs_wp(*_on_device(device, a0=a0, a1=a1, b0=b0, b1=b1)))


# --------------------------------------------------------------------------------------------
# Torch autograd wrappers
# --------------------------------------------------------------------------------------------


def _torch_to_warp(
    t: torch.Tensor, device: wp.Device, dtype: Any, requires_grad: bool = False
) -> wp.array:
    """Zero-copy view when the tensor already lives on ``device`` as float32, else a copy."""
    t32 = t.detach().to(torch.float32).contiguous()
    if wp.device_from_torch(t32.device) == device:
        grad = torch.zeros_like(t32) if requires_grad else None
        return wp.from_torch(t32, dtype=dtype, requires_grad=requires_grad, grad=grad)
    return wp.array(t32.cpu().numpy(), dtype=dtype, device=device, requires_grad=requires_grad)


def _warp_to_torch(a: wp.array, like: tuple[torch.device, torch.dtype]) -> torch.Tensor:
    """Copy out, so later reuse of warp buffers can never alias what torch holds."""
    device, dtype = like
    if wp.device_from_torch(device) == a.device:
        t = wp.to_torch(a, requires_grad=False)
    else:
        t = torch.from_numpy(a.numpy())
    return t.to(device=device, dtype=dtype, copy=True)


def _torch_stream(t: torch.Tensor, device: wp.Device) -> contextlib.AbstractContextManager:
    """Run warp on torch's current stream when sharing CUDA memory, so the two stay ordered."""
    if t.is_cuda and device.is_cuda:
        return wp.ScopedStream(wp.stream_from_torch(t.device))
    return contextlib.nullcontext()


class _TapeFunction(torch.autograd.Function):
    """Runs a warp query under a ``wp.Tape`` and replays it backwards for torch."""

    @staticmethod
    def forward(ctx: Any, query: Any, device: Any, *tensors: torch.Tensor) -> torch.Tensor:
        grad = any(ctx.needs_input_grad[2:])
        like = [(t.device, t.dtype) for t in tensors]
        with _torch_stream(tensors[0], device):
            inputs = [_torch_to_warp(t, device, wp.vec3, requires_grad=grad) for t in tensors]
            if not grad:
                return _warp_to_torch(query(*inputs), like[0])
            tape = wp.Tape()
            with tape:
                out = query(*inputs)
            ctx.tape, ctx.inputs, ctx.out, ctx.like = tape, inputs, out, like
            return _warp_to_torch(out, like[0])

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx: Any, grad_out: torch.Tensor) -> tuple[torch.Tensor | None, ...]:
        with _torch_stream(grad_out, ctx.out.device):
            grad_wp = _torch_to_warp(grad_out, ctx.out.device, wp.float32)
            ctx.tape.backward(grads={ctx.out: grad_wp})
            grads = [_warp_to_torch(x.grad, lk) for x, lk in zip(ctx.inputs, ctx.like, strict=True)]
        ctx.tape = ctx.inputs = ctx.out = None
        return (None, None, *grads)


def sdf_torch(mesh_sdf: MeshSDF, points: torch.Tensor) -> torch.Tensor:
    """Differentiable signed distance of (..., 3) points; returns (...,) in the input dtype."""
    flat = points.reshape(-1, 3)

    def query(p: wp.array) -> wp.array:
        return mesh_sdf.signed_distance_wp(p).sdf

    return _TapeFunction.apply(query, mesh_sdf.device, flat).reshape(points.shape[:-1])


def segment_distance_torch(
    p0: torch.Tensor, p1: torch.Tensor, q0: torch.Tensor, q1: torch.Tensor
) -> torch.Tensor:
    """Differentiable segment-segment distance of broadcastable (..., 3) endpoints.

    Broadcasting gives all pairs too, e.g. fingers (F, 1, 3) against strings (1, S, 3) -> (F, S).
    """
    init_warp()
    p0, p1, q0, q1 = torch.broadcast_tensors(p0, p1, q0, q1)
    shape = p0.shape[:-1]
    flat = [x.reshape(-1, 3) for x in (p0, p1, q0, q1)]

    def query(*arrays: wp.array) -> wp.array:
        return segment_distance_wp(*arrays).distance

    # CUDA tensors are used in place; CPU tensors still go to the GPU when there is one.
    device = wp.device_from_torch(p0.device) if p0.is_cuda else wp.get_device(default_device())
    return _TapeFunction.apply(query, device, *flat).reshape(shape)
