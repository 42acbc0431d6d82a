"""A seated cellist's rest pose: authored joint angles refined by IK against chair, floor and cello.

The root orientation and translation stay `BodyConfig`'s, so every synthetic motion shares the
model's fixed root; only joint angles move. The refinement is built from the IK pieces of
`elgar_phys.physics.ik` (sample points on the collision capsules, a linearised cello SDF,
rotation deltas on a base pose), as the performer's batched IK is.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
import torch

from elgar_phys.core.cache import CacheMissError, cached_arrays, have_warp, source_key
from elgar_phys.geometry import skeleton
from elgar_phys.geometry.cello import CelloGeometry, default_cello
from elgar_phys.geometry.kinematics import BodyModel, FKResult
from elgar_phys.geometry.rotations import axis_angle_to_matrix, matrix_to_axis_angle
from elgar_phys.physics import ik
from elgar_phys.scene.mjcf import ChairConfig

JI = skeleton.JOINT_INDEX
# What the cello's meshes are made from (keys of cached arrays derived from them).
_CELLO_SOURCES = ("elgar_phys.geometry.cello", "elgar_phys.geometry.cello_mesh")
_CELLO_DATA = ("data/cello_keypoints.json",)

# Hand-authored seated pose, axis-angle (rad) in each joint's parent frame (SMPL-X canonical
# axes: +X the subject's left, +Y up, +Z forward). Sign conventions: hip flexion −X, knee
# flexion +X, spine flexion +X; left elbow flexion −Y, right +Y; finger curl −Z on the left
# hand, +Z on the right. The IK below only refines these.
_BODY_POSE: dict[str, tuple[float, float, float]] = {
    "left_hip": (-1.20, 0.10, 0.40),
    "right_hip": (-1.20, -0.10, -0.40),
    "left_knee": (1.45, 0.0, 0.0),
    "right_knee": (1.45, 0.0, 0.0),
    "left_ankle": (0.10, 0.0, -0.05),
    "right_ankle": (0.10, 0.0, 0.05),
    "spine1": (0.55, 0.0, 0.0),
    "spine2": (0.20, 0.0, 0.0),
    "spine3": (0.15, 0.0, 0.0),
    "neck": (0.10, 0.0, 0.0),
    "head": (0.30, 0.25, 0.0),
    "left_collar": (-0.05, 0.05, -0.15),
    "right_collar": (0.05, 0.10, 0.0),
    "left_shoulder": (-0.15, -0.80, -0.40),
    "right_shoulder": (0.0, 0.55, 0.55),
    "left_elbow": (-0.50, -1.85, -0.50),
    "right_elbow": (0.30, 0.90, -0.15),
    "left_wrist": (-0.25, 0.0, 0.25),
    "right_wrist": (0.35, -0.35, -0.05),
}
# Finger curl (MCP, PIP, DIP) in rad: a rounded left hand above the strings, a bow hold on the
# right (pinky curved on top of the stick, the others draped over it).
_LEFT_CURL = {"index": (0.55, 0.85, 0.40), "middle": (0.60, 0.90, 0.40),
              "ring": (0.60, 0.90, 0.40), "pinky": (0.50, 0.80, 0.40)}
_RIGHT_CURL = {"index": (0.50, 0.90, 0.35), "middle": (0.70, 1.05, 0.35),
               "ring": (0.75, 1.05, 0.35), "pinky": (0.60, 1.20, 0.50)}
_THUMB_POSE = {"left": ((0.30, 0.35, -0.20), (0.0, 0.0, -0.30), (0.0, 0.0, -0.25)),
               "right": ((0.30, -0.35, 0.40), (0.0, 0.0, 0.45), (0.0, 0.0, 0.35))}


def authored_pose(body: skeleton.BodyConfig | None = None) -> np.ndarray:
    """(55, 3) axis-angle of the hand-authored seated pose, root from `body`."""
    body = body or skeleton.BodyConfig()
    pose = np.zeros((skeleton.NUM_JOINTS, 3))
    pose[0] = body.root_orient
    for name, aa in _BODY_POSE.items():
        pose[JI[name]] = aa
    for side, curls, sign in (("left", _LEFT_CURL, -1.0), ("right", _RIGHT_CURL, 1.0)):
        for finger, curl in curls.items():
            for k, angle in enumerate(curl, start=1):
                pose[skeleton.finger_joint(side, finger, k)] = (0.0, 0.0, sign * angle)
        for k, aa in enumerate(_THUMB_POSE[side], start=1):
            pose[skeleton.finger_joint(side, "thumb", k)] = aa
    return pose


# ---- targets shared with the performer ------------------------------------------------------


def left_knuckles(geom: CelloGeometry, string: np.ndarray | int, index_semitones: np.ndarray,
                  side_m: float, lift_m: float) -> np.ndarray:
    """(..., 3) target of the left knuckles' centre for a hand on `string` whose index finger
    stands at `index_semitones`: `side_m` beyond that string toward the A side, `lift_m` above
    the strings, level with the middle of the four fingertips. The hand moves across with the
    string, as a cellist's elbow rises for the lower strings."""
    s = np.asarray(index_semitones, dtype=np.float64) + 1.5
    on = geom.stop_point(string, 2.0 ** (-s / 12.0))
    return on + side_m * geom.axis_side - lift_m * geom.axis_front


