"""Warp distance kernels against independent float64 numpy / trimesh references."""

from __future__ import annotations

import numpy as np
import pytest
import torch
import trimesh
import warp as wp
from shapely.geometry import Polygon

from elgar_phys.scene.kernels import (
    MeshSDF,
    sdf_torch,
    segment_distance,
    segment_distance_pairs,
    segment_distance_torch,
)

TOL = 1e-5  # metres


# ------------------------------------------------------------------------------------------
# References
# ------------------------------------------------------------------------------------------


def _bouts_mesh() -> trimesh.Trimesh:
    """Extruded outline with two deep side notches, like a cello's C-bouts (0.42 x 0.72 x 0.12)."""
    outline = Polygon(
        [
            (-0.2, -0.35), (0.2, -0.35), (0.2, -0.08), (0.08, -0.05), (0.08, 0.05), (0.2, 0.08),
            (0.2, 0.35), (-0.2, 0.35), (-0.2, 0.08), (-0.08, 0.05), (-0.08, -0.05), (-0.2, -0.08),
        ]
    )
    rounded = outline.buffer(0.02, quad_segs=4).buffer(-0.01, quad_segs=4)
    mesh = trimesh.creation.extrude_polygon(rounded, 0.12)
    assert mesh.is_watertight and mesh.is_winding_consistent and mesh.volume > 0
    return mesh


def _winding_number(mesh: trimesh.Trimesh, points: np.ndarray) -> np.ndarray:
    """Exact generalised winding number (Van Oosterom-Strackee solid angles), float64."""
    tri = mesh.triangles[None, :, :, :] - points[:, None, None, :]  # (P, F, 3, 3)
    a, b, c = tri[..., 0, :], tri[..., 1, :], tri[..., 2, :]
    la, lb, lc = (np.linalg.norm(x, axis=-1) for x in (a, b, c))
    det = np.einsum("pfi,pfi->pf", a, np.cross(b, c))
    dot = lambda x, y: np.einsum("pfi,pfi->pf", x, y)  # noqa: E731
    den = la * lb * lc + dot(a, b) * lc + dot(a, c) * lb + dot(b, c) * la
    return (2.0 * np.arctan2(det, den)).sum(axis=1) / (4.0 * np.pi)


