"""Raw SPD motion capture → a motion of the project's body (the average SPD-GEN body) and cello.

1. The captured cello is fitted onto the project's per frame (`capture.align_capture`).
2. Left-hand keypoints keep their place *relative to the strings*: each point keeps its fraction
   along the captured string it is near and its offset from it, carried onto the project's
   strings (whose arched bridge lifts G and D ~7 mm over the capture's flat one), so every
   stop keeps its pitch.
3. Stage 1 (as SPD-GEN): torso, head, arms and legs of the average body fitted to the body
   keypoints (low-passed: marker noise) and the knuckles, root fixed at the body
   configuration's, all frames in one batch; torso and legs kept out of the cello, feet out of
   the floor.
4. Stage 2 (beyond SPD-GEN, which keeps the captured local hand rotations on a refitted wrist
   and so loses the stops): every finger joint of both hands fitted to the captured finger
   keypoints, the left fingertips first, the arms giving way to let them reach; hands kept out
   of the cello, and each left fingertip on the side of the check's touch threshold where the
   capture has it, so that the same fingers stop the same strings.
5. The bow: frog from the fitted right hand (`skeleton.FROG_JOINTS`), pointing through where
   the captured bow crosses its string (toward the captured tip when it is off the strings).

The IK pieces (rotation deltas on a base pose, joint priors, robust smoothness) are the
performer's, from `elgar_phys.physics.ik`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from elgar_phys.capture.keypoints import (
    BOW_FROG,
    BOW_TIP,
    CELLO,
    CONTACT_POINT,
    LEFT_HAND,
    RIGHT_HAND,
    AlignedCapture,
    align_capture,
)
from elgar_phys.check import metrics
from elgar_phys.check.measure import CheckConfig
from elgar_phys.core.threads import torch_threads
from elgar_phys.errors import UsageError
from elgar_phys.geometry import distance, skeleton
from elgar_phys.geometry.bow import BowGeometry
from elgar_phys.geometry.cello import CelloGeometry, default_cello
from elgar_phys.geometry.distance import point_segment_distance_torch
from elgar_phys.geometry.kinematics import BodyModel, FKResult
from elgar_phys.geometry.rotations import axis_angle_to_matrix, matrix_to_axis_angle
from elgar_phys.motion.file import Motion
from elgar_phys.physics import ik
from elgar_phys.synth.seated_pose import authored_pose

JI = skeleton.JOINT_INDEX
MM = 1000.0
NUM_KEYPOINTS = 155
STRINGS_TOP_BOTTOM = slice(142, 150)  # C, G, D, A string, each (top = nut, bottom = bridge)

# COCO-WholeBody body keypoints → SMPL-X joints.
_BODY_MAP = {"left_shoulder": 5, "right_shoulder": 6, "left_elbow": 7, "right_elbow": 8,
             "left_wrist": 9, "right_wrist": 10, "left_knee": 13, "right_knee": 14,
             "left_ankle": 15, "right_ankle": 16}
# Within a 21-point COCO hand: 0 wrist, then 4 points a finger (thumb CMC, MCP, IP, tip;
# the others MCP, PIP, DIP, tip), matched to SMPL-X joints 1, 2, 3 and the fingertip.
_HAND_FINGER_START = {"thumb": 1, "index": 5, "middle": 9, "ring": 13, "pinky": 17}
_TORSO = ("spine1", "spine2", "spine3", "neck", "head")
_ARMS = tuple(f"{s}_{j}" for s in ("left", "right")
              for j in ("collar", "shoulder", "elbow", "wrist"))
_LEGS = tuple(f"{s}_{j}" for s in ("left", "right") for j in ("hip", "knee", "ankle", "foot"))
STAGE1_JOINTS: tuple[int, ...] = tuple(JI[n] for n in _TORSO + _ARMS + _LEGS)
# Stage 2 leaves torso and legs as stage 1 put them: the arms alone bring the hands to reach.
STAGE2_JOINTS: tuple[int, ...] = (tuple(JI[n] for n in _ARMS)
                                  + skeleton.LEFT_HAND_JOINTS + skeleton.RIGHT_HAND_JOINTS)
# Joints whose fit follows marker noise unless held smoother than the arms.
SLOW_JOINTS: tuple[int, ...] = tuple(JI[n] for n in _TORSO + _LEGS)
# FK points: the 55 joints, then the 10 fingertips.
_TIP0 = skeleton.NUM_JOINTS


def _tip_point(side: str, finger: str) -> int:
    return _TIP0 + skeleton.FINGERTIP_NAMES.index(f"{side}_{finger}_tip")


def hand_correspondence(side: str) -> list[tuple[int, int]]:
    """(FK point, capture keypoint) pairs of one hand: wrist, 3 joints and the tip a finger."""
    start = (LEFT_HAND if side == "left" else RIGHT_HAND).start
    pairs = [(JI[f"{side}_wrist"], start)]
    for finger, k0 in _HAND_FINGER_START.items():
        pairs += [(skeleton.finger_joint(side, finger, k), start + k0 + k - 1) for k in (1, 2, 3)]
        pairs.append((_tip_point(side, finger), start + k0 + 3))
    return pairs


@dataclass(frozen=True)
class NormalizeWeights:
    """Target weights (costs in mm²) and regularisers of the two stages."""

    # Stage 1.
    wrist: float = 10.0
    elbow: float = 3.0
    shoulder: float = 1.0
    knuckles: float = 3.0  # hand MCPs: the wrist's orientation
    legs: float = 1.0
    head: float = 0.5
    # Stage 2.
    left_tip: float = 50.0
    left_thumb_tip: float = 5.0  # it stops no string: it yields to the neck
    left_joint: float = 2.0
    right_tip: float = 10.0
    right_joint: float = 3.0
    hand_wrist: float = 3.0
    keep_arm: float = 0.3  # elbows and shoulders near their stage-1 place
    # Both.
    velocity: float = 0.01
    acceleration: float = 1.0
    smooth_scale_mm: float = 5.0
    slow_smooth: float = 30.0  # scale of the smoothness of torso and legs (`SLOW_JOINTS`)
    finger_smooth: float = 0.1  # ... and of the fingers
    prior: float = 1.0
    penetration: float = 50.0  # torso and legs into the cello, feet into the floor (stage 1)
    hand_penetration: float = 1000.0  # hands into the cello (stage 2)
    touch_band: float = 200.0  # left fingertips keep touching / not touching the strings


@dataclass(frozen=True)
class NormalizeConfig:
    body: skeleton.BodyConfig = field(default_factory=skeleton.BodyConfig)
    bow: BowGeometry = field(default_factory=BowGeometry)
    weights: NormalizeWeights = field(default_factory=NormalizeWeights)
    fps: float = 30.0
    stage1_iterations: int = 250
    stage2_iterations: int = 300
    lr: float = 0.03
    lr_final: float = 0.001
    # String-relative transfer: blend of the strings' shifts by softmax over −distance / this.
    string_blend_m: float = 0.005
    # The captured bow counts as on a string within this of it; its crossing then aims the bow
    # when it lies twice `bow_aim_min_m` from the frog or more, blending toward the captured tip
    # below (nearer the frog, the aim is ill-conditioned).
    bow_on_string_m: float = 0.02
    bow_aim_min_m: float = 0.05
    # Marker noise: body keypoints are low-passed (Gaussian, σ in frames) before fitting. The
    # capture's knees, ankles and face jitter most (70-80 % of their velocity power above 3 Hz
    # on the shared sample, where the wrists have under 35 %); wrists and hands are kept as
    # captured, their fast moves are the playing.
    legs_sigma_frames: float = 4.0
    torso_sigma_frames: float = 2.0  # shoulders, ears
    elbow_sigma_frames: float = 1.0
    # Keep legs and hands out of the cello and feet out of the floor (the performer's
    # linearised SDF, warp); off, the fit needs torch alone.
    collisions: bool = True
    sdf_refresh: int = 10
    collision_margin_m: float = 0.001
    # A left fingertip the capture has touching a string (within the check's touch threshold)
    # stays within it, less this band; one it has off the strings stays off, by the band.
    touch_band_m: float = 0.001
    pad_sink_m: float = 0.0015  # pressing fingertip pads may reach this far into the board
    dtype: torch.dtype = torch.float32
    device: str = "cpu"


# ---- input -----------------------------------------------------------------------------------


def load_capture(path: str | Path) -> np.ndarray:
    """A raw SPD keypoint array (T, 155, 3) in mm; `UsageError` on anything unusable."""
    path = Path(path)
    if not path.is_file():
        raise UsageError(f"{path}: no such file")
    if path.suffix.lower() != ".npy":
        raise UsageError(f"{path}: expected a .npy keypoint array (T, {NUM_KEYPOINTS}, 3)")
    try:
        kp = np.load(path, allow_pickle=False)
    except (ValueError, OSError, EOFError) as err:
        raise UsageError(f"{path}: unreadable .npy ({err})") from None
    validate_capture(kp, str(path))
    return np.asarray(kp, dtype=np.float64)


def validate_capture(kp: np.ndarray, name: str = "capture") -> None:
    if not isinstance(kp, np.ndarray) or not np.issubdtype(kp.dtype, np.number):
        raise UsageError(f"{name}: keypoints must be a numeric array")
    if kp.ndim != 3 or kp.shape[1:] != (NUM_KEYPOINTS, 3) or kp.shape[0] < 1:
        raise UsageError(f"{name}: keypoints have shape {kp.shape}, "
                         f"expected (T, {NUM_KEYPOINTS}, 3)")
    strings = kp[:, [CELLO["nut_l"], CELLO["bridge_l"]]].astype(np.float64)
    ok = np.all(np.isfinite(strings), axis=(1, 2)) & np.all(strings != 0, axis=(1, 2))
    if not ok.any():
        raise UsageError(f"{name}: no frame has finite cello keypoints (nut, bridge)")
    length = np.median(np.linalg.norm(strings[ok, 0] - strings[ok, 1], axis=-1))
    if not 300.0 <= length <= 1200.0:
        raise UsageError(f"{name}: a string measures {length:.3g} units; keypoints must be in mm")
    wrists = kp[:, [9, 10]]
    if not np.all(np.isfinite(wrists), axis=(1, 2)).any():
        raise UsageError(f"{name}: no frame has finite wrist keypoints")


# ---- targets ---------------------------------------------------------------------------------


def string_relative_transfer(points: np.ndarray, captured_strings: np.ndarray,
                             geom: CelloGeometry, blend_m: float = 0.005) -> np.ndarray:
    """Carry points (T, N, 3) from the captured strings (T, 4, 2, 3: nut, bridge) onto `geom`'s.

    Each captured string's point at the same fraction from the bridge moves to the project
    string's point at that fraction; a point moves with the strings near it (softmax over
    −distance / `blend_m`), so a fingertip on a string keeps its fraction (its pitch) and its
    offset from the string. Frames without captured strings are left as they are.
    """
    p = np.asarray(points, dtype=np.float64)
    nut_c, bridge_c = captured_strings[:, None, :, 0], captured_strings[:, None, :, 1]
    u = distance.point_segment_param(p[:, :, None], bridge_c, nut_c)  # (T, N, 4)
    on_c = bridge_c + u[..., None] * (nut_c - bridge_c)
    on_p = geom.bridge + u[..., None] * (geom.nut - geom.bridge)
    dist = np.linalg.norm(p[:, :, None] - on_c, axis=-1)
    dist = np.where(np.isfinite(dist), dist, np.inf)
    with np.errstate(invalid="ignore"):
        logits = -(dist - dist.min(-1, keepdims=True)) / blend_m
        w = np.exp(logits)
        w /= w.sum(-1, keepdims=True)
        shift = (w[..., None] * (on_p - on_c)).sum(2)
    return np.where(np.isfinite(shift), p + shift, p)


def lowpass(points: np.ndarray, sigma_frames: float) -> np.ndarray:
    """Gaussian low-pass of (T, ..., 3) along time that skips NaN samples (normalised
    convolution); a frame with no finite sample within reach stays NaN."""
    from scipy.ndimage import gaussian_filter1d

    p = np.asarray(points, dtype=np.float64)
    if sigma_frames <= 0:
        return p.copy()
    ok = np.isfinite(p)
    num = gaussian_filter1d(np.where(ok, p, 0.0), sigma_frames, axis=0, mode="nearest")
    den = gaussian_filter1d(ok.astype(np.float64), sigma_frames, axis=0, mode="nearest")
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(den > 1e-3, num / den, np.nan)


@dataclass
class CaptureTargets:
    """Keypoint targets in the instrument frame (metres), NaN where missing."""

    keypoints: np.ndarray  # (T, 155, 3) aligned, left hand string-relative
    residual_m: np.ndarray  # (T,) Kabsch RMS
    fps: float

    @property
    def num_frames(self) -> int:
        return len(self.keypoints)


def capture_targets(kp_mm: np.ndarray, geom: CelloGeometry | None = None,
                    config: NormalizeConfig | None = None) -> CaptureTargets:
    """Aligned keypoints, body points low-passed, left hand carried onto the strings."""
    geom, cfg = geom or default_cello(), config or NormalizeConfig()
    aligned: AlignedCapture = align_capture(kp_mm, geom, cfg.fps)
    kp = aligned.keypoints.copy()
    for idx, sigma in (([13, 14, 15, 16], cfg.legs_sigma_frames),
                       ([3, 4, 5, 6], cfg.torso_sigma_frames), ([7, 8], cfg.elbow_sigma_frames)):
        kp[:, idx] = lowpass(kp[:, idx], sigma)
    strings = kp[:, STRINGS_TOP_BOTTOM].reshape(-1, 4, 2, 3)
    left = list(range(LEFT_HAND.start, LEFT_HAND.stop)) + [CONTACT_POINT]
    kp[:, left] = string_relative_transfer(kp[:, left], strings, geom, cfg.string_blend_m)
    return CaptureTargets(kp, aligned.residual_m, cfg.fps)


def _stage1_pairs(w: NormalizeWeights) -> list[tuple[int, int, float]]:
    pairs = []
    for joint, k in _BODY_MAP.items():
        part = joint.split("_")[1]
        weight = {"shoulder": w.shoulder, "elbow": w.elbow, "wrist": w.wrist}.get(part, w.legs)
        pairs.append((JI[joint], k, weight))
    for side in ("left", "right"):
        start = (LEFT_HAND if side == "left" else RIGHT_HAND).start
        for finger in ("index", "middle", "ring", "pinky"):
            pairs.append((skeleton.finger_joint(side, finger, 1),
                          start + _HAND_FINGER_START[finger], w.knuckles))
    return pairs


def _stage2_pairs(w: NormalizeWeights) -> list[tuple[int, int, float]]:
    pairs = []
    for side in ("left", "right"):
        tip_w = w.left_tip if side == "left" else w.right_tip
        joint_w = w.left_joint if side == "left" else w.right_joint
        for point, k in hand_correspondence(side):
            is_tip = point >= _TIP0
            is_wrist = point == JI[f"{side}_wrist"]
            weight = tip_w if is_tip else w.hand_wrist if is_wrist else joint_w
            if side == "left" and point == _tip_point("left", "thumb"):
                weight = w.left_thumb_tip
            pairs.append((point, k, weight))
    return pairs


# ---- the solve -------------------------------------------------------------------------------


@dataclass
class NormalizeResult:
    motion: Motion
    seconds: dict[str, float]
    # Median distance (mm) of fitted points to their captured targets, per group.
    residual_mm: dict[str, float]


class _Fit:
    """One IK stage: rotation deltas of `joints` over all frames against point targets."""

    def __init__(self, model: BodyModel, base: torch.Tensor, trans: torch.Tensor,
                 joints: tuple[int, ...], targets: torch.Tensor, point_index: list[int],
                 weight: torch.Tensor, cfg: NormalizeConfig):
        self.model, self.base, self.trans, self.joints = model, base, trans, joints
        self.targets, self.index, self.weight, self.cfg = targets, point_index, weight, cfg

    def points(self, local: torch.Tensor) -> tuple[FKResult, torch.Tensor]:
        fk = self.model(local, self.trans)
        return fk, torch.cat([fk.joints, fk.fingertips], -2)

    def run(self, iterations: int, extra: tuple = ()) -> torch.Tensor:
        """Local rotations (T, 55, 3, 3) after `iterations` Adam steps; `extra` cost terms are
        called with (fk, points, step)."""
        cfg, w = self.cfg, self.cfg.weights
        T = self.base.shape[0]
        like = dict(dtype=cfg.dtype, device=self.base.device)
        delta = ik.identity_6d((T, len(self.joints)), cfg.dtype).to(**like).requires_grad_(True)
        opt = torch.optim.Adam([delta], lr=cfg.lr)
        sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, max(iterations, 1), cfg.lr_final)
        rest = self.model.joints_rest_np
        # Smoothness as the performer's: fingers may move faster than the arms, torso and legs
        # are held slower (their keypoints are the noisiest).
        hand = set(skeleton.LEFT_HAND_JOINTS + skeleton.RIGHT_HAND_JOINTS)
        finger_pts = torch.zeros(_TIP0 + len(skeleton.FINGERTIP_NAMES), dtype=torch.bool)
        finger_pts[list(hand)] = True
        finger_pts[_TIP0:] = True
        finger_pts = finger_pts.to(self.base.device)
        groups = [([j for j in self.joints if j in SLOW_JOINTS], w.slow_smooth),
                  ([j for j in self.joints if j in hand], w.finger_smooth),
                  ([j for j in self.joints if j not in hand and j not in SLOW_JOINTS], 1.0)]
        groups = [(j, scale) for j, scale in groups if j]

        def smoothness(x: torch.Tensor, scale: float) -> torch.Tensor:
            return scale * ik.smooth(x, w.velocity, w.acceleration, w.smooth_scale_mm)

        for it in range(iterations):
            opt.zero_grad()
            local = ik.apply_deltas(self.base, delta, self.joints)
            fk, pts = self.points(local)
            err = ((pts[:, self.index] - self.targets) * MM) ** 2
            cost = (self.weight * err.sum(-1)).sum()
            cost = cost + smoothness(pts[:, ~finger_pts] * MM, 1.0)
            cost = cost + smoothness(pts[:, finger_pts] * MM, w.finger_smooth)
            for joints, scale in groups:
                cost = cost + smoothness(local[:, joints] * 100.0, scale)
            cost = cost + w.prior * ik.joint_prior_cost(self.base, local, self.joints, rest)
            for term in extra:
                cost = cost + term(fk, pts, it)
            cost.backward()
            opt.step()
            sched.step()
        with torch.no_grad():
            return ik.apply_deltas(self.base, delta, self.joints)


class _Penetration:
    """Body samples (capsules passing `keep`) against the cello, through the performer's
    linearised SDF; the four left fingertip pads may sink a little (they press the strings)."""

    def __init__(self, model: BodyModel, geom: CelloGeometry, cfg: NormalizeConfig, keep,
                 weight: float):
        self.samples = ik.BodySamples.of(model.joints_rest_np, keep)
        like = dict(dtype=cfg.dtype, device=model.device)
        self.radius = torch.as_tensor(self.samples.radius, **like)
        pads = self.samples.mask(lambda n: n in {f"left_{f}3" for f in
                                                 ("index", "middle", "ring", "pinky")})
        self.margin = torch.as_tensor(np.where(pads, -cfg.pad_sink_m, cfg.collision_margin_m),
                                      **like)
        reach = float(self.samples.radius.max()) + 0.05
        self.sdf = ik.LinearizedSDF.cello(geom, reach)
        self.cfg, self.weight = cfg, weight

    def __call__(self, fk: FKResult, pts: torch.Tensor, it: int) -> torch.Tensor:
        world = self.samples.world(fk)
        dist = self.sdf(world, refresh=it % self.cfg.sdf_refresh == 0)
        return self.weight * ik.hinge_mm(dist - self.radius - self.margin).sum()


class _TouchBand:
    """Left fingertips on the same side of the touch threshold of each string as captured: the
    fingers that touch a string (and so set the pitch it sounds) stay the same when the hand
    must give way."""

    def __init__(self, geom: CelloGeometry, captured_tips: np.ndarray, cfg: NormalizeConfig):
        like = dict(dtype=cfg.dtype, device=cfg.device)
        touch = CheckConfig().touch_threshold_m
        d = geom.distance_to_string(np.nan_to_num(captured_tips, nan=1.0))  # (T, 5, 4)
        ok = np.all(np.isfinite(captured_tips), axis=-1)[..., None]
        on = ok & (d <= touch)
        self.on = torch.as_tensor(on, **like)
        self.off = torch.as_tensor(ok & ~on, **like)
        self.hi = torch.as_tensor(np.maximum(d, touch - cfg.touch_band_m), **like)
        self.lo = torch.as_tensor(np.minimum(d, touch + cfg.touch_band_m), **like)
        self.nut = torch.as_tensor(np.array(geom.nut), **like)
        self.bridge = torch.as_tensor(np.array(geom.bridge), **like)
        self.index = [_tip_point("left", f) for f in _HAND_FINGER_START]
        self.weight = cfg.weights.touch_band

    def __call__(self, fk: FKResult, pts: torch.Tensor, it: int) -> torch.Tensor:
        d = point_segment_distance_torch(pts[:, self.index, None], self.nut, self.bridge)
        return self.weight * ((ik.hinge_mm(self.hi - d) * self.on).sum()
                              + (ik.hinge_mm(d - self.lo) * self.off).sum())


class _FloorCost:
    """Foot capsules above the floor (z = 0)."""

    def __init__(self, model: BodyModel, cfg: NormalizeConfig):
        self.samples = ik.BodySamples.of(model.joints_rest_np, lambda n, g: g == "foot")
        self.radius = torch.as_tensor(self.samples.radius, dtype=cfg.dtype, device=model.device)
        self.weight = cfg.weights.penetration

    def __call__(self, fk: FKResult, pts: torch.Tensor, it: int) -> torch.Tensor:
        z = self.samples.world(fk)[..., 2]
        return self.weight * ik.hinge_mm(z - self.radius).sum()


def _target_tensors(kp: np.ndarray, pairs: list[tuple[int, int, float]], cfg: NormalizeConfig
                    ) -> tuple[torch.Tensor, list[int], torch.Tensor]:
    like = dict(dtype=cfg.dtype, device=cfg.device)
    tgt = kp[:, [k for _, k, _ in pairs]]
    ok = np.all(np.isfinite(tgt), axis=-1)
    weight = np.where(ok, np.array([w for _, _, w in pairs])[None], 0.0)
    return (torch.as_tensor(np.nan_to_num(tgt), **like), [p for p, _, _ in pairs],
            torch.as_tensor(weight, **like))


def _bow_direction(frog: np.ndarray, cap_frog: np.ndarray, cap_tip: np.ndarray,
                   geom: CelloGeometry, bow: BowGeometry, cfg: NormalizeConfig) -> np.ndarray:
    """(T, 3) unit frog→tip: through where the captured bow line crosses its string, the hair
    resting on that string; toward the captured tip where the bow is off the strings."""
    string, dist = metrics.bow_string(cap_frog, cap_tip, geom.nut, geom.bridge,
                                      cfg.bow_on_string_m)
    s = np.maximum(string, 0)
    _, t = distance.segment_segment_params(cap_frog, cap_tip, geom.nut[s], geom.bridge[s])
    crossing = geom.nut[s] + t[:, None] * (geom.bridge[s] - geom.nut[s])
    # The hair lies on the string's bow side (−axis_front), not through its axis.
    crossing = crossing - (geom.string_radius[s] + bow.hair_thickness / 2)[:, None] \
        * geom.axis_front
    to_tip = cap_tip - frog
    to_cross = crossing - frog
    reach = np.linalg.norm(to_cross, axis=-1)
    aim = np.clip((reach - cfg.bow_aim_min_m) / cfg.bow_aim_min_m, 0.0, 1.0) * (string >= 0)
    unit = lambda v: v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-9)  # noqa: E731
    d = unit(aim[:, None] * unit(to_cross) + (1 - aim[:, None]) * unit(to_tip))
    bad = ~np.all(np.isfinite(d), axis=-1)
    if bad.all():
        return np.tile(geom.axis_side, (len(d), 1))
    if bad.any():  # hold the nearest valid direction
        good = np.flatnonzero(~bad)
        d[bad] = d[good[np.abs(good[None] - np.flatnonzero(bad)[:, None]).argmin(1)]]
    return d


def _contacts(kp: np.ndarray, geom: CelloGeometry) -> tuple[np.ndarray, np.ndarray]:
    """The capture's audio-derived contact point as (string, vibrating fraction), −1 / 1 where
    there is none."""
    c = kp[:, CONTACT_POINT]
    ok = np.all(np.isfinite(c), axis=-1)
    d = geom.distance_to_string(np.nan_to_num(c))
    string = np.where(ok, d.argmin(-1), -1)
    s = np.maximum(string, 0)
    frac = distance.point_segment_param(np.nan_to_num(c), geom.bridge[s], geom.nut[s])
    return string.astype(np.int64), np.where(ok, np.clip(frac, 1e-3, 1.0), 1.0)


def normalize_capture(kp_mm: np.ndarray, config: NormalizeConfig | None = None,
                      f0: np.ndarray | None = None, audio_sha256: str | None = None
                      ) -> NormalizeResult:
    """Raw keypoints (T, 155, 3) mm → `NormalizeResult` (motion of the configured body)."""
    cfg = config or NormalizeConfig()
    validate_capture(np.asarray(kp_mm))
    threads = 1 if torch.device(cfg.device).type == "cpu" else torch.get_num_threads()
    with ik.flush_subnormals(), torch_threads(threads):
        return _normalize(np.asarray(kp_mm, dtype=np.float64), cfg, f0, audio_sha256)


def _normalize(kp_mm: np.ndarray, cfg: NormalizeConfig, f0: np.ndarray | None,
               audio_sha256: str | None) -> NormalizeResult:
    seconds: dict[str, float] = {}
    start = time.perf_counter()
    geom = default_cello()
    tg = capture_targets(kp_mm, geom, cfg)
    kp = tg.keypoints
    seconds["align"] = time.perf_counter() - start
    T = tg.num_frames
    like = dict(dtype=cfg.dtype, device=cfg.device)
    body = cfg.body
    model = BodyModel.from_betas(np.asarray(body.betas), bow=cfg.bow, **like)
    base = axis_angle_to_matrix(torch.as_tensor(authored_pose(body), **like))
    base = base.expand(T, -1, -1, -1).contiguous()
    trans = torch.as_tensor(body.trans, **like).expand(T, 3)

    t0 = time.perf_counter()
    w = cfg.weights
    pairs1 = _stage1_pairs(w)
    targets1, index1, weight1 = _target_tensors(kp, pairs1, cfg)
    # The head: its joint between the ears.
    ears = np.nanmean(kp[:, [3, 4]], axis=1)
    head_ok = torch.as_tensor(np.all(np.isfinite(ears), -1), **like) * w.head
    ears_t = torch.as_tensor(np.nan_to_num(ears), **like)
    head = JI["head"]

    def head_cost(fk: FKResult, pts: torch.Tensor, it: int) -> torch.Tensor:
        return (head_ok * (((pts[:, head] - ears_t) * MM) ** 2).sum(-1)).sum()

    fit1 = _Fit(model, base, trans, STAGE1_JOINTS, targets1, index1, weight1, cfg)
    stage1_terms: tuple = (head_cost,)
    if cfg.collisions:
        # The pelvis is fixed: the spine and the legs can give way.
        legs = _Penetration(model, geom, cfg, lambda n, g: g in ("leg", "torso") and
                            n != "pelvis", w.penetration)
        stage1_terms += (legs, _FloorCost(model, cfg))
    local1 = fit1.run(cfg.stage1_iterations, stage1_terms)
    seconds["stage1"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    with torch.no_grad():
        _, pts1 = fit1.points(local1)
    keep = [JI[f"{s}_{j}"] for s in ("left", "right") for j in ("elbow", "shoulder")]
    keep_t = pts1[:, keep]

    def keep_cost(fk: FKResult, pts: torch.Tensor, it: int) -> torch.Tensor:
        return w.keep_arm * (((pts[:, keep] - keep_t) * MM) ** 2).sum()

    pairs2 = _stage2_pairs(w)
    targets2, index2, weight2 = _target_tensors(kp, pairs2, cfg)
    fit2 = _Fit(model, local1, trans, STAGE2_JOINTS, targets2, index2, weight2, cfg)
    left_tips = kp[:, [k for p, k in hand_correspondence("left") if p >= _TIP0]]
    stage2_terms: tuple = (keep_cost, _TouchBand(geom, left_tips, cfg))
    if cfg.collisions:
        stage2_terms += (_Penetration(model, geom, cfg, lambda n, g: g == "hand",
                                      w.hand_penetration),)
    local2 = fit2.run(cfg.stage2_iterations, stage2_terms)
    seconds["stage2"] = time.perf_counter() - t0

    with torch.no_grad():
        fk = model(local2, trans)
        pts = torch.cat([fk.joints, fk.fingertips], -2).double().cpu().numpy()
        poses = matrix_to_axis_angle(local2.double()).reshape(T, -1).cpu().numpy()
    poses[:, :3] = body.root_orient
    frog = fk.frog.double().cpu().numpy()
    bow_dir = _bow_direction(frog, kp[:, BOW_FROG], kp[:, BOW_TIP], geom, cfg.bow, cfg)
    string, frac = _contacts(kp, geom)
    motion = Motion(poses=poses, trans=np.tile(np.asarray(body.trans), (T, 1)),
                    betas=np.asarray(body.betas), fps=cfg.fps, bow_dir=bow_dir, f0=f0,
                    contact_string=string, contact_fraction=frac, audio_sha256=audio_sha256)
    seconds["total"] = time.perf_counter() - start
    return NormalizeResult(motion, seconds, _residuals(pts, kp))


def _residuals(pts: np.ndarray, kp: np.ndarray) -> dict[str, float]:
    groups = {
        "left fingertips": [(p, k) for p, k in hand_correspondence("left") if p >= _TIP0],
        "left finger joints": [(p, k) for p, k in hand_correspondence("left")[1:] if p < _TIP0],
        "right fingertips": [(p, k) for p, k in hand_correspondence("right") if p >= _TIP0],
        "wrists": [(JI["left_wrist"], 9), (JI["right_wrist"], 10)],
        "elbows": [(JI["left_elbow"], 7), (JI["right_elbow"], 8)],
        "shoulders": [(JI["left_shoulder"], 5), (JI["right_shoulder"], 6)],
        "knees, ankles": [(JI[n], k) for n, k in _BODY_MAP.items() if "knee" in n or "ankle" in n],
    }
    out = {}
    for name, pk in groups.items():
        d = np.linalg.norm(pts[:, [p for p, _ in pk]] - kp[:, [k for _, k in pk]], axis=-1)
        out[name] = float(np.nanmedian(d) * MM)
    return out
