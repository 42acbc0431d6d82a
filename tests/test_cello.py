"""Cello geometry: strings and pitch against their definitions, meshes against real dimensions."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh

from elgar_phys.geometry.cello import (
    N_STRINGS,
    STRING_NAMES,
    CelloGeometry,
    cents,
    default_cello,
)
from elgar_phys.geometry.cello_mesh import body_convex_parts, cello_meshes

SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "reference"
MM = 1e-3


@pytest.fixture(scope="module")
def geom() -> CelloGeometry:
    return default_cello()


@pytest.fixture(scope="module")
def meshes(geom: CelloGeometry) -> dict[str, trimesh.Trimesh]:
    return cello_meshes(geom)


@pytest.fixture(scope="module")
def parts(geom: CelloGeometry) -> list[trimesh.Trimesh]:
    return body_convex_parts(geom)


def equal_tempered(midi: np.ndarray) -> np.ndarray:
    return 440.0 * 2.0 ** ((np.asarray(midi, dtype=np.float64) - 69) / 12)


def inside_convex(part: trimesh.Trimesh, points: np.ndarray) -> np.ndarray:
    """Inside test for a convex mesh: behind every face plane."""
    offset = np.einsum("fk,fk->f", part.face_normals, part.triangles[:, 0])
    return np.all(points @ part.face_normals.T <= offset + 1e-9, axis=1)


def outside_distance(mesh: trimesh.Trimesh, points: np.ndarray) -> np.ndarray:
    """Distance to the surface, positive outside and negative inside the mesh."""
    return -trimesh.proximity.signed_distance(mesh, points)


# ---- strings ---------------------------------------------------------------------------------


def test_strings_from_keypoints(geom: CelloGeometry) -> None:
    assert STRING_NAMES == ("C", "G", "D", "A")
    np.testing.assert_allclose(geom.nut, geom.keypoints[[1, 7, 8, 2]])
    np.testing.assert_allclose(geom.bridge, geom.keypoints[[3, 9, 10, 4]])
    np.testing.assert_allclose(geom.keypoints[6], 0.0)  # end pin at the origin
    lengths = np.linalg.norm(geom.nut - geom.bridge, axis=1)
    np.testing.assert_allclose(geom.string_length, lengths)
    # Vibrating lengths 693.7 (A) to 695.7 mm (G), ~694.5 mm on average.
    np.testing.assert_allclose(lengths, [0.69501, 0.69565, 0.69520, 0.69371], atol=0.02 * MM)
    assert np.linalg.norm(geom.nut[3] - geom.nut[0]) == pytest.approx(0.0244, abs=0.3 * MM)
    assert np.linalg.norm(geom.bridge[3] - geom.bridge[0]) == pytest.approx(0.0488, abs=0.5 * MM)
    # Roughly evenly spaced at the nut and the bridge, C G D A along the side axis.
    for ends in (geom.nut, geom.bridge):
        across = (ends - ends[0]) @ geom.axis_side
        assert np.all(np.diff(across) > 0)
        np.testing.assert_allclose(np.diff(across), across[-1] / 3, atol=1.5 * MM)
    np.testing.assert_allclose(geom.open_pitch_hz, [65.41, 98.00, 146.83, 220.00])
    assert np.all(np.diff(geom.string_diameter_m) < 0)  # C thickest, A thinnest


def test_instrument_frame(geom: CelloGeometry) -> None:
    r = geom.rotation
    np.testing.assert_allclose(r.T @ r, np.eye(3), atol=1e-12)
    assert np.linalg.det(r) == pytest.approx(1.0)
    assert geom.axis_up[2] > 0.8  # toward the scroll, mostly up
    assert geom.axis_side[0] > 0.99  # player's left
    assert geom.axis_front[1] > 0.8  # toward the player
    # The arched bridge: G and D stand ~7.4 mm above the straight C-A line (away from the body).
    mid_gd = geom.bridge[1:3].mean(0) - geom.string_origin
    assert -mid_gd @ geom.axis_front == pytest.approx(7.2 * MM, abs=0.5 * MM)
    # The body lies on the player's side: tail gut and end pin are behind the string plane.
    for kp in (5, 6):
        assert (geom.keypoints[kp] - geom.string_origin) @ geom.axis_front > 0.1


@pytest.mark.skipif(not SHARED.exists(), reason="../shared/reference not available")
def test_keypoints_match_reference(geom: CelloGeometry) -> None:
    ref = np.load(SHARED / "spd_cello01" / "instrument_keypoints_m.npy", allow_pickle=False)
    np.testing.assert_allclose(geom.keypoints, ref, atol=1e-6)


def test_stop_point_definition(geom: CelloGeometry) -> None:
    for s in range(N_STRINGS):
        np.testing.assert_allclose(geom.stop_point(s, 1.0), geom.nut[s])
        np.testing.assert_allclose(geom.stop_point(s, 0.0), geom.bridge[s])
        np.testing.assert_allclose(geom.pitch_at_fraction(s, 1.0), geom.open_pitch_hz[s])
        assert geom.stop_fraction(s, 2 * geom.open_pitch_hz[s]) == pytest.approx(0.5)
    frac = np.array([[1.0, 0.5], [0.25, 0.75]])
    pts = geom.stop_point(np.array([[0, 3], [1, 2]]), frac)
    assert pts.shape == (2, 2, 3)
    np.testing.assert_allclose(pts[1, 1], 0.25 * geom.bridge[2] + 0.75 * geom.nut[2])
    # One semitone up shortens the string by 1 - 2^(-1/12).
    up = geom.stop_point(3, 2 ** (-1 / 12))
    assert np.linalg.norm(geom.nut[3] - up) == pytest.approx(
        geom.string_length[3] * (1 - 2 ** (-1 / 12)))


def test_pitch_position_round_trip(geom: CelloGeometry) -> None:
    checked = 0
    for f in equal_tempered(np.arange(36, 82)):  # C2 .. A5
        options = geom.playable_strings(f)
        assert options, f"no string plays {f:.2f} Hz"
        for s, frac, point in options:
            np.testing.assert_allclose(point, geom.stop_point(s, frac))
            assert abs(cents(geom.implied_pitch(s, point), f)) < 0.1
            assert abs(cents(geom.pitch_at_fraction(s, frac), f)) < 0.1
            checked += 1
    assert checked > 100


def test_playable_strings(geom: CelloGeometry) -> None:
    def strings(f: float) -> list[int]:
        return [s for s, _, _ in geom.playable_strings(f)]

    assert strings(65.41) == [0]
    assert strings(equal_tempered(36)) == [0]  # C2, a hair below the open string
    options = {s: frac for s, frac, _ in geom.playable_strings(220.0)}
    assert sorted(options) == [0, 1, 2, 3]
    assert options[3] == 1.0
    assert options[2] == pytest.approx(146.83 / 220)
    assert options[0] == pytest.approx(65.41 / 220)
    assert strings(equal_tempered(81)) == [2, 3]  # A5: D (near the fingerboard end) and A
    assert strings(equal_tempered(88)) == [3]  # E6
    assert strings(60.0) == [] and strings(1600.0) == []
    low, high = geom.playable_range_hz(0.0)
    np.testing.assert_allclose(low, geom.open_pitch_hz)
    np.testing.assert_allclose(high, geom.open_pitch_hz / geom.fingerboard_end_fraction)
    # 40 cents flat of an open string is still that string, played open; 60 cents is not.
    assert strings(98.0 * 2 ** (-40 / 1200)) == [0, 1]
    assert strings(98.0 * 2 ** (-60 / 1200)) == [0]


def test_contact_candidates(geom: CelloGeometry) -> None:
    f0 = np.array([65.41, 220.0, 300.0, np.nan, 880.0, 50.0])
    voiced = np.array([True, True, False, True, True, True])
    points, fractions, mask = geom.contact_candidates(f0, voiced)
    assert points.shape == (6, 4, 3) and fractions.shape == (6, 4) and mask.shape == (6, 4)
    for t in range(len(f0)):
        expect = geom.playable_strings(f0[t]) if voiced[t] and np.isfinite(f0[t]) else []
        assert sorted(np.flatnonzero(mask[t])) == [s for s, _, _ in expect]
        for s, frac, point in expect:
            assert fractions[t, s] == pytest.approx(frac)
            np.testing.assert_allclose(points[t, s], point)
    assert np.all(np.isnan(fractions[~mask])) and np.all(np.isnan(points[~mask]))


def test_implied_pitch_off_string(geom: CelloGeometry) -> None:
    f = equal_tempered(62)  # D4
    for s, _, point in geom.playable_strings(f):
        d = geom.string_direction[s]
        off = np.array([0.003, 0.002, -0.001])
        off = off - (off @ d) * d  # 3.7 mm off the string, perpendicular to it
        assert abs(cents(geom.implied_pitch(s, point + off), f)) < 1e-6
    # Vectorised over frames, and beyond the nut means open.
    beyond = geom.nut + 0.02 * geom.string_direction
    np.testing.assert_allclose(geom.implied_pitch(np.arange(4), beyond), geom.open_pitch_hz)
    pts = geom.stop_point(np.arange(4), 0.5)
    np.testing.assert_allclose(geom.implied_pitch(np.arange(4), pts), 2 * geom.open_pitch_hz)


def test_distance_to_string(geom: CelloGeometry) -> None:
    on = geom.stop_point(np.arange(4), 0.4)  # (4, 3), a point on each string
    dist = geom.distance_to_string(on)
    assert dist.shape == (4, 4)
    np.testing.assert_allclose(np.diag(dist), 0.0, atol=1e-12)
    gap = np.linalg.norm(on[0] - geom.stop_point(1, 0.4))
    assert dist[0, 1] == pytest.approx(gap, abs=0.05 * MM)
    above = on[2] - 0.01 * geom.axis_front
    assert geom.distance_to_string(above)[2] == pytest.approx(0.01, abs=0.05 * MM)
    far = geom.nut[3] + 0.05 * geom.string_direction[3]
    assert geom.distance_to_string(far)[3] == pytest.approx(0.05)
    assert geom.distance_to_string(np.zeros((2, 5, 3))).shape == (2, 5, 4)


# ---- meshes ----------------------------------------------------------------------------------


def test_meshes_watertight(meshes: dict[str, trimesh.Trimesh]) -> None:
    expected = {"body", "fingerboard", "neck", "bridge", "tailpiece", "endpin", "scroll"}
    assert set(meshes) == expected
    for name, mesh in meshes.items():
        assert mesh.is_watertight, name
        assert mesh.is_winding_consistent, name
        assert mesh.volume > 0, name  # outward normals


def _body_widths(geom: CelloGeometry, body: trimesh.Trimesh) -> tuple[np.ndarray, np.ndarray]:
    bf = geom.body_frame
    v = np.linspace(0.005, geom.body_length - 0.005, 300)
    widths = []
    for vi in v:
        section = body.section(plane_origin=bf.to_world(0.0, vi, 0.06), plane_normal=bf.long)
        x = (section.vertices - bf.origin) @ bf.side
        widths.append(x.max() - x.min())
    return v, np.array(widths)


def test_body_dimensions(geom: CelloGeometry, meshes: dict[str, trimesh.Trimesh]) -> None:
    body = meshes["body"]
    bf = geom.body_frame
    # The neck angle tilts the body's long axis a few degrees against the strings.
    assert 5.0 < np.degrees(bf.tilt_rad) < 12.0
    assert np.degrees(np.arccos(bf.long @ geom.axis_up)) == pytest.approx(
        np.degrees(bf.tilt_rad))
    assert np.ptp(body.vertices @ bf.long) == pytest.approx(0.755, abs=2 * MM)
    v, w = _body_widths(geom, body)
    lower, upper = w[v < 0.3].max(), w[v > 0.5].max()
    waist = w[(v > 0.3) & (v < 0.5)].min()
    assert lower == pytest.approx(0.440, abs=3 * MM)
    assert waist == pytest.approx(0.230, abs=3 * MM)
    assert upper == pytest.approx(0.340, abs=3 * MM)
    assert v[(v > 0.3) & (v < 0.5)][np.argmin(w[(v > 0.3) & (v < 0.5)])] > bf.bridge_v
    # Ribs: depth just inside the outline at the bridge station.
    x_edge = geom.body_half_width(bf.bridge_v) - 0.002
    start = bf.to_world(x_edge, bf.bridge_v, -0.05)
    hits, _, _ = body.ray.intersects_location([start], [bf.back])
    depth = np.ptp(hits @ bf.back)
    assert depth == pytest.approx(0.125, abs=3 * MM)


def test_body_placed_at_keypoints(geom: CelloGeometry, meshes: dict[str, trimesh.Trimesh]
                                  ) -> None:
    body = meshes["body"]
    # The top plate under the bridge: bridge height below the C-A line, on the player's side.
    hits, _, _ = body.ray.intersects_location([geom.string_origin], [geom.axis_front])
    first = np.min((hits - geom.string_origin) @ geom.axis_front)
    assert first == pytest.approx(0.090, abs=1 * MM)
    # The tail gut lies just over the lower edge; the end pin is outside, below the body.
    tail = geom.keypoints[5]
    assert 0.0 < outside_distance(body, tail[None])[0] < 0.012
    assert outside_distance(body, np.zeros((1, 3)))[0] > 0.25


def test_fingerboard(geom: CelloGeometry, meshes: dict[str, trimesh.Trimesh]) -> None:
    fb = meshes["fingerboard"]
    along = (fb.vertices - geom.string_origin) @ geom.axis_up
    assert np.ptp(along) == pytest.approx(0.580, abs=1 * MM)
    across = fb.vertices @ geom.axis_side
    near_nut = along > along.max() - 1 * MM
    near_end = along < along.min() + 1 * MM
    assert np.ptp(across[near_nut]) == pytest.approx(0.030, abs=1 * MM)
    assert np.ptp(across[near_end]) == pytest.approx(0.064, abs=1 * MM)
    assert along.min() == pytest.approx(0.110, abs=6 * MM)  # its end, from the bridge
    c_nut = np.linspace(*geom.clearance_nut, N_STRINGS)
    c_end = np.linspace(*geom.clearance_end, N_STRINGS)
    for s in range(N_STRINGS):
        for t, expect in ((0.01, c_nut[s] + 0.01 * (c_end[s] - c_nut[s])), (0.5, None),
                          (0.995, c_end[s] + 0.005 * (c_nut[s] - c_end[s]))):
            u = along.max() - t * geom.fingerboard_length
            u_b = (geom.bridge[s] - geom.string_origin) @ geom.axis_up
            u_n = (geom.nut[s] - geom.string_origin) @ geom.axis_up
            p = geom.stop_point(s, (u - u_b) / (u_n - u_b))
            hits, _, _ = fb.ray.intersects_location([p], [geom.axis_front])
            assert len(hits), (s, t)
            gap = np.min(np.linalg.norm(hits - p, axis=1)) - geom.string_radius[s]
            if expect is None:
                assert 0 < gap < c_end[s]
            else:
                assert gap == pytest.approx(expect, abs=1.5 * MM), (STRING_NAMES[s], t)
    assert c_end[0] == pytest.approx(0.007) and c_end[-1] == pytest.approx(0.0045)


def test_strings_clear_of_meshes(geom: CelloGeometry, meshes: dict[str, trimesh.Trimesh]
                                 ) -> None:
    for s in range(N_STRINGS):
        t = np.linspace(0.0, 1.0, 350)
        keep = (t * geom.string_length[s] > 4 * MM) & ((1 - t) * geom.string_length[s] > 4 * MM)
        axis = geom.stop_point(s, t[keep])
        for name, mesh in meshes.items():
            clearance = outside_distance(mesh, axis) - geom.string_radius[s]
            assert clearance.min() >= -0.5 * MM, (STRING_NAMES[s], name, clearance.min())


def test_bridge_touches_strings(geom: CelloGeometry, meshes: dict[str, trimesh.Trimesh]) -> None:
    bridge = meshes["bridge"]
    gap = outside_distance(bridge, geom.bridge) - geom.string_radius
    np.testing.assert_allclose(gap, 0.0, atol=0.2 * MM)
    # It stands on the top plate: its feet reach into the body.
    # 90 mm under the C-A line, plus the arched crest (G, D ~7 mm higher) and the feet following
    # the top plate's arch down to the bridge's feet.
    height = np.ptp(bridge.vertices @ geom.axis_front)
    assert 0.090 < height < 0.105
    assert (outside_distance(meshes["body"], bridge.vertices) < 0).any()


def test_neck_scroll_tailpiece_endpin(geom: CelloGeometry, meshes: dict[str, trimesh.Trimesh]
                                      ) -> None:
    body = meshes["body"]
    o = geom.string_origin
    up = geom.axis_up
    u_nut = ((geom.nut - o) @ up).mean()
    u_upper_edge = (geom.body_frame.to_world(0.0, geom.body_length, 0.0) - o) @ up
    neck = (meshes["neck"].vertices - o) @ up
    assert neck.max() == pytest.approx(u_nut, abs=1 * MM)
    assert neck.min() < u_upper_edge
    assert (outside_distance(body, meshes["neck"].vertices) < 0).any()  # set into the body
    # Scroll: beyond the nut (the pegbox leans back, so its back edge reaches a few mm below the
    # nut, behind the neck), its top at the scroll_top keypoint.
    scroll = meshes["scroll"]
    assert ((scroll.vertices - o) @ up).min() > u_nut - 6 * MM
    assert abs(outside_distance(scroll, geom.keypoints[None, 0])[0]) < 1 * MM
    # Tailpiece: between bridge and tail gut, clear of the top plate.
    tail = (meshes["tailpiece"].vertices - o) @ up
    assert tail.max() < -0.05 and tail.min() > (geom.keypoints[5] - o) @ up
    assert outside_distance(body, meshes["tailpiece"].vertices).min() > 0
    # End pin: from the floor point into the lower rib.
    pin = meshes["endpin"]
    assert np.linalg.norm(pin.vertices, axis=1).min() < geom.endpin_radius + 1e-6
    assert (outside_distance(body, pin.vertices) < 0).any()


def test_convex_parts_follow_body(geom: CelloGeometry, meshes: dict[str, trimesh.Trimesh],
                                  parts: list[trimesh.Trimesh]) -> None:
    body = meshes["body"]
    assert len(parts) == 16
    for part in parts:
        assert part.is_watertight and part.is_convex
    total = sum(p.volume for p in parts)
    assert total == pytest.approx(body.volume, rel=0.03)
    # Points in the C-bout recess (inside the outline's convex hull, outside the outline) are
    # outside the body and outside every part.
    bf = geom.body_frame
    v = np.array([0.38, 0.40, 0.42, 0.40])
    x = geom.body_half_width(v) + np.array([0.008, 0.010, 0.008, 0.040])
    recess = bf.to_world(np.concatenate([x, -x]), np.tile(v, 2), np.full(8, 0.06))
    assert np.all(outside_distance(body, recess) > 0)
    for part in parts:
        assert not inside_convex(part, recess).any()
    # And the parts cover the body.
    rng = np.random.default_rng(0)
    lo, hi = body.bounds
    samples = rng.uniform(lo, hi, size=(2000, 3))
    inside = samples[outside_distance(body, samples) < 0]
    covered = np.zeros(len(inside), dtype=bool)
    for part in parts:
        covered |= inside_convex(part, inside)
    assert len(inside) > 300 and covered.mean() > 0.995