def _reference_sdf(mesh: trimesh.Trimesh, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Brute force over every triangle for the distance, winding number for the sign."""
    p = np.asarray(points, dtype=np.float64)
    nf = len(mesh.faces)
    tris = np.tile(mesh.triangles, (len(p), 1, 1))
    cp = trimesh.triangles.closest_point(tris, np.repeat(p, nf, axis=0)).reshape(len(p), nf, 3)
    dist = np.linalg.norm(cp - p[:, None, :], axis=-1)
    j = dist.argmin(axis=1)
    rows = np.arange(len(p))
    sign = np.where(_winding_number(mesh, p) > 0.5, -1.0, 1.0)
    return sign * dist[rows, j], cp[rows, j]


def _point_segment(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    d = b - a
    dd = np.einsum("...i,...i->...", d, d)
    t = np.einsum("...i,...i->...", p - a, d) / np.where(dd > 0, dd, 1.0)
    t = np.clip(np.where(dd > 0, t, 0.0), 0.0, 1.0)
    return np.linalg.norm(p - (a + t[..., None] * d), axis=-1), t


def _reference_segments(p0, p1, q0, q1, iters: int = 200):
    """Golden-section over s of the exact point-segment distance (convex in s), float64."""
    p0, p1, q0, q1 = (np.asarray(x, dtype=np.float64) for x in (p0, p1, q0, q1))

    def f(s: np.ndarray) -> np.ndarray:
        return _point_segment(p0 + s[..., None] * (p1 - p0), q0, q1)[0]

    lo, hi = np.zeros(p0.shape[:-1]), np.ones(p0.shape[:-1])
    g = (np.sqrt(5.0) - 1.0) / 2.0
    for _ in range(iters):
        m1, m2 = hi - g * (hi - lo), lo + g * (hi - lo)
        left = f(m1) <= f(m2)
        hi, lo = np.where(left, m2, hi), np.where(left, lo, m1)
    s = 0.5 * (lo + hi)
    return np.minimum(np.minimum(f(s), f(np.zeros_like(s))), f(np.ones_like(s)))


def _central_fd(fn, x: np.ndarray, h: float) -> np.ndarray:
    grad = np.zeros_like(x)
    for k in range(3):
        e = np.zeros(3)
        e[k] = h
        grad[:, k] = (fn(x + e) - fn(x - e)) / (2.0 * h)
    return grad


# ------------------------------------------------------------------------------------------
# Fixtures / cases
# ------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def mesh() -> trimesh.Trimesh:
    return _bouts_mesh()


@pytest.fixture(scope="module")
def sdf(mesh: trimesh.Trimesh) -> MeshSDF:
    return MeshSDF.from_trimesh(mesh)


def _box(rng, n, lo, hi) -> np.ndarray:
    return rng.uniform(lo, hi, size=(n, 3))


def _query_points(rng: np.random.Generator) -> dict[str, np.ndarray]:
    lo, hi = np.array([-0.26, -0.41, -0.05]), np.array([0.26, 0.41, 0.17])
    notch = np.concatenate(
        [_box(rng, 60, [0.10, -0.04, 0.01], [0.19, 0.04, 0.11]),
         _box(rng, 60, [-0.19, -0.04, 0.01], [-0.10, 0.04, 0.11])]
    )
    waist = _box(rng, 80, [-0.065, -0.045, 0.005], [0.065, 0.045, 0.115])  # solid between notches
    bouts = np.concatenate(
        [_box(rng, 40, [0.09, 0.10, 0.005], [0.19, 0.30, 0.115]),
         _box(rng, 40, [-0.19, -0.30, 0.005], [-0.09, -0.10, 0.115])]
    )  # solid just above/below the notches
    return {"box": _box(rng, 300, lo, hi), "notch": notch, "waist": waist, "bouts": bouts}


def _segment_cases(rng: np.random.Generator) -> tuple[np.ndarray, ...]:
    n = 200
    p0, p1, q0, q1 = (rng.normal(size=(n, 3)) * 0.3 for _ in range(4))
    d = rng.normal(size=3)
    off = np.array([0.0, 0.1, 0.0])
    special = [
        # parallel: offset overlapping, offset disjoint, collinear overlap, antiparallel
        (np.zeros(3), d, off, d + off),
        (np.zeros(3), d, 2 * d + off, 3 * d + off),
        (np.zeros(3), d, 0.5 * d, 1.5 * d),
        (np.zeros(3), d, d + off, -0.3 * d + off),
        # nearly parallel
        (np.zeros(3), np.array([1.0, 0, 0]), np.array([0.2, 0.05, 0]), np.array([1.2, 0.05, 1e-4])),
        # crossing (distance 0) and touching at an endpoint
        (-np.eye(3)[0], np.eye(3)[0], -np.eye(3)[1], np.eye(3)[1]),
        (np.zeros(3), np.array([1.0, 0, 0]), np.array([1.0, 0, 0]), np.array([1.0, 1.0, 0.5])),
        # degenerate: point vs segment, segment vs point, point vs point, coincident points
        (np.full(3, 0.3), np.full(3, 0.3), np.zeros(3), np.array([1.0, 0, 0])),
        (np.zeros(3), np.array([0, 1.0, 0]), np.array([0.4, 2.0, 0.1]), np.array([0.4, 2.0, 0.1])),
        (np.array([0.1, 0.2, 0.3]), np.array([0.1, 0.2, 0.3]), np.ones(3), np.ones(3)),
        (np.ones(3), np.ones(3), np.ones(3), np.ones(3)),
    ]
    extra = [np.array(col) for col in zip(*special, strict=True)]
    return tuple(np.concatenate([a, e]) for a, e in zip((p0, p1, q0, q1), extra, strict=True))


# ------------------------------------------------------------------------------------------
# Mesh SDF
# ------------------------------------------------------------------------------------------


def test_reference_agrees_with_trimesh(mesh: trimesh.Trimesh) -> None:
    pts = np.concatenate(list(_query_points(np.random.default_rng(1)).values()))[::4]
    ref, _ = _reference_sdf(mesh, pts)
    np.testing.assert_allclose(-trimesh.proximity.signed_distance(mesh, pts), ref, atol=1e-7)


def test_signed_distance_concave(mesh: trimesh.Trimesh, sdf: MeshSDF) -> None:
    groups = _query_points(np.random.default_rng(0))
    pts = np.concatenate(list(groups.values()))
    res = sdf.signed_distance(pts)
    ref, _ = _reference_sdf(mesh, pts)
    np.testing.assert_allclose(res.sdf, ref, atol=TOL)

    # Notch air is outside, the waist and bouts are solid: the sign must follow the concavity.
    ends = np.cumsum([len(g) for g in groups.values()])
    got = dict(zip(groups, np.split(res.sdf, ends[:-1]), strict=True))
    assert (got["notch"] > 0).all() and (got["waist"] < 0).all() and (got["bouts"] < 0).all()

    # Closest point is on the surface at the reported distance (ties may pick either point).
    closest = res.closest.astype(np.float64)
    np.testing.assert_allclose(np.linalg.norm(pts - closest, axis=1), np.abs(ref), atol=TOL)
    _, on_surface, _ = trimesh.proximity.closest_point(mesh, closest)
    np.testing.assert_allclose(on_surface, 0.0, atol=TOL)

    # Normal is the unit outward SDF gradient.
    away = np.abs(ref) > 1e-3
    expect = (pts - closest) * (np.sign(ref) / np.abs(ref))[:, None]
    np.testing.assert_allclose(res.normal[away], expect[away], atol=1e-4)


def test_union_and_max_dist(mesh: trimesh.Trimesh) -> None:
    other = mesh.copy().apply_translation([0.6, 0.0, 0.0])
    union = MeshSDF.from_trimesh(mesh, other, max_dist=0.5)
    pts = _box(np.random.default_rng(2), 200, [-0.3, -0.4, -0.1], [0.9, 0.4, 0.2])
    ref = np.minimum(_reference_sdf(mesh, pts)[0], _reference_sdf(other, pts)[0])
    np.testing.assert_allclose(union.signed_distance(pts).sdf, ref, atol=TOL)

    far = union.signed_distance(np.array([[5.0, 0.0, 0.0]]))
    assert far.sdf[0] == pytest.approx(0.5) and not far.normal.any()


def test_sdf_torch_gradient(mesh: trimesh.Trimesh, sdf: MeshSDF) -> None:
    rng = np.random.default_rng(3)
    surface, face = trimesh.sample.sample_surface(mesh, 80, seed=3)
    offset = rng.uniform(2e-4, 2e-3, size=80) * rng.choice([-1.0, 1.0], size=80)
    near = surface + offset[:, None] * mesh.face_normals[face]  # the contact regime
    pts = np.concatenate([_box(rng, 120, [-0.25, -0.4, -0.04], [0.25, 0.4, 0.16]), near])

    ref = _reference_sdf(mesh, pts)[0]
    fd = _central_fd(lambda x: _reference_sdf(mesh, x)[0], pts, 1e-6)
    fd2 = _central_fd(lambda x: _reference_sdf(mesh, x)[0], pts, 2e-6)
    # Away from medial axes the gradient is a unit vector and independent of the step.
    smooth = (np.abs(np.linalg.norm(fd, axis=1) - 1) < 1e-6) & (np.abs(fd - fd2).max(1) < 1e-6)
    smooth &= np.abs(ref) > 1e-4
    assert smooth[:120].sum() > 100 and smooth[120:].sum() > 60

    x = torch.tensor(pts[smooth], dtype=torch.float64, requires_grad=True)
    y = sdf_torch(sdf, x)
    assert y.dtype == torch.float64 and y.shape == (smooth.sum(),)
    (y * 2.0).sum().backward()
    np.testing.assert_allclose(y.detach().numpy(), ref[smooth], atol=TOL)
    np.testing.assert_allclose(x.grad.numpy(), 2.0 * fd[smooth], rtol=1e-3, atol=1e-3)


# ------------------------------------------------------------------------------------------
# Capsules
# ------------------------------------------------------------------------------------------


def test_capsule_against_dense_sampling(mesh: trimesh.Trimesh, sdf: MeshSDF) -> None:
    rng = np.random.default_rng(4)
    n, k = 60, 9
    a = _box(rng, n, [-0.25, -0.4, -0.05], [0.25, 0.4, 0.17])
    b = a + rng.normal(size=(n, 3)) * 0.1
    r = rng.uniform(0.005, 0.03, size=n)
    res = sdf.capsule_signed_distance(a, b, r, samples=k)

    t = np.linspace(0.0, 1.0, k)
    axis = a[:, None, :] + t[None, :, None] * (b - a)[:, None, :]
    values = _reference_sdf(mesh, axis.reshape(-1, 3))[0].reshape(n, k) - r[:, None]
    np.testing.assert_allclose(res.distance, values.min(axis=1), atol=TOL)

    # The reported parameter attains the minimum (ties allowed) and the closest point matches.
    at_t = a + res.t[:, None] * (b - a)
    ref_t, _ = _reference_sdf(mesh, at_t)
    np.testing.assert_allclose(ref_t - r, values.min(axis=1), atol=TOL)
    np.testing.assert_allclose(np.linalg.norm(at_t - res.closest, axis=1), np.abs(ref_t), atol=TOL)


def test_capsule_tape_gradient(mesh: trimesh.Trimesh, sdf: MeshSDF) -> None:
    rng = np.random.default_rng(5)
    n, k = 40, 5
    a = _box(rng, n, [-0.25, -0.4, -0.04], [0.25, 0.4, 0.16])
    b = a + rng.normal(size=(n, 3)) * 0.1
    r = np.full(n, 0.01)
    t = np.linspace(0.0, 1.0, k)

    def depth(a_: np.ndarray) -> np.ndarray:
        axis = a_[:, None, :] + t[None, :, None] * (b - a_)[:, None, :]
        return _reference_sdf(mesh, axis.reshape(-1, 3))[0].reshape(len(a_), k).min(1) - r

    fd, fd2 = _central_fd(depth, a, 1e-5), _central_fd(depth, a, 2e-5)
    smooth = np.abs(fd - fd2).max(1) < 1e-6

    dev = sdf.device
    a_wp = wp.array(a.astype(np.float32), dtype=wp.vec3, device=dev, requires_grad=True)
    b_wp = wp.array(b.astype(np.float32), dtype=wp.vec3, device=dev, requires_grad=True)
    r_wp = wp.array(r.astype(np.float32), dtype=float, device=dev, requires_grad=True)
    tape = wp.Tape()
    with tape:
        res = sdf.capsule_signed_distance_wp(a_wp, b_wp, r_wp, samples=k)
    tape.backward(grads={res.distance: wp.ones(n, dtype=float, device=dev)})
    np.testing.assert_allclose(a_wp.grad.numpy()[smooth], fd[smooth], rtol=1e-3, atol=1e-3)
    np.testing.assert_allclose(r_wp.grad.numpy(), -1.0)


# ------------------------------------------------------------------------------------------
# Segments
# ------------------------------------------------------------------------------------------


def test_segment_distance_cases() -> None:
    p0, p1, q0, q1 = _segment_cases(np.random.default_rng(6))
    res = segment_distance(p0, p1, q0, q1)
    ref = _reference_segments(p0, p1, q0, q1)
    np.testing.assert_allclose(res.distance, ref, atol=TOL)
    assert ((res.s >= 0) & (res.s <= 1) & (res.t >= 0) & (res.t <= 1)).all()
    s, t = res.s[:, None].astype(np.float64), res.t[:, None].astype(np.float64)
    gap = np.linalg.norm(p0 + s * (p1 - p0) - (q0 + t * (q1 - q0)), axis=1)
    np.testing.assert_allclose(gap, ref, atol=TOL)
    assert res.distance[-6] == pytest.approx(0.0, abs=1e-7)  # crossing


def test_segment_distance_pairs() -> None:
    rng = np.random.default_rng(7)
    fingers0, fingers1 = rng.normal(size=(2, 30, 3)) * 0.2
    strings0 = np.array([[x, 0.0, 0.0] for x in (-0.015, -0.005, 0.005, 0.015)])
    strings1 = strings0 + [0.0, 0.7, 0.05]
    res = segment_distance_pairs(fingers0, fingers1, strings0, strings1)
    assert res.distance.shape == (30, 4)
    ref = _reference_segments(
        fingers0[:, None], fingers1[:, None], strings0[None], strings1[None]
    )
    np.testing.assert_allclose(res.distance, ref, atol=TOL)

    torch_pairs = segment_distance_torch(
        *(torch.tensor(x) for x in (fingers0[:, None], fingers1[:, None], strings0, strings1))
    )
    assert torch_pairs.shape == (30, 4) and torch_pairs.dtype == torch.float64
    np.testing.assert_allclose(torch_pairs.numpy(), ref, atol=TOL)


def test_segment_torch_gradient() -> None:
    rng = np.random.default_rng(8)
    ends = [rng.normal(size=(80, 3)) * 0.3 for _ in range(4)]
    ref = _reference_segments(*ends)
    keep = ref > 0.02  # the distance is not differentiable where segments touch
    tensors = [torch.tensor(e[keep], requires_grad=True) for e in ends]
    segment_distance_torch(*tensors).sum().backward()
    for k, tensor in enumerate(tensors):

        def dist(x: np.ndarray, k: int = k) -> np.ndarray:
            args = [e[keep] for e in ends]
            args[k] = x
            return _reference_segments(*args)

        fd = _central_fd(dist, ends[k][keep], 1e-6)
        np.testing.assert_allclose(tensor.grad.numpy(), fd, rtol=1e-3, atol=1e-3)


def test_torch_float32_and_no_grad(sdf: MeshSDF) -> None:
    rng = np.random.default_rng(9)
    ends = [torch.tensor(rng.normal(size=(50, 3)) * 0.3) for _ in range(4)]
    ref = [e.clone().requires_grad_(True) for e in ends]
    segment_distance_torch(*ref).sum().backward()
    f32 = [e.float().requires_grad_(True) for e in ends]
    d32 = segment_distance_torch(*f32)
    assert d32.dtype == torch.float32
    d32.sum().backward()
    for a, b in zip(f32, ref, strict=True):
        assert a.grad.dtype == torch.float32
        np.testing.assert_allclose(a.grad.numpy(), b.grad.numpy(), atol=1e-5)

    pts = torch.tensor(rng.uniform(-0.3, 0.3, size=(4, 5, 3)))
    with torch.no_grad():
        quiet = sdf_torch(sdf, pts)
    assert quiet.shape == (4, 5) and not quiet.requires_grad
    np.testing.assert_allclose(quiet.numpy().ravel(), sdf.signed_distance(pts.reshape(-1, 3)).sdf)


# ------------------------------------------------------------------------------------------
# The check's fast paths: normal-signed SDF, bounded reach, culled capsules
# ------------------------------------------------------------------------------------------


def test_check_accuracy_setting_matches_brute_force() -> None:
    """The check's SDF settings (bounded reach, winding accuracy) on the concave test mesh and
    on near-surface points of every cello part."""
    from elgar_phys.geometry.cello_mesh import cello_meshes
    from elgar_phys.scene.queries import SDF_REACH_M, WINDING_ACCURACY

    rng = np.random.default_rng(7)
    bouts = _bouts_mesh()
    pts = np.concatenate(list(_query_points(rng).values()))
    fast = MeshSDF.from_trimesh(bouts, max_dist=SDF_REACH_M, winding_accuracy=WINDING_ACCURACY)
    ref, _ = _reference_sdf(bouts, pts)
    np.testing.assert_allclose(fast.signed_distance(pts).sdf, np.minimum(ref, SDF_REACH_M),
                               atol=TOL)
    for name, part in cello_meshes().items():
        near = part.sample(3000, seed=1) + rng.normal(0.0, 0.01, (3000, 3))
        exact = MeshSDF.from_trimesh(part).signed_distance(near).sdf
        quick = MeshSDF.from_trimesh(part, max_dist=SDF_REACH_M,
                                     winding_accuracy=WINDING_ACCURACY).signed_distance(near).sdf
        np.testing.assert_allclose(quick, np.minimum(exact, SDF_REACH_M), atol=TOL, err_msg=name)


def test_capsule_clearance_equals_full_sampling_where_it_matters(
    mesh: trimesh.Trimesh, sdf: MeshSDF
) -> None:
    rng = np.random.default_rng(8)
    n = 400
    a = _box(rng, n, [-0.4, -0.6, -0.2], [0.4, 0.6, 0.3])
    b = a + rng.normal(size=(n, 3)) * 0.05
    r = rng.uniform(0.005, 0.03, size=n)
    full = sdf.capsule_signed_distance(a, b, r, samples=9).distance
    culled = sdf.capsule_clearance(a, b, r, samples=9)
    # Exact where the capsule touches or penetrates; elsewhere a positive lower bound.
    touching = full <= 0.0
    assert touching.sum() > 30 and (~touching).sum() > 30
    np.testing.assert_allclose(culled[touching], full[touching], atol=TOL)
    assert (culled[~touching] > 0).all() and (culled[~touching] <= full[~touching] + TOL).all()


def test_cello_parts_are_thinner_than_the_sdf_reach() -> None:
    """Interior points must lie within the bounded query radius, or their sign is lost."""
    from elgar_phys.geometry.cello_mesh import cello_meshes
    from elgar_phys.scene.queries import SDF_REACH_M

    rng = np.random.default_rng(9)
    for name, part in cello_meshes().items():
        exact = MeshSDF.from_trimesh(part)  # unbounded reach, winding-number sign
        lo, hi = part.bounds
        d = exact.signed_distance(rng.uniform(lo, hi, size=(20000, 3))).sdf
        assert (d < 0).any(), name
        assert -d.min() < SDF_REACH_M, (name, -d.min())


def test_thick_capsule_far_from_the_mesh_is_clear(mesh: trimesh.Trimesh) -> None:
    """A capsule thicker than the SDF's reach must not read as penetrating when merely far."""
    near_sdf = MeshSDF.from_trimesh(mesh, max_dist=0.05)
    top = mesh.bounds[1][2]
    a = np.array([[0.0, 0.0, top + 0.13]])
    b = a + [0.1, 0.0, 0.0]
    clearance = near_sdf.capsule_signed_distance(a, b, 0.11, samples=5).distance
    assert clearance[0] > 0.0
    np.testing.assert_allclose(clearance, 0.02, atol=TOL)


def _check_sdf(mesh: trimesh.Trimesh) -> MeshSDF:
    from elgar_phys.scene.queries import SDF_REACH_M, WINDING_ACCURACY

    return MeshSDF.from_trimesh(mesh, max_dist=SDF_REACH_M, winding_accuracy=WINDING_ACCURACY)


def _centre_sdf(sdf: MeshSDF, centre: np.ndarray, reach: float) -> np.ndarray:
    """The culling query: SDF at a set's centre (a capsule or box is culled where it exceeds the
    bounding sphere's radius)."""
    return np.asarray(sdf.signed_distance(centre, reach).sdf, dtype=np.float64)


def test_thick_capsule_clearance_is_the_full_sampling(mesh: trimesh.Trimesh) -> None:
    """Torso- and leg-sized capsules in, beside and far from the concave mesh: the bounded and
    hinted searches and skipped samples give exactly the full 9-sample minimum, from any thread
    count."""
    sdf = _check_sdf(mesh)
    rng = np.random.default_rng(10)
    n = 600
    a = _box(rng, n, [-0.45, -0.6, -0.3], [0.45, 0.6, 0.45])
    b = a + rng.normal(size=(n, 3)) * rng.uniform(0.02, 0.2, size=(n, 1))
    a, b = (x.astype(np.float32).astype(np.float64) for x in (a, b))  # as the kernels see them
    r = rng.uniform(0.02, 0.12, size=n)
    got = sdf.capsule_clearance(a, b, r, samples=9)
    full = np.asarray(sdf.capsule_signed_distance(a, b, r, samples=9).distance, np.float64)
    bound = 0.5 * np.linalg.norm(b - a, axis=1) + r
    centre = _centre_sdf(sdf, 0.5 * (a + b), max(sdf.max_dist, bound.max()))
    near = centre <= bound
    inside = full < -r  # the axis itself runs inside the mesh somewhere
    assert near.sum() > 200 and (~near).sum() > 50 and inside.sum() > 20
    np.testing.assert_allclose(got[near], full[near], atol=1e-6, rtol=0)
    np.testing.assert_allclose(got[~near], (centre - bound)[~near], atol=1e-6, rtol=0)
    # Against the brute-force reference: equal where the capsule touches, else never above it.
    t = np.linspace(0.0, 1.0, 9)
    axis = a[:, None] + t[None, :, None] * (b - a)[:, None]
    ref = _reference_sdf(mesh, axis.reshape(-1, 3))[0].reshape(n, 9) - r[:, None]
    ref = ref.min(axis=1)
    touching = ref <= 0.0
    np.testing.assert_allclose(got[touching], ref[touching], atol=TOL)
    assert (got <= ref + TOL).all()
    # Other thread counts and search hints from other neighbours (7 apart, 600 = 85 * 7 + 5).
    np.testing.assert_array_equal(
        sdf.capsule_clearance(a, b, r, samples=9, threads=3, per_frame=7), got)
    # More samples than one thread keeps bounds for: the two-pass path, same answer.
    many = sdf.capsule_clearance(a, b, r, samples=20)
    full20 = sdf.capsule_signed_distance(a, b, r, samples=20).distance
    np.testing.assert_allclose(many[near], full20[near], atol=1e-6, rtol=0)


def test_point_set_clearance_is_the_lowest_point(mesh: trimesh.Trimesh) -> None:
    sdf = _check_sdf(mesh)
    rng = np.random.default_rng(11)
    n, k = 300, 26
    centres = _box(rng, n, [-0.35, -0.5, -0.15], [0.35, 0.5, 0.3])
    pts = centres[:, None] + rng.normal(size=(n, k, 3)) * 0.03
    got = sdf.point_set_clearance(pts, threads=2)
    lowest = np.asarray(sdf.signed_distance(pts.reshape(-1, 3)).sdf, np.float64)
    lowest = lowest.reshape(n, k).min(axis=1)
    centre = pts.mean(axis=1)
    bound = np.linalg.norm(pts - centre[:, None], axis=-1).max(axis=1)
    c = _centre_sdf(sdf, centre, sdf.max_dist)
    near = c <= bound
    assert near.sum() > 50 and (~near).sum() > 50 and (lowest[near] < 0).sum() > 10
    np.testing.assert_allclose(got[near], lowest[near], atol=1e-6, rtol=0)
    np.testing.assert_allclose(got[~near], (c - bound)[~near], atol=1e-6, rtol=0)
    np.testing.assert_array_equal(sdf.point_set_clearance(pts), got)


def test_point_clearance_is_exact_below_the_band(mesh: trimesh.Trimesh) -> None:
    """The refinement's dense palm points: exact wherever they are near the surface, a lower
    bound above the band elsewhere, with far tiles never measured point by point."""
    from elgar_phys.scene.queries import point_clearance

    sdf = _check_sdf(mesh)
    rng = np.random.default_rng(12)
    t, q, band = 30, 70, 0.01
    centres = _box(rng, t, [-0.35, -0.5, -0.15], [0.35, 0.5, 0.3])
    pts = centres[:, None] + rng.normal(size=(t, q, 3)) * 0.02
    got = point_clearance(sdf, pts, band, tile=16)
    exact = np.asarray(sdf.signed_distance(pts.reshape(-1, 3)).sdf, np.float64).reshape(t, q)
    near = exact < band
    assert got.shape == (t, q) and near.sum() > 100 and (~near).sum() > 100
    np.testing.assert_allclose(got[near], exact[near], atol=1e-6, rtol=0)
    assert np.all(got <= exact + 1e-6) and np.all(got[~near] >= band - 1e-6)
    np.testing.assert_array_equal(got < band, near)
    assert np.sum(np.abs(got - exact) > 1e-6) > 100  # far tiles kept their lower bound


def test_near_point_queries_are_the_exact_queries_below_the_band(mesh: trimesh.Trimesh) -> None:
    """The refinement's active palm points and their planes, from one query of the near tiles:
    the points an exhaustive query puts below the band, and that query's results at them."""
    from elgar_phys.scene.queries import near_point_queries

    sdf = _check_sdf(mesh)
    rng = np.random.default_rng(12)
    t, q, band = 30, 70, 0.01
    centres = _box(rng, t, [-0.35, -0.5, -0.15], [0.35, 0.5, 0.3])
    pts = centres[:, None] + rng.normal(size=(t, q, 3)) * 0.02
    flat, res = near_point_queries(sdf, pts, band, tile=16)
    exact = sdf.signed_distance(pts.reshape(-1, 3))
    want = np.flatnonzero(np.asarray(exact.sdf) < band)
    assert len(want) > 100
    np.testing.assert_array_equal(flat, want)
    for got, full in zip(res, exact, strict=True):
        np.testing.assert_array_equal(np.asarray(got), np.asarray(full)[want])
    far, none = near_point_queries(sdf, pts + 5.0, band, tile=16)  # metres away from the mesh
    assert far.size == 0 and none is None
