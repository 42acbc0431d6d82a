"""Watertight meshes of the cello's wooden and metal parts, built from `geometry.cello`."""

from __future__ import annotations

import numpy as np
import trimesh

from elgar_phys.geometry.cello import (
    KP_END_PIN,
    KP_SCROLL_TOP,
    KP_TAIL_GUT,
    N_STRINGS,
    CelloGeometry,
    default_cello,
)


def _loft(rings: np.ndarray, caps: tuple[np.ndarray, np.ndarray] | None = None
          ) -> trimesh.Trimesh:
    """Closed mesh through (S, M, 3) rings of points, each end closed by a fan.

    Fans start at `caps` (first, last) or at the end rings' centroids; the rings must be
    star-shaped about them. Normals are made to point outward.
    """
    S, M, _ = rings.shape
    verts = [rings.reshape(-1, 3)]
    idx = np.arange(S * M).reshape(S, M)
    nxt = np.roll(idx, -1, axis=1)
    a, b, c, d = idx[:-1], nxt[:-1], nxt[1:], idx[1:]
    faces = [np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)]
    ends = caps if caps is not None else (rings[0].mean(0), rings[-1].mean(0))
    for k, (ring, centre) in enumerate(zip((idx[0], idx[-1]), ends, strict=True)):
        ci = S * M + k
        verts.append(np.asarray(centre, dtype=np.float64)[None])
        fan = np.stack([np.full(M, ci), np.roll(ring, -1), ring], -1)
        faces.append(fan if k == 0 else fan[:, ::-1])
    mesh = trimesh.Trimesh(np.concatenate(verts), np.concatenate(faces), process=True)
    if mesh.volume < 0:
        mesh.invert()
    return mesh


def _body_mesh(geom: CelloGeometry, n_rings: int = 28, n_around: int = 160) -> trimesh.Trimesh:
    bf = geom.body_frame
    rho = np.linspace(0, 1, n_rings + 1)[1:]
    phi = np.linspace(0, 2 * np.pi, n_around, endpoint=False)
    a = rho[:, None] * np.cos(phi)[None]
    b = rho[:, None] * np.sin(phi)[None]
    x, v, zt, zb = geom.body_surface_local(a, b)
    top = bf.to_world(x, v, zt)
    back = bf.to_world(x, v, zb)
    rings = np.concatenate([top, back[::-1]])
    caps = (bf.to_world(0.0, bf.bridge_v, -geom.top_arch_height),
            bf.to_world(0.0, bf.bridge_v, geom.rib_height + geom.back_arch_height))
    return _loft(rings, caps)


