"""The performer's body: SMPL-X topology, betas-shaped rest joints, fingertips and collision shapes.

The rest skeleton lives in SMPL-X's canonical frame (+Y up, +Z forward, +X the subject's left);
the root orientation of a motion carries it into the world frame. Every other module (torch FK,
MuJoCo scene, warp kernels) reads its body geometry from here.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache
from importlib import resources
from pathlib import Path

import numpy as np

NUM_JOINTS = 55
NUM_BETAS = 10


@lru_cache(maxsize=1)
def _skeleton_data() -> dict[str, np.ndarray]:
    with resources.files("elgar_phys.data").joinpath("smplx_skeleton.npz").open("rb") as f:
        with np.load(f, allow_pickle=False) as data:
            return {k: data[k] for k in data.files}


JOINT_NAMES: tuple[str, ...] = tuple(str(n) for n in _skeleton_data()["names"])
PARENTS: tuple[int, ...] = tuple(int(p) for p in _skeleton_data()["parents"])
JOINT_INDEX: dict[str, int] = {n: i for i, n in enumerate(JOINT_NAMES)}

# Joint slices of the AMASS/SMPL-X 165-D pose vector (55 joints × 3).
BODY_JOINTS = tuple(range(1, 22))
JAW_EYE_JOINTS = (22, 23, 24)
LEFT_HAND_JOINTS = tuple(range(25, 40))
RIGHT_HAND_JOINTS = tuple(range(40, 55))
# The 51 joints the model predicts (body without pelvis, both hands), in that order.
MODEL_JOINTS = BODY_JOINTS + LEFT_HAND_JOINTS + RIGHT_HAND_JOINTS

FINGERS = ("index", "middle", "pinky", "ring", "thumb")  # SMPL-X order within a hand
# Fingertip lengths past the distal joint (joint 3), mm, from a public MuJoCo SMPL-X humanoid.
FINGERTIP_LENGTH_M = {"index": 0.0253, "middle": 0.0275, "ring": 0.0251, "pinky": 0.0206,
                      "thumb": 0.0325}
# Phalanx capsule radii (joint 1, 2, 3), m, from the same humanoid.
PHALANX_RADIUS_M = {
    "index": (0.0091, 0.0076, 0.0064),
    "middle": (0.0094, 0.0070, 0.0061),
    "ring": (0.0080, 0.0074, 0.0057),
    "pinky": (0.0067, 0.0065, 0.0050),
    "thumb": (0.0120, 0.0095, 0.0087),
}


def finger_joint(side: str, finger: str, k: int) -> int:
    """Index of `{side}_{finger}{k}`; k = 1 (MCP), 2 (PIP), 3 (DIP)."""
    return JOINT_INDEX[f"{side}_{finger}{k}"]


# The ten fingertips: left hand then right hand, each in FINGERS order.
FINGERTIP_NAMES: tuple[str, ...] = tuple(f"{s}_{f}_tip" for s in ("left", "right") for f in FINGERS)
FINGERTIP_PARENTS: tuple[int, ...] = tuple(
    finger_joint(s, f, 3) for s in ("left", "right") for f in FINGERS
)
# The bow frog sits between the middle, ring and thumb of the right hand: the mean of their
# PIP and DIP joints (ELGAR, Fig. 2).
FROG_JOINTS: tuple[int, ...] = tuple(
    finger_joint("right", f, k) for f in ("middle", "ring", "thumb") for k in (2, 3)
)


@dataclass(frozen=True)
class Capsule:
    """A collision capsule fixed to joint `body` (a segment in that joint's rest-aligned frame)."""

    name: str
    body: int
    start: tuple[float, float, float]
    end: tuple[float, float, float]
    radius: float
    group: str  # pair classes of the check: "torso", "arm", "hand", "leg", "foot", "head"


@dataclass(frozen=True)
class Box:
    name: str
    body: int
    center: tuple[float, float, float]
    half_size: tuple[float, float, float]
    group: str


@dataclass(frozen=True)
class BodyConfig:
    """Shape and placement of the performer; defaults: SPD-GEN's average body at the cello."""

    betas: tuple[float, ...] = field(
        default_factory=lambda: tuple(float(b) for b in _skeleton_data()["spd_gen_mean_betas"])
    )
    root_orient: tuple[float, float, float] = field(
        default_factory=lambda: tuple(float(v) for v in _skeleton_data()["spd_gen_root_orient"])
    )
    trans: tuple[float, float, float] = field(
        default_factory=lambda: tuple(float(v) for v in _skeleton_data()["spd_gen_trans"])
    )
    # Exact joints from the user's SMPL-X model folder (needs the optional `smplx` package).
    smplx_model_dir: str | None = None


def rest_joints(betas: np.ndarray | None = None, smplx_model_dir: str | Path | None = None
                ) -> np.ndarray:
    """(55, 3) rest joint positions for `betas` (default: SPD-GEN's average body)."""
    if betas is None:
        betas = _skeleton_data()["spd_gen_mean_betas"]
    betas = np.zeros(NUM_BETAS) + np.asarray(betas, dtype=np.float64)[:NUM_BETAS]
    if smplx_model_dir is not None:
        return _smplx_rest_joints(betas, Path(smplx_model_dir))
    data = _skeleton_data()
    return data["joint_rest"] + data["joint_dirs"] @ betas


def _smplx_rest_joints(betas: np.ndarray, model_dir: Path) -> np.ndarray:
    try:
        import smplx  # type: ignore[import-not-found]
        import torch
    except ImportError as err:
        raise RuntimeError("BodyConfig.smplx_model_dir needs the `smplx` package: "
                           "pip install smplx") from err
    model = smplx.create(str(model_dir), model_type="smplx", gender="neutral", num_betas=10,
                         use_pca=False, flat_hand_mean=True)
    with torch.no_grad():
        out = model(betas=torch.as_tensor(betas, dtype=torch.float32)[None], return_full_pose=True)
    return out.joints[0, :NUM_JOINTS].double().numpy()


def hand_mean_axis_angle() -> np.ndarray:
    """(30, 3) relaxed MANO mean hand (left 15, right 15), for flat_hand_mean=False data."""
    return _skeleton_data()["hand_mean_axis_angle"].copy()


def fingertip_offsets(joints: np.ndarray) -> np.ndarray:
    """(10, 3) fingertip offsets from their distal joints, along the distal bone at rest."""
    offsets = np.zeros((len(FINGERTIP_PARENTS), 3))
    for i, (name, j3) in enumerate(zip(FINGERTIP_NAMES, FINGERTIP_PARENTS, strict=True)):
        finger = name.split("_")[1]
        bone = joints[j3] - joints[PARENTS[j3]]
        offsets[i] = FINGERTIP_LENGTH_M[finger] * bone / np.linalg.norm(bone)
    return offsets


def _vec(v: np.ndarray) -> tuple[float, float, float]:
    return (float(v[0]), float(v[1]), float(v[2]))


def children(j: int) -> list[int]:
    return [c for c, p in enumerate(PARENTS) if p == j]


# Radii of the body's limb capsules, m (adult proportions; the hands use the table above).
_LIMB_RADIUS_M = {
    "hip": 0.075, "knee": 0.055, "collar": 0.050, "shoulder": 0.045, "elbow": 0.036,
    "spine1": 0.105, "spine2": 0.110, "spine3": 0.105, "neck": 0.050,
}


def collision_shapes(joints: np.ndarray) -> tuple[list[Capsule], list[Box]]:
    """Capsules per bone (per phalanx on the hands) and a palm box per hand.

    Each shape is expressed relative to its joint in the rest (canonical) orientation, so it moves
    rigidly with that joint's global transform in FK, MuJoCo and the kernels alike.
    """
    J = joints
    caps: list[Capsule] = []
    boxes: list[Box] = []

    def seg(name: str, body: int, a: np.ndarray, b: np.ndarray, r: float, group: str) -> None:
        caps.append(Capsule(name, body, _vec(a - J[body]), _vec(b - J[body]), float(r), group))

    ix = JOINT_INDEX
    seg("pelvis", ix["pelvis"], J[ix["left_hip"]], J[ix["right_hip"]], 0.09, "torso")
    for j in ("spine1", "spine2", "spine3"):
        child = children(ix[j])[0]
        seg(j, ix[j], J[ix[j]], J[child], _LIMB_RADIUS_M[j], "torso")
    seg("chest", ix["spine3"], J[ix["left_collar"]], J[ix["right_collar"]], 0.075, "torso")
    seg("neck", ix["neck"], J[ix["neck"]], J[ix["head"]], _LIMB_RADIUS_M["neck"], "head")
    up = np.array([0.0, 1.0, 0.0])
    fwd = np.array([0.0, 0.0, 1.0])
    seg("head", ix["head"], J[ix["head"]] + 0.03 * up + 0.02 * fwd,
        J[ix["head"]] + 0.12 * up + 0.01 * fwd, 0.085, "head")
    for s in ("left", "right"):
        for j, child, group in (("collar", "shoulder", "torso"), ("shoulder", "elbow", "arm"),
                                ("elbow", "wrist", "arm")):
            seg(f"{s}_{j}", ix[f"{s}_{j}"], J[ix[f"{s}_{j}"]], J[ix[f"{s}_{child}"]],
                _LIMB_RADIUS_M[j], group)
        seg(f"{s}_thigh", ix[f"{s}_hip"], J[ix[f"{s}_hip"]], J[ix[f"{s}_knee"]],
            _LIMB_RADIUS_M["hip"], "leg")
        seg(f"{s}_shin", ix[f"{s}_knee"], J[ix[f"{s}_knee"]], J[ix[f"{s}_ankle"]],
            _LIMB_RADIUS_M["knee"], "leg")
        # Sole from heel to toes, 25 mm radius, its underside about the ankle height below.
        ankle, toe = J[ix[f"{s}_ankle"]], J[ix[f"{s}_foot"]]
        heel = ankle + np.array([0.0, -0.045, -0.045])
        tip = toe + np.array([0.0, -0.025, 0.06])
        tip[1] = heel[1]
        seg(f"{s}_foot", ix[f"{s}_ankle"], heel, tip, 0.025, "foot")
        for f in FINGERS:
            for k in (1, 2, 3):
                j = finger_joint(s, f, k)
                end = J[j + 1] if k < 3 else None
                if end is None:
                    tip_off = fingertip_offsets(J)[FINGERTIP_NAMES.index(f"{s}_{f}_tip")]
                    r_tip = PHALANX_RADIUS_M[f][2]
                    # The capsule's cap ends at the fingertip point: shorten by its radius.
                    end = J[j] + tip_off * (1.0 - r_tip / np.linalg.norm(tip_off))
                seg(f"{s}_{f}{k}", j, J[j], end, PHALANX_RADIUS_M[f][k - 1], "hand")
        wrist = ix[f"{s}_wrist"]
        mcps = np.stack([J[finger_joint(s, f, 1)] for f in ("index", "middle", "pinky", "ring")])
        center = 0.5 * (J[wrist] + mcps.mean(0))
        half = np.array([
            0.5 * abs(J[wrist][0] - mcps[:, 0].mean()) + 0.004,
            0.013,
            0.5 * (mcps[:, 2].max() - mcps[:, 2].min()) + 0.010,
        ])
        boxes.append(Box(f"{s}_palm", wrist, _vec(center - J[wrist]), _vec(half), "hand"))
    return caps, boxes