@lru_cache(maxsize=2)
def neck_back_profile(geom: CelloGeometry | None = None, n: int = 40
                      ) -> tuple[np.ndarray, np.ndarray]:
    """(fractions (n,), points (n, 3)): the back of the neck behind the G-D midline.

    Marches along +axis_front from the strings through fingerboard and neck and keeps the exit
    point; fractions run from the neck's heel to the nut. The default cello's profile comes
    from the cache (`synth.cache`) where warp is missing.
    """
    if geom is None or geom is default_cello():
        key = source_key(_CELLO_SOURCES + ("elgar_phys.synth.seated_pose",), _CELLO_DATA, str(n))
        arrays = cached_arrays("neck_back_profile", key, lambda: dict(zip(
            ("fractions", "points"), _march_neck_back(default_cello(), n), strict=True)))
        return arrays["fractions"], arrays["points"]
    return _march_neck_back(geom, n)


def _march_neck_back(geom: CelloGeometry, n: int) -> tuple[np.ndarray, np.ndarray]:
    _require_warp("the neck profile")
    from elgar_phys.geometry.cello_mesh import cello_meshes
    from elgar_phys.scene.kernels import MeshSDF

    meshes = cello_meshes(geom)
    sdf = MeshSDF.from_trimesh(meshes["neck"], meshes["fingerboard"], max_dist=0.1)
    neck_u = (meshes["neck"].vertices - geom.string_origin) @ geom.axis_up
    bridge_u = (0.5 * (geom.bridge[1] + geom.bridge[2]) - geom.string_origin) @ geom.axis_up
    nut_u = (0.5 * (geom.nut[1] + geom.nut[2]) - geom.string_origin) @ geom.axis_up
    f_heel = (neck_u.min() + 0.02 - bridge_u) / (nut_u - bridge_u)
    fracs = np.linspace(f_heel, 0.97, n)
    depth = np.linspace(0.0, 0.08, 161)
    pts = []
    for f in fracs:
        mid = 0.5 * (geom.stop_point(1, f) + geom.stop_point(2, f))
        line = mid + depth[:, None] * geom.axis_front
        inside = np.asarray(sdf.signed_distance(line).sdf) < 0
        last = int(np.flatnonzero(inside).max()) if inside.any() else 0
        pts.append(line[min(last + 1, len(depth) - 1)])
    return fracs, np.array(pts)


# ---- the rest pose ---------------------------------------------------------------------------