def _fingerboard_sections(geom: CelloGeometry, n: int = 40, n_across: int = 25
                          ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Top surface of the fingerboard at stations from the nut to its end, in the string frame.

    Returns (u (n,), side (n, n_across), front (n, n_across)). The surface keeps the stated
    clearance under every string (quadratic camber plus a small per-string correction).
    """
    local_nut = geom.to_string_frame(geom.nut)
    local_bridge = geom.to_string_frame(geom.bridge)
    u_nut = local_nut[:, 2].mean()
    t = np.linspace(0.0, 1.0, n)
    u = u_nut - t * geom.fingerboard_length
    lam = (u[:, None] - local_bridge[:, 2]) / (local_nut[:, 2] - local_bridge[:, 2])
    on = local_bridge + lam[..., None] * (local_nut - local_bridge)  # (n, 4, 3)
    w_string = np.arange(N_STRINGS) / (N_STRINGS - 1)
    c_nut = geom.clearance_nut[0] + w_string * (geom.clearance_nut[1] - geom.clearance_nut[0])
    c_end = geom.clearance_end[0] + w_string * (geom.clearance_end[1] - geom.clearance_end[0])
    target = on[..., 1] + geom.string_radius + c_nut + t[:, None] * (c_end - c_nut)
    w0, w1 = geom.fingerboard_width_nut, geom.fingerboard_width_end
    width = w0 + t * (w1 - w0)
    centre = on[..., 0].mean(1)
    side = centre[:, None] + (np.linspace(-0.5, 0.5, n_across)[None] * width[:, None])
    front = np.empty_like(side)
    for i in range(n):
        sx = on[i, :, 0]
        coef = np.polyfit(sx, target[i], 2)
        resid = target[i] - np.polyval(coef, sx)
        front[i] = np.polyval(coef, side[i]) + np.interp(side[i], sx, resid)
    return u, side, front


def _fingerboard_mesh(geom: CelloGeometry) -> trimesh.Trimesh:
    u, side, front = _fingerboard_sections(geom)
    bottom = front[:, [0, -1]].max(1) + geom.fingerboard_edge_thickness
    rings = []
    for i in range(len(u)):
        top = np.stack([side[i], front[i], np.full_like(side[i], u[i])], -1)
        low = np.array([[side[i, -1], bottom[i], u[i]], [side[i, 0], bottom[i], u[i]]])
        rings.append(np.concatenate([top, low]))
    return _loft(geom.from_string_frame(np.array(rings)))


def _upper_edge(geom: CelloGeometry) -> tuple[float, float]:
    """(up, front) string-frame coordinates of the top's edge at the body's upper end."""
    bf = geom.body_frame
    p = geom.to_string_frame(bf.to_world(0.0, geom.body_length, 0.0))
    return float(p[2]), float(p[1])


def _neck_mesh(geom: CelloGeometry, n: int = 24, n_around: int = 24) -> trimesh.Trimesh:
    """Half-round neck under the fingerboard, from the nut into the body's upper block."""
    u_fb, side_fb, front_fb = _fingerboard_sections(geom, n=200, n_across=3)
    fb_bottom = front_fb[:, [0, -1]].max(1) + geom.fingerboard_edge_thickness
    u_edge, front_edge = _upper_edge(geom)
    tan_tilt = np.tan(geom.body_frame.tilt_rad)
    u = np.linspace(u_fb[0], u_edge - 0.015, n)
    # u_fb decreases from the nut; np.interp needs increasing abscissae.
    bottom = np.interp(u, u_fb[::-1], fb_bottom[::-1])
    width = np.interp(u, u_fb[::-1], (side_fb[:, -1] - side_fb[:, 0])[::-1])
    centre = np.interp(u, u_fb[::-1], side_fb[:, 1][::-1])
    # Depth grows from the nut to reach 5 mm into the top's edge plane at the heel.
    edge = front_edge - (u - u_edge) * tan_tilt
    depth_heel = edge[-1] + 0.005 - bottom[-1]
    s = (u[0] - u) / (u[0] - u[-1])
    depth = geom.neck_depth_nut + s * (depth_heel - geom.neck_depth_nut)
    theta = np.linspace(0.0, np.pi, n_around)
    rings = np.stack([centre[:, None] + 0.5 * width[:, None] * np.cos(theta)[None],
                      bottom[:, None] + depth[:, None] * np.sin(theta)[None],
                      np.repeat(u[:, None], n_around, 1)], -1)
    return _loft(geom.from_string_frame(rings))


def _bridge_mesh(geom: CelloGeometry) -> trimesh.Trimesh:
    """Plate across the strings: its crest touches each string from below, feet on the top."""
    bf = geom.body_frame
    local = geom.to_string_frame(geom.bridge)
    u0 = local[:, 2].mean()
    crest_s = local[:, 0]
    crest_f = local[:, 1] + geom.string_radius
    # Shoulders beyond the outer strings drop away so that the crest stays convex.
    ext = 0.012
    s_pts = np.concatenate([[crest_s[0] - ext], crest_s, [crest_s[-1] + ext]])
    f_pts = np.concatenate([[crest_f[0] + 0.7 * ext], crest_f, [crest_f[-1] + 0.7 * ext]])
    feet_s = np.array([-0.5, 0.5]) * geom.bridge_foot_span + local[[0, 3], 0].mean()
    feet_world = geom.from_string_frame(np.stack([feet_s, np.zeros(2), np.full(2, u0)], -1))
    xl = bf.to_local(feet_world)
    z_top = geom.top_surface_z(xl[:, 0], xl[:, 1]) + 0.0015  # sink the feet into the plate
    feet_local = geom.to_string_frame(bf.to_world(xl[:, 0], xl[:, 1], z_top))
    pts = []
    for half, ss, ff in ((geom.bridge_thickness_top / 2, s_pts, f_pts),
                         (geom.bridge_thickness_feet / 2, feet_local[:, 0], feet_local[:, 1])):
        for sign in (-1.0, 1.0):
            pts.append(np.stack([ss, ff, np.full_like(ss, u0 + sign * half)], -1))
    return trimesh.convex.convex_hull(geom.from_string_frame(np.concatenate(pts)))


def _tailpiece_mesh(geom: CelloGeometry) -> trimesh.Trimesh:
    """Tapered plate on the line from the bridge to the tail gut, just under the strings."""
    o = geom.string_origin
    g = geom.keypoints[KP_TAIL_GUT] - o
    g = g / np.linalg.norm(g)
    m = geom.axis_front - (geom.axis_front @ g) * g
    m = m / np.linalg.norm(m)
    pts = []
    for dist, width in ((geom.afterlength, geom.tailpiece_width[0]),
                        (geom.afterlength + geom.tailpiece_length, geom.tailpiece_width[1])):
        for off in (0.002, 0.002 + geom.tailpiece_thickness):
            for sign in (-1.0, 1.0):
                pts.append(o + dist * g + sign * 0.5 * width * geom.axis_side + off * m)
    return trimesh.convex.convex_hull(np.array(pts))


def _endpin_mesh(geom: CelloGeometry) -> trimesh.Trimesh:
    """Rod from the floor point (origin) into the lower rib at mid-height (the end button)."""
    bf = geom.body_frame
    button = bf.to_world(0.0, 0.0, 0.5 * geom.rib_height)
    start = geom.keypoints[KP_END_PIN]
    d = button - start
    end = button + 0.01 * d / np.linalg.norm(d)
    return trimesh.creation.cylinder(geom.endpin_radius, segment=[start, end], sections=24)


def _scroll_mesh(geom: CelloGeometry) -> trimesh.Trimesh:
    """Pegbox (box beyond the nut) joined to the scroll (cylinder whose top is scroll_top)."""
    nut = geom.to_string_frame(geom.nut).mean(0)
    top = geom.to_string_frame(geom.keypoints[KP_SCROLL_TOP])
    d = top - nut
    d[0] = 0.0
    d /= np.linalg.norm(d)
    centre = top - geom.scroll_radius * d
    perp = np.array([0.0, d[2], -d[1]])  # in the up-front plane, toward +front
    if perp[1] < 0:
        perp = -perp
    start = nut + 0.0015 * d + (0.002 + 0.5 * geom.pegbox_depth) * perp
    length = float((centre - start) @ d)
    box_centre = start + 0.5 * length * d
    rot = np.stack([np.array([1.0, 0.0, 0.0]), perp, d], -1)  # box axes in the string frame
    world_rot = geom.rotation @ rot
    tf = np.eye(4)
    tf[:3, :3] = world_rot
    tf[:3, 3] = geom.from_string_frame(box_centre)
    box = trimesh.creation.box([geom.pegbox_width, geom.pegbox_depth, length], transform=tf)
    c0 = geom.from_string_frame(centre - np.array([0.5 * geom.scroll_width, 0, 0]))
    c1 = geom.from_string_frame(centre + np.array([0.5 * geom.scroll_width, 0, 0]))
    cyl = trimesh.creation.cylinder(geom.scroll_radius, segment=[c0, c1], sections=32)
    return trimesh.boolean.union([box, cyl], engine="manifold")


def cello_meshes(geom: CelloGeometry | None = None) -> dict[str, trimesh.Trimesh]:
    """Watertight meshes of the wooden and metal parts, in metres, world frame."""
    geom = geom or default_cello()
    return {
        "body": _body_mesh(geom),
        "fingerboard": _fingerboard_mesh(geom),
        "neck": _neck_mesh(geom),
        "bridge": _bridge_mesh(geom),
        "tailpiece": _tailpiece_mesh(geom),
        "endpin": _endpin_mesh(geom),
        "scroll": _scroll_mesh(geom),
    }


def body_convex_parts(geom: CelloGeometry | None = None, n_slices: int = 16
                      ) -> list[trimesh.Trimesh]:
    """Convex hulls of slabs of the body across its long axis, for MuJoCo collisions.

    Each slab's hull spans its two bounding cross-sections and the surface between them; the
    arch is concave, so only the C-bouts' curve along the axis is bridged (~2 mm at 16 slabs).
    """
    geom = geom or default_cello()
    bf = geom.body_frame
    cuts = np.linspace(0.0, geom.body_length, n_slices + 1)
    parts = []
    steps = np.linspace(0.0, 1.0, 9)
    for k, (v0, v1) in enumerate(zip(cuts[:-1], cuts[1:], strict=True)):
        # At the rounded ends the half-width grows like sqrt(v): space sections quadratically.
        s = steps**2 if k == 0 else (1 - (1 - steps) ** 2 if k == n_slices - 1 else steps)
        local = np.concatenate([geom.body_section_local(v) for v in v0 + s * (v1 - v0)])
        pts = bf.to_world(local[:, 0], local[:, 1], local[:, 2])
        parts.append(trimesh.convex.convex_hull(pts))
    return parts
