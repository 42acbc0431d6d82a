"""The cello: strings, pitch <-> stopping position, and the dimensions of its parts.

This module is the single source of truth for cello geometry. Everything is in the world /
instrument frame of SPD-GEN: z up, metres, the end pin at the origin, the player at +y facing -y,
the player's left at +x. The strings come from SPD-GEN's shared cello (11 keypoints, shipped in
`data/cello_keypoints.json`); the wooden parts are built around them at the dimensions of a
full-size (4/4) cello; their meshes are built in `cello_mesh`, which needs trimesh.

Orientation, as the keypoints have it: the top plate faces away from the player (-y), so the
body, fingerboard and neck lie on the player's side of the strings (+axis_front), and bow and
fingertips reach the strings from -axis_front. The A string is on the player's left (+x).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from functools import cached_property, lru_cache
from importlib import resources
from typing import NamedTuple

import numpy as np
from scipy.interpolate import PchipInterpolator

from elgar_phys.core.pitch import cents  # noqa: F401  (one definition, re-exported)

STRING_NAMES = ("C", "G", "D", "A")
N_STRINGS = len(STRING_NAMES)

# Keypoint layout of SPD-GEN's shared cello (reference README of the SPD-GEN data).
KEYPOINT_NAMES = ("scroll_top", "nut_C", "nut_A", "bridge_C", "bridge_A", "tail_gut", "end_pin",
                  "nut_G", "nut_D", "bridge_G", "bridge_D")
KP_SCROLL_TOP, KP_TAIL_GUT, KP_END_PIN = 0, 5, 6
NUT_KEYPOINTS = (1, 7, 8, 2)  # C G D A
BRIDGE_KEYPOINTS = (3, 9, 10, 4)  # C G D A

# Full-size cello dimensions; public luthier tables (body 750-760 mm, bouts ~340/230/440 mm,
# ribs 115-125 mm, bridge ~90 mm, fingerboard ~580 mm, 30 mm wide at the nut, 64 mm at its end,
# ending ~110 mm from the bridge; string clearance at its end A 4-5.5 mm, C 6.5-8 mm).
BODY_LENGTH_M = 0.755
UPPER_BOUT_M = 0.340
C_BOUT_M = 0.230
LOWER_BOUT_M = 0.440
RIB_HEIGHT_M = 0.125
BRIDGE_HEIGHT_M = 0.090
FINGERBOARD_LENGTH_M = 0.580
FINGERBOARD_WIDTH_NUT_M = 0.030
FINGERBOARD_WIDTH_END_M = 0.064
CLEARANCE_END_C_M = 0.0070
CLEARANCE_END_A_M = 0.0045
# Nut heights under the strings (typical set-up values).
CLEARANCE_NUT_C_M = 0.0008
CLEARANCE_NUT_A_M = 0.0005

# Body outline (half-width along the body's long axis), as control points
# (position / body length, kind, t): "bout" points are t x the bout's half-width, "waist" points
# lie between the C-bout and the bout (t = 0 at the C-bout). Points below the waist use the lower
# bout, points above it the upper bout. An approximate classic cello outline (measured from the
# lower end): lower bout widest at ~23 % of the length, C-bout narrowest at ~53 % (just above the
# bridge), upper bout widest at ~80 %; rounded corners instead of sharp ones.
_OUTLINE = (
    (0.000, "bout", 0.00), (0.035, "bout", 0.60), (0.100, "bout", 0.89), (0.230, "bout", 1.00),
    (0.340, "bout", 0.93), (0.410, "waist", 0.50), (0.470, "waist", 0.10), (0.530, "waist", 0.00),
    (0.590, "waist", 0.18), (0.650, "waist", 0.70), (0.720, "bout", 0.975), (0.795, "bout", 1.00),
    (0.880, "bout", 0.89), (0.950, "bout", 0.60), (1.000, "bout", 0.00),
)
_WAIST_FRACTION = 0.530


def _frozen(arr: np.ndarray) -> np.ndarray:
    """Read-only copy, so that shared geometry cannot be changed in place."""
    arr = np.array(arr, dtype=np.float64)
    arr.flags.writeable = False
    return arr


class BodyFrame(NamedTuple):
    """Frame of the body shell: the neck angle tilts it against the strings.

    `origin` is the lower end of the body outline on the plane of the top's edge; local
    coordinates are (x along `side`, v along `long` toward the neck, z along `back`, positive
    into the body toward the back plate). The bridge stands at v = `bridge_v`.
    """

    origin: np.ndarray
    side: np.ndarray
    long: np.ndarray
    back: np.ndarray
    bridge_v: float
    tilt_rad: float

    def to_world(self, x: np.ndarray, v: np.ndarray, z: np.ndarray) -> np.ndarray:
        x, v, z = (np.asarray(a, dtype=np.float64)[..., None] for a in (x, v, z))
        return self.origin + x * self.side + v * self.long + z * self.back

    def to_local(self, points: np.ndarray) -> np.ndarray:
        """(..., 3) world points -> (..., 3) local (x, v, z)."""
        d = np.asarray(points, dtype=np.float64) - self.origin
        return np.stack([d @ self.side, d @ self.long, d @ self.back], -1)


@dataclass(frozen=True, eq=False)
class CelloGeometry:
    """String end points, tuning and the dimensions the meshes are built from.

    Strings are ordered C G D A and run nut -> bridge; `bridge` points follow the arched bridge.
    """

    keypoints: np.ndarray  # (11, 3) SPD-GEN keypoints, layout KEYPOINT_NAMES
    open_pitch_hz: np.ndarray  # (4,)
    string_diameter_m: np.ndarray  # (4,)
    body_length: float = BODY_LENGTH_M
    upper_bout_width: float = UPPER_BOUT_M
    c_bout_width: float = C_BOUT_M
    lower_bout_width: float = LOWER_BOUT_M
    rib_height: float = RIB_HEIGHT_M
    # Arching above the rib edges; cello plates typically arch 20-30 mm (luthier tables).
    top_arch_height: float = 0.025
    back_arch_height: float = 0.020
    # The straight C-A string line at the bridge stands this far above the top's crown; the top
    # lies at +axis_front from the strings.
    bridge_height: float = BRIDGE_HEIGHT_M
    bridge_thickness_top: float = 0.004  # cello bridges: ~4 mm at the crown, ~10 mm at the feet
    bridge_thickness_feet: float = 0.010
    bridge_foot_span: float = 0.090  # outer width at the feet
    # Tail gut over the saddle: height above the top's edge, and distance in from the outline
    # (typical set-up values; with the tail_gut keypoint they fix the neck angle).
    saddle_height: float = 0.008
    saddle_inset: float = 0.005
    fingerboard_length: float = FINGERBOARD_LENGTH_M
    fingerboard_width_nut: float = FINGERBOARD_WIDTH_NUT_M
    fingerboard_width_end: float = FINGERBOARD_WIDTH_END_M
    fingerboard_edge_thickness: float = 0.010
    clearance_nut: tuple[float, float] = (CLEARANCE_NUT_C_M, CLEARANCE_NUT_A_M)  # (C, A)
    clearance_end: tuple[float, float] = (CLEARANCE_END_C_M, CLEARANCE_END_A_M)  # (C, A)
    neck_depth_nut: float = 0.020  # neck below the fingerboard at the nut (~30 mm with it)
    # Remaining parts: typical sizes of full-size cello fittings.
    afterlength: float = 0.100  # bridge -> tailpiece along the strings (~1/7 of the string)
    tailpiece_length: float = 0.215
    tailpiece_width: tuple[float, float] = (0.062, 0.032)  # (at the strings, at the tail gut)
    tailpiece_thickness: float = 0.010
    endpin_radius: float = 0.005
    pegbox_width: float = 0.045
    pegbox_depth: float = 0.040
    scroll_radius: float = 0.032
    scroll_width: float = 0.052

    def __post_init__(self) -> None:
        for name, shape in (("keypoints", (11, 3)), ("open_pitch_hz", (N_STRINGS,)),
                            ("string_diameter_m", (N_STRINGS,))):
            arr = _frozen(getattr(self, name))
            if arr.shape != shape:
                raise ValueError(f"{name} must have shape {shape}, got {arr.shape}")
            object.__setattr__(self, name, arr)

    # ---- strings -------------------------------------------------------------------------

    @cached_property
    def nut(self) -> np.ndarray:
        """(4, 3) nut end of each string, C G D A."""
        return _frozen(self.keypoints[list(NUT_KEYPOINTS)])

    @cached_property
    def bridge(self) -> np.ndarray:
        """(4, 3) bridge end of each string, C G D A (arched: G and D sit higher)."""
        return _frozen(self.keypoints[list(BRIDGE_KEYPOINTS)])

    @cached_property
    def string_length(self) -> np.ndarray:
        """(4,) vibrating length of each open string, nut -> bridge."""
        return _frozen(np.linalg.norm(self.nut - self.bridge, axis=-1))

    @cached_property
    def string_direction(self) -> np.ndarray:
        """(4, 3) unit vectors bridge -> nut."""
        return _frozen((self.nut - self.bridge) / self.string_length[:, None])

    @property
    def string_radius(self) -> np.ndarray:
        return self.string_diameter_m / 2.0

    # ---- instrument frame ----------------------------------------------------------------

    @cached_property
    def axis_up(self) -> np.ndarray:
        """Unit vector along the strings, toward the scroll (end pin -> scroll sense)."""
        d = self.nut.mean(0) - self.bridge.mean(0)
        return _frozen(d / np.linalg.norm(d))

    @cached_property
    def axis_side(self) -> np.ndarray:
        """Unit vector across the strings, C -> A: toward the player's left (+x)."""
        d = (self.nut[3] - self.nut[0]) + (self.bridge[3] - self.bridge[0])
        d = d - (d @ self.axis_up) * self.axis_up
        return _frozen(d / np.linalg.norm(d))

    @cached_property
    def axis_front(self) -> np.ndarray:
        """Unit normal of the string plane toward the player (+y); the body lies on this side."""
        return _frozen(np.cross(self.axis_up, self.axis_side))

    @property
    def bow_stick_side(self) -> np.ndarray:
        """Where a bow's stick sits from its hair: off the strings, away from the body
        (−axis_front), tilted 30° toward the fingerboard as cellists hold it."""
        tilt = np.radians(30.0)
        v = -np.cos(tilt) * self.axis_front + np.sin(tilt) * self.axis_up
        return _frozen(v / np.linalg.norm(v))

    @property
    def rotation(self) -> np.ndarray:
        """(3, 3) columns (axis_side, axis_front, axis_up): a right-handed instrument frame."""
        return np.stack([self.axis_side, self.axis_front, self.axis_up], -1)

    @cached_property
    def string_origin(self) -> np.ndarray:
        """Midpoint of the C and A strings at the bridge: origin of the string frame."""
        return _frozen(0.5 * (self.bridge[0] + self.bridge[3]))

    def to_string_frame(self, points: np.ndarray) -> np.ndarray:
        """(..., 3) world points -> (..., 3) (side, front, up) about `string_origin`."""
        return (np.asarray(points, dtype=np.float64) - self.string_origin) @ self.rotation

    def from_string_frame(self, local: np.ndarray) -> np.ndarray:
        """Inverse of `to_string_frame`."""
        return np.asarray(local, dtype=np.float64) @ self.rotation.T + self.string_origin

    # ---- pitch <-> position --------------------------------------------------------------

    def stop_point(self, string: np.ndarray | int, fraction: np.ndarray | float) -> np.ndarray:
        """Point on `string` leaving `fraction` of it vibrating: bridge + fraction (nut - bridge).

        `string` and `fraction` broadcast; the result has their shape plus (3,).
        """
        s, f = np.broadcast_arrays(np.asarray(string, dtype=np.int64),
                                   np.asarray(fraction, dtype=np.float64))
        b = self.bridge[s]
        return b + f[..., None] * (self.nut[s] - b)

    def stop_fraction(self, string: np.ndarray | int, f0_hz: np.ndarray | float) -> np.ndarray:
        """Vibrating fraction f_open / f that sounds `f0_hz` on `string` (unclipped)."""
        return self.open_pitch_hz[np.asarray(string)] / np.asarray(f0_hz, dtype=np.float64)

    def pitch_at_fraction(self, string: np.ndarray | int,
                          fraction: np.ndarray | float) -> np.ndarray:
        return self.open_pitch_hz[np.asarray(string)] / np.asarray(fraction, dtype=np.float64)

    @cached_property
    def fingerboard_end_fraction(self) -> np.ndarray:
        """(4,) shortest playable vibrating fraction: the string stopped at the fingerboard end."""
        o = self.string_origin
        u_end = (self.nut - o).mean(0) @ self.axis_up - self.fingerboard_length
        u_bridge = (self.bridge - o) @ self.axis_up
        return _frozen((u_end - u_bridge) / ((self.nut - self.bridge) @ self.axis_up))

    def playable_range_hz(self, tolerance_cents: float = 50.0) -> tuple[np.ndarray, np.ndarray]:
        """(low (4,), high (4,)) Hz: open string to fingerboard end, widened by the tolerance."""
        widen = 2.0 ** (tolerance_cents / 1200.0)
        low = self.open_pitch_hz / widen
        high = self.open_pitch_hz / self.fingerboard_end_fraction * widen
        return low, high

    def playable_strings(self, f0_hz: float, tolerance_cents: float = 50.0
                         ) -> list[tuple[int, float, np.ndarray]]:
        """Every (string, fraction, contact point) that can sound `f0_hz`.

        A pitch up to the tolerance below a string's open pitch is played open (fraction 1).
        """
        low, high = self.playable_range_hz(tolerance_cents)
        out: list[tuple[int, float, np.ndarray]] = []
        for s in range(N_STRINGS):
            if low[s] <= f0_hz <= high[s]:
                frac = min(float(self.open_pitch_hz[s] / f0_hz), 1.0)
                out.append((s, frac, self.stop_point(s, frac)))
        return out

    def contact_candidates(self, f0_hz: np.ndarray, voiced: np.ndarray,
                           tolerance_cents: float = 50.0
                           ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per frame and string, where a finger would stop the string to sound f0.

        Returns points (T, 4, 3), fractions (T, 4) and mask (T, 4); entries outside the mask
        (unvoiced frames, pitches out of a string's range) are NaN.
        """
        f = np.asarray(f0_hz, dtype=np.float64).reshape(-1)
        ok = np.asarray(voiced, dtype=bool).reshape(-1) & np.isfinite(f) & (f > 0)
        low, high = self.playable_range_hz(tolerance_cents)
        with np.errstate(divide="ignore", invalid="ignore"):
            mask = ok[:, None] & (f[:, None] >= low) & (f[:, None] <= high)
            frac = np.where(mask, np.minimum(self.open_pitch_hz / f[:, None], 1.0), np.nan)
        points = self.stop_point(np.arange(N_STRINGS), frac)
        return points, frac, mask

    def implied_pitch(self, string: np.ndarray | int, point: np.ndarray) -> np.ndarray:
        """Pitch `string` sounds when stopped at `point` (projected onto the string line).

        The vibrating fraction is the projection's distance from the bridge over the string
        length, clipped to [1e-3, 1]: a projection beyond the nut means the open string.
        """
        p = np.asarray(point, dtype=np.float64)
        s = np.broadcast_to(np.asarray(string, dtype=np.int64), p.shape[:-1])
        b = self.bridge[s]
        d = self.nut[s] - b
        frac = ((p - b) * d).sum(-1) / (d * d).sum(-1)
        return self.open_pitch_hz[s] / np.clip(frac, 1e-3, 1.0)

    def distance_to_string(self, points: np.ndarray) -> np.ndarray:
        """(..., 3) points -> (..., 4) distance to each string's nut-bridge segment."""
        p = np.asarray(points, dtype=np.float64)[..., None, :]
        d = self.nut - self.bridge
        t = np.clip(((p - self.bridge) * d).sum(-1) / (d * d).sum(-1), 0.0, 1.0)
        return np.linalg.norm(p - (self.bridge + t[..., None] * d), axis=-1)

    # ---- body placement ------------------------------------------------------------------

    @cached_property
    def body_frame(self) -> BodyFrame:
        """Place the body so that the bridge stands on the top and the tail gut on the saddle.

        The top's crown under the bridge is `bridge_height` below the strings; the tail gut
        keypoint sits `saddle_height` above the top's edge, `saddle_inset` in from the outline's
        lower end. These two conditions fix where the body starts and how much it tilts against
        the strings (the neck angle; the strings approach the top toward the neck).
        """
        u, side, n = self.axis_up, self.axis_side, self.axis_front
        crown = self.string_origin + self.bridge_height * n
        d = self.keypoints[KP_TAIL_GUT] - crown
        du, dn = d @ u, d @ n
        c = self.top_arch_height - self.saddle_height
        m = np.sqrt(max(du * du + dn * dn - c * c, 1e-12))
        tilt = float(np.arctan2(c, -m) - np.arctan2(dn, du))
        long = np.cos(tilt) * u - np.sin(tilt) * n
        back = np.sin(tilt) * u + np.cos(tilt) * n
        bridge_v = float(m + self.saddle_inset)
        origin = crown + self.top_arch_height * back - bridge_v * long
        return BodyFrame(origin, side, long, back, bridge_v, tilt)

    @cached_property
    def _outline_sq(self) -> PchipInterpolator:
        """Half-width squared along the body; PCHIP keeps the bouts' extremes exact and the
        squared form rounds the ends (half-width ~ sqrt of the distance to the end)."""
        half = {"low": self.lower_bout_width / 2, "up": self.upper_bout_width / 2}
        wc = self.c_bout_width / 2
        v, w = [], []
        for frac, kind, t in _OUTLINE:
            wb = half["low" if frac < _WAIST_FRACTION else "up"]
            v.append(frac * self.body_length)
            w.append(t * wb if kind == "bout" else wc + t * (wb - wc))
        return PchipInterpolator(np.array(v), np.array(w) ** 2)

    def body_half_width(self, v: np.ndarray) -> np.ndarray:
        """Outline half-width at distance `v` from the body's lower end along its long axis."""
        v = np.clip(np.asarray(v, dtype=np.float64), 0.0, self.body_length)
        return np.sqrt(np.maximum(self._outline_sq(v), 0.0))

    def _disk_to_body(self, a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Map the unit disk onto the outline: b -> position along the body (disk centre at the
        bridge), a -> across it; the disk's rim is the outline."""
        vb = self.body_frame.bridge_v
        v = np.where(b < 0, vb * (1 + b), vb + (self.body_length - vb) * b)
        den = 1.0 - b * b
        w = self.body_half_width(v)
        with np.errstate(divide="ignore", invalid="ignore"):
            scale = np.where(den > 1e-12, w / np.sqrt(np.maximum(den, 1e-24)), 0.0)
        return a * scale, v

    def _body_v_to_b(self, v: np.ndarray) -> np.ndarray:
        vb = self.body_frame.bridge_v
        v = np.asarray(v, dtype=np.float64)
        return np.where(v < vb, v / vb - 1.0, (v - vb) / (self.body_length - vb))

    def _arch(self, rho_sq: np.ndarray) -> np.ndarray:
        """Arch profile 1 - rho^2: crowned at the bridge, concave everywhere, so that convex
        slabs of the body follow it."""
        return 1.0 - np.clip(rho_sq, 0.0, 1.0)

    def body_surface_local(self, a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, ...]:
        """(x, v, z_top, z_back) of the body at disk coordinates (a, b), a^2 + b^2 <= 1."""
        x, v = self._disk_to_body(a, b)
        h = self._arch(a * a + b * b)
        return x, v, -self.top_arch_height * h, self.rib_height + self.back_arch_height * h

    def body_section_local(self, v: float, n: int = 64) -> np.ndarray:
        """(2n, 3) outline of the body's cross-section at `v` (local x, v, z): top then back."""
        b = float(self._body_v_to_b(v))
        half = np.sqrt(max(1.0 - b * b, 0.0))
        a = np.linspace(-half, half, n)
        x, vv, zt, zb = self.body_surface_local(a, np.full_like(a, b))
        top = np.stack([x, vv, zt], -1)
        back = np.stack([x, vv, zb], -1)[::-1]
        return np.concatenate([top, back])

    def top_surface_z(self, x: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Local z of the top plate's outer surface above (x, v) inside the outline."""
        b = self._body_v_to_b(v)
        w = self.body_half_width(v)
        with np.errstate(divide="ignore", invalid="ignore"):
            a = np.where(w > 0, np.asarray(x) * np.sqrt(np.maximum(1 - b * b, 0)) / w, 0.0)
        return -self.top_arch_height * self._arch(a * a + b * b)


@lru_cache(maxsize=1)
def default_cello() -> CelloGeometry:
    """SPD-GEN's shared cello with its open pitches and typical string gauges."""
    text = resources.files("elgar_phys").joinpath("data/cello_keypoints.json").read_text()
    data = json.loads(text)
    return CelloGeometry(
        keypoints=np.asarray(data["keypoints_m"]),
        open_pitch_hz=np.array([data["open_pitch_hz"][s] for s in STRING_NAMES]),
        string_diameter_m=np.array([data["string_diameter_m"][s] for s in STRING_NAMES]),
    )