@dataclass(frozen=True)
class SeatedPoseConfig:
    """Where the seated performer puts feet, knees, torso and hands; IK settings."""

    body: skeleton.BodyConfig = field(default_factory=skeleton.BodyConfig)
    chair: ChairConfig = field(default_factory=ChairConfig)
    # Feet either side of the cello's lower bout, toes turned out (deg from straight ahead).
    left_ankle_xy: tuple[float, float] = (0.30, 0.38)
    right_ankle_xy: tuple[float, float] = (-0.33, 0.36)
    foot_splay_deg: float = 18.0
    knee_flexion_deg: float = 85.0
    knee_clearance_m: float = 0.004  # legs against the cello body
    seat_sink_m: float = 0.01  # thighs may press this far into the cushion-less seat
    torso_lean_deg: float = 12.0  # the chest's up axis, forward of vertical
    head_pitch_deg: float = 22.0  # gaze below the horizontal
    head_yaw_deg: float = 18.0  # gaze toward the left hand
    # Left hand in first position over the D string, fingers `hover_m` above it.
    hand_string: int = 2
    index_semitones: float = 2.0
    hover_m: float = 0.012
    # The arm comes from the A-string side: the knuckles (MCP joints) centre this far beyond
    # the played string (toward the player's left) and this far above the string plane (bow
    # side), so that the fingers arch over the fingerboard onto the string.
    knuckle_side_m: float = 0.034
    knuckle_lift_m: float = 0.015
    # Right hand holding the bow on the D string at `bow_position` of the hair.
    bow_position: float = 0.35
    sounding_point_m: float = 0.05
    iterations: int = 400
    lr: float = 0.02
    sdf_refresh: int = 10


@dataclass(frozen=True)
class SeatedPose:
    pose: np.ndarray  # (55, 3) axis-angle
    trans: np.ndarray  # (3,)


_FINGER_ORDER = ("index", "middle", "ring", "pinky")
_FLOOR_W, _SDF_W, _TARGET_W = 20.0, 10.0, 0.5


def _direction_cost(v: torch.Tensor, target: np.ndarray) -> torch.Tensor:
    t = torch.as_tensor(target / np.linalg.norm(target), dtype=v.dtype)
    return 1.0 - (v / v.norm(dim=-1, keepdim=True) * t).sum(-1)


def _world_dir(yaw_deg: float, pitch_deg: float) -> np.ndarray:
    """Unit vector for a gaze/lean: 0, 0 = straight ahead (−y); yaw to the left (+x)."""
    y, p = np.radians(yaw_deg), np.radians(pitch_deg)
    return np.array([np.sin(y) * np.cos(p), -np.cos(y) * np.cos(p), -np.sin(p)])


