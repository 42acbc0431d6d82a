"""The bow: dimensions, where it sits given the right hand and a frog→tip direction, and the
plane in which its hair meets a string.

The bow line frog→tip is the line of the hair (the paper's bow-string distance is measured to
it); the stick runs above the hair on the side the caller names (the cello's
`bow_stick_side`: off the strings, tilted toward the fingerboard).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

if TYPE_CHECKING:
    from elgar_phys.geometry.cello import CelloGeometry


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


class HairSection(NamedTuple):
    """The cross-section of the strings through a sounding point, and every tilt of the hair
    touching the string there: tilt φ gives the direction cos φ·side − sin φ·front."""

    point: np.ndarray  # (3,) the sounding point on the string's axis
    side: np.ndarray  # (3,) across the strings, ⟂ the string
    front: np.ndarray  # (3,) toward the cello's body, ⟂ the string
    radius: float  # the string's
    tilts: np.ndarray  # (K,) φ, rad
    clearance: np.ndarray  # (K,) m: the hair's least clearance to the other strings

    def plane(self, tilt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(contact point on the hair, direction, outward normal) of tilt φ."""
        direction = np.cos(tilt) * self.side - np.sin(tilt) * self.front
        normal = -np.sin(tilt) * self.side - np.cos(tilt) * self.front
        return self.point + self.radius * normal, direction, normal


def hair_section(geom: CelloGeometry, string: int, sounding_point_m: float) -> HairSection:
    """`HairSection` of `string` at `sounding_point_m` from the bridge (tilts within ±1 rad)."""
    e = geom.string_direction[string]
    p = geom.bridge[string] + sounding_point_m * e
    front = geom.axis_front - (geom.axis_front @ e) * e
    front /= np.linalg.norm(front)
    side = np.cross(front, e)
    x, h = [], []
    for i in range(len(geom.bridge)):
        d = geom.string_direction[i]
        q = geom.bridge[i] + ((p - geom.bridge[i]) @ e) / (d @ e) * d
        x.append((q - p) @ side)
        h.append(-(q - p) @ front)
    x, h = np.array(x), np.array(h)
    h0 = float(geom.string_radius[string])
    phi = np.linspace(-1.0, 1.0, 4001)
    others = [i for i in range(len(x)) if i != string]
    clear = (h0 + np.sin(phi)[:, None] * x[others] - np.cos(phi)[:, None] * h[others]
             - geom.string_radius[others])
    return HairSection(p, side, front, h0, phi, clear.min(1))


def bow_plane(geom: CelloGeometry, string: int, sounding_point_m: float,
              outer_clearance_m: float = 0.005) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Where the hair meets `string`: (contact point on the hair, bow direction, outward normal).

    In the cross-section through the sounding point the hair line touches the string from the
    bow side and is tilted to clear the neighbours as far as possible (equal clearance for the
    inner strings on the arched bridge; `outer_clearance_m` for C and A, with the least tilt).
    """
    sec = hair_section(geom, string, sounding_point_m)
    score = np.minimum(sec.clearance, outer_clearance_m) - 1e-6 * np.abs(sec.tilts)
    return sec.plane(float(sec.tilts[int(np.argmax(score))]))


# The hair's tilt changes slowly along the string: one section per 0.1 mm of sounding point,
# shared by every caller, the contact then slid to the exact point.
_PLANE_STEP_M = 1e-4


def _on_grid(geom: CelloGeometry, string: int, sounding_point_m: float
             ) -> tuple[int, np.ndarray]:
    """(the nearest step, the slide along the string from it to the exact point)."""
    step = int(round(sounding_point_m / _PLANE_STEP_M))
    return step, (sounding_point_m - step * _PLANE_STEP_M) * geom.string_direction[string]


@lru_cache(maxsize=65536)
def _bow_plane_cached(geom: CelloGeometry, string: int, step: int, outer_clearance_m: float
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return bow_plane(geom, string, step * _PLANE_STEP_M, outer_clearance_m)


@lru_cache(maxsize=4096)
def _hair_section_cached(geom: CelloGeometry, string: int, step: int) -> HairSection:
    return hair_section(geom, string, step * _PLANE_STEP_M)


def bow_plane_at(geom: CelloGeometry, string: int, sounding_point_m: float,
                 outer_clearance_m: float = 0.005) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """`bow_plane`, with the tilt of the nearest 0.1 mm step (cached)."""
    step, slide = _on_grid(geom, string, sounding_point_m)
    c, d, n = _bow_plane_cached(geom, string, step, outer_clearance_m)
    return c + slide, d, n


def nearest_bow_plane(geom: CelloGeometry, string: int, sounding_point_m: float,
                      direction: np.ndarray, min_clearance_m: float = 0.003
                      ) -> tuple[np.ndarray, np.ndarray]:
    """(contact point on the hair, unit direction) of the hair on `string` at the sounding
    point, tilted as little from `direction` as clearing the neighbours by `min_clearance_m`
    allows (the clearest tilt where none does). The direction keeps `direction`'s sense and
    its slant along the string, so a sample's bow that already plays the string hardly moves."""
    step, slide = _on_grid(geom, string, sounding_point_m)
    sec = _hair_section_cached(geom, string, step)
    e = geom.string_direction[string]
    sense = 1.0 if direction @ sec.side >= 0.0 else -1.0
    d = sense * np.asarray(direction, dtype=np.float64)
    tilt = np.arctan2(-(d @ sec.front), d @ sec.side)
    ok = sec.clearance >= min_clearance_m
    best = (int(np.argmin(np.where(ok, np.abs(sec.tilts - tilt), np.inf))) if ok.any()
            else int(np.argmax(sec.clearance)))
    contact, plane_dir, _ = sec.plane(float(sec.tilts[best]))
    contact = contact + slide
    out = sense * (plane_dir * np.linalg.norm(d - (d @ e) * e) + (d @ e) * e)
    return contact, out / np.linalg.norm(out)