class _RestObjective:
    def __init__(self, cfg: SeatedPoseConfig, model: BodyModel, geom: CelloGeometry):
        self.cfg, self.model, self.geom = cfg, model, geom
        J = model.joints_rest_np
        self.samples = ik.BodySamples.of(J, lambda n, g: True)
        lab = self.samples.label
        self.is_seat = np.array([n in ("pelvis", "left_thigh", "right_thigh") for n in lab])
        self.is_leg = np.array([n.endswith(("thigh", "shin", "foot")) for n in lab])
        caps, _ = skeleton.collision_shapes(J)
        self.feet = [c for c in caps if c.group == "foot"]
        self.sdf = ik.LinearizedSDF.cello(geom)
        self._targets()

    def _targets(self) -> None:
        cfg, g = self.cfg, self.geom
        s, front = cfg.hand_string, g.axis_front
        semis = cfg.index_semitones + np.arange(len(_FINGER_ORDER))
        self.left_tips = (g.stop_point(s, 2.0 ** (-semis / 12.0))
                          - (g.string_radius[s] + cfg.hover_m) * front)
        self.knuckles = left_knuckles(g, s, np.asarray(cfg.index_semitones), cfg.knuckle_side_m,
                                      cfg.knuckle_lift_m)
        fr, back = neck_back_profile(g)
        f_thumb = 2.0 ** (-(cfg.index_semitones + 1.0) / 12.0)
        self.thumb = np.array([np.interp(f_thumb, fr, back[:, i]) for i in range(3)])
        contact = (g.bridge[s] + cfg.sounding_point_m * g.string_direction[s]
                   - g.string_radius[s] * front)
        self.bow_dir = g.axis_side
        self.frog = contact - cfg.bow_position * self.model.bow.length * self.bow_dir
        self.palm_normal = front - 0.6 * g.axis_up

    def __call__(self, fk: FKResult, refresh: bool) -> torch.Tensor:
        pts = self.samples.world(fk)[0]
        rad = torch.as_tensor(self.samples.radius, dtype=pts.dtype)
        dist = self.sdf(pts, refresh)
        clear = torch.where(torch.as_tensor(self.is_leg), self.cfg.knee_clearance_m, 0.0)
        cost = _SDF_W * ik.hinge_mm(dist - rad - clear).sum()
        return (cost + self._legs(fk) + self._seat(pts, rad) + self._torso(fk)
                + self._hands(fk))

    def _legs(self, fk: FKResult) -> torch.Tensor:
        """Feet flat (both ends of each sole a capsule radius above the floor), placed and
        turned out as configured; knees bent to the configured angle."""
        cfg, P, R = self.cfg, fk.joints[0], fk.rotations[0]
        cost = P.new_zeros(())
        for cap, ankle_xy in zip(self.feet, (cfg.left_ankle_xy, cfg.right_ankle_xy),
                                 strict=True):
            j = cap.body
            ends = P[j] + torch.stack([R[j] @ torch.as_tensor(e, dtype=P.dtype)
                                       for e in (cap.start, cap.end)])
            cost = cost + _FLOOR_W * (((ends[:, 2] - cap.radius) * 1000.0) ** 2).sum()
            cost = cost + 0.05 * (((P[j, :2] - torch.as_tensor(ankle_xy, dtype=P.dtype))
                                   * 1000.0) ** 2).sum()
            side = 1.0 if cap.name.startswith("left") else -1.0
            toe = _world_dir(side * cfg.foot_splay_deg, 0.0)
            cost = cost + 200.0 * _direction_cost(ends[1] - ends[0], toe)
        for s in ("left", "right"):
            hip, knee, ankle = (P[JI[f"{s}_{n}"]] for n in ("hip", "knee", "ankle"))
            a, b = knee - hip, ankle - knee
            cos = (a * b).sum() / (a.norm() * b.norm())
            cost = cost + 2000.0 * (cos - np.cos(np.radians(cfg.knee_flexion_deg))) ** 2
        return cost

    def _seat(self, pts: torch.Tensor, rad: torch.Tensor) -> torch.Tensor:
        """Pelvis and thighs over the seat's footprint rest on it, sinking at most a little."""
        cfg, ch = self.cfg, self.cfg.chair
        over = ((pts[:, 0] - ch.seat_center[0]).abs() <= ch.seat_half[0]) & (
            (pts[:, 1] - ch.seat_center[1]).abs() <= ch.seat_half[1])
        bottom = pts[:, 2] - rad - (ch.seat_height - cfg.seat_sink_m)
        return (ik.hinge_mm(bottom) * (over & torch.as_tensor(self.is_seat))).sum()

    def _torso(self, fk: FKResult) -> torch.Tensor:
        cfg, P, R = self.cfg, fk.joints[0], fk.rotations[0]
        # The chest's up axis (canonical +Y of spine3), leaning forward by the configured angle.
        chest_up = R[JI["spine3"]] @ torch.tensor([0.0, 1.0, 0.0], dtype=P.dtype)
        cost = 1000.0 * _direction_cost(chest_up, _world_dir(0.0, cfg.torso_lean_deg - 90.0))
        gaze = R[JI["head"]] @ torch.tensor([0.0, 0.0, 1.0], dtype=P.dtype)
        return cost + 100.0 * _direction_cost(gaze, _world_dir(cfg.head_yaw_deg,
                                                               cfg.head_pitch_deg))

    def _hands(self, fk: FKResult) -> torch.Tensor:
        """Left fingers hovering in first position, knuckles beside the A string, thumb behind
        the neck; the right hand holding the bow across the strings."""
        P, R, tips = fk.joints[0], fk.rotations[0], fk.fingertips[0]

        def sq(x: torch.Tensor, target: np.ndarray) -> torch.Tensor:
            return (((x - torch.as_tensor(target, dtype=P.dtype)) * 1000.0) ** 2).sum()

        order = [skeleton.FINGERTIP_NAMES.index(f"left_{f}_tip") for f in _FINGER_ORDER]
        mcp = P[[skeleton.finger_joint("left", f, 1) for f in _FINGER_ORDER]]
        thumb = tips[skeleton.FINGERTIP_NAMES.index("left_thumb_tip")]
        cost = _TARGET_W * (sq(tips[order], self.left_tips) + sq(mcp.mean(0), self.knuckles)
                            + 0.2 * sq(thumb, self.thumb) + sq(fk.frog[0], self.frog))
        cost = cost + 100.0 * _direction_cost(mcp[0] - mcp[3], self.geom.axis_up)
        across = P[JI["right_index1"]] - P[JI["right_pinky1"]]
        cost = cost + 100.0 * _direction_cost(across, self.bow_dir)
        palm = R[JI["right_wrist"]] @ torch.tensor([0.0, -1.0, 0.0], dtype=P.dtype)
        return cost + 50.0 * _direction_cost(palm, self.palm_normal)


REST_JOINTS: tuple[int, ...] = tuple(
    j for j in range(1, skeleton.NUM_JOINTS) if j not in skeleton.JAW_EYE_JOINTS
)


def _solve(cfg: SeatedPoseConfig) -> tuple[tuple[float, ...], tuple[float, ...]]:
    dtype = torch.float64
    geom = default_cello()
    model = BodyModel.from_betas(np.asarray(cfg.body.betas), dtype=dtype)
    objective = _RestObjective(cfg, model, geom)
    base = axis_angle_to_matrix(torch.as_tensor(authored_pose(cfg.body), dtype=dtype))
    trans = torch.as_tensor(cfg.body.trans, dtype=dtype)[None]
    delta = ik.identity_6d((1, len(REST_JOINTS)), dtype).requires_grad_(True)
    opt = torch.optim.Adam([delta], lr=cfg.lr)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, cfg.iterations, cfg.lr * 0.05)
    for it in range(cfg.iterations):
        opt.zero_grad()
        local = ik.apply_deltas(base, delta, REST_JOINTS)
        fk = model(local, trans)
        cost = objective(fk, refresh=it % cfg.sdf_refresh == 0)
        cost = cost + ik.joint_prior_cost(base, local, REST_JOINTS, model.joints_rest_np)
        cost.backward()
        opt.step()
        sched.step()
    with torch.no_grad():
        local = ik.apply_deltas(base, delta, REST_JOINTS)
        pose = matrix_to_axis_angle(local)[0].numpy()
    pose[0] = cfg.body.root_orient
    return tuple(pose.reshape(-1)), tuple(cfg.body.trans)


@lru_cache(maxsize=4)
def _cached_solve(cfg: SeatedPoseConfig) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """`_solve`, through the on-disk cache keyed by the config and every source it reads."""
    key = source_key(_CELLO_SOURCES + ("elgar_phys.synth.seated_pose", "elgar_phys.physics.ik",
                                       "elgar_phys.geometry.skeleton",
                                       "elgar_phys.geometry.kinematics",
                                       "elgar_phys.geometry.rotations"),
                     _CELLO_DATA + ("data/smplx_skeleton.npz",), repr(cfg))

    def compute() -> dict[str, np.ndarray]:
        _require_warp("the seated rest pose")
        with ik.flush_subnormals():
            pose, trans = _solve(cfg)
        return {"pose": np.asarray(pose), "trans": np.asarray(trans)}

    arrays = cached_arrays("seated_rest_pose", key, compute)
    return tuple(arrays["pose"].tolist()), tuple(arrays["trans"].tolist())


def _require_warp(what: str) -> None:
    if not have_warp():
        raise CacheMissError(
            f"{what} is not cached for this geometry and needs warp and trimesh to compute: "
            "run `elgar-phys synth --prepare` where they are installed and copy the cache "
            "folder here ($ELGAR_PHYS_CACHE)")


def seated_rest_pose(config: SeatedPoseConfig | None = None) -> SeatedPose:
    """The refined seated pose (55, 3) axis-angle and root translation; cached per config, in
    memory and on disk (`synth.cache`)."""
    pose, trans = _cached_solve(config or SeatedPoseConfig())
    return SeatedPose(np.asarray(pose).reshape(skeleton.NUM_JOINTS, 3), np.asarray(trans))
