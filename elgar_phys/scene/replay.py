"""Replay a motion in the MuJoCo scene: contacts per pair class, and the body–chair distance.

MuJoCo collides meshes as convex hulls, so the cello body takes part through its convex pieces
(`convex`); the warp layer (`queries`) measures the exact concave shell. Each pair class here
takes the same primitives against the same parts as the warp class of its name, so the two
engines measure one thing and MuJoCo's column is an independent cross-check of it.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import mujoco
import numpy as np

from elgar_phys.geometry import skeleton
from elgar_phys.geometry.cello import STRING_NAMES
from elgar_phys.scene.mjcf import BODY_PREFIX, BOW_PREFIX, CELLO_PREFIX
from elgar_phys.scene.pose import ScenePoser
from elgar_phys.scene.queries import NECK_PARTS

SEAT_GEOM = "room/seat"
SEATED_CAPSULES = ("pelvis", "left_thigh", "right_thigh")
_RIGHT_FINGERS = tuple(f"right_{f}" for f in ("index", "middle", "ring", "pinky", "thumb"))


@lru_cache(maxsize=1)
def _capsule_groups() -> dict[str, str]:
    """Body geom (without prefix) → the check's owner: left/right fingers, palm, foot, limb."""
    caps, boxes = skeleton.collision_shapes(skeleton.rest_joints())
    out = {b.name: "palm" for b in boxes}
    for c in caps:
        if c.group == "hand":
            out[c.name] = "right_fingers" if c.name.startswith(_RIGHT_FINGERS) else "left_fingers"
        else:
            out[c.name] = "foot" if c.group == "foot" else "limb"
    return out


def _geom_class(name: str) -> str:
    """Owner of a geom, in the terms of the check's pair classes (`queries`)."""
    if name.startswith(BODY_PREFIX):
        return _capsule_groups().get(name[len(BODY_PREFIX):], "limb")
    if name.startswith(BOW_PREFIX):
        return "bow"
    if name.startswith(CELLO_PREFIX):
        part = name[len(CELLO_PREFIX):]
        if part.startswith("string_"):
            return "string_" + part[len("string_"):]
        return "cello_neck" if part in NECK_PARTS else "cello_body"
    if name == "room/floor":
        return "floor"
    return "seat" if name == SEAT_GEOM else "room"


def _pair_table() -> dict[frozenset, str]:
    """Owner pairs → pair class, as `queries.penetration_by_class` defines each class."""
    table = {}
    hands = ("left_fingers", "right_fingers", "palm")
    for h in hands:
        table[frozenset((h, "cello_body"))] = "hand-cello_body"
        table[frozenset((h, "cello_neck"))] = "hand-fingerboard"
    for part in ("limb", "foot"):
        table[frozenset((part, "cello_body"))] = "body-cello"
        table[frozenset((part, "cello_neck"))] = "body-cello"
        table[frozenset((part, "seat"))] = "body-chair"
    for part in ("cello_body", "cello_neck"):
        table[frozenset(("bow", part))] = "bow-cello"
    for part in ("limb", "foot", "left_fingers"):  # the holding fingers and palms excepted
        table[frozenset(("bow", part))] = "bow-body"
    table[frozenset(("foot", "floor"))] = "feet-floor"
    for s in STRING_NAMES:
        table[frozenset(("left_fingers", "string_" + s))] = f"{FINGER_STRINGS}/{s}"
    return table


# Left fingers against each string: one class per string until the played one is known.
FINGER_STRINGS = "fingers-other_strings"

# Pair classes whose depth MuJoCo cannot measure as the warp kernels do, and why: the check
# leaves them to warp alone. Against the cello MuJoCo's depth is how far a shape must move to
# leave one convex piece; once a shape is deeper than the piece reaches past it (the C-bouts'
# pieces are a few mm long), it reads shallower than the depth under the concave surface.
_CONVEX_REASON = ("MuJoCo's depth against the cello is the way out of one convex piece, "
                  "shallower than the depth under the concave surface")
WARP_ONLY: dict[str, str] = {
    "hand-cello_body": _CONVEX_REASON,
    "hand-fingerboard": _CONVEX_REASON,
    "bow-cello": _CONVEX_REASON,
    "body-cello": _CONVEX_REASON,
    "self": "MuJoCo does not collide the performer's parts with each other",
}


@dataclass
class ReplayResult:
    depth: dict[str, np.ndarray]  # pair class → (T,) deepest MuJoCo contact, m (0 if none)
    seat_distance: np.ndarray  # (T,) signed distance seat ↔ pelvis/thighs, m (< 0 = inside)
    contacts_per_frame: np.ndarray  # (T,) number of contacts

    @classmethod
    def concatenate(cls, blocks: list[ReplayResult]) -> ReplayResult:
        """Replays of consecutive blocks of frames as one."""
        return cls({c: np.concatenate([b.depth[c] for b in blocks]) for c in blocks[0].depth},
                   np.concatenate([b.seat_distance for b in blocks]),
                   np.concatenate([b.contacts_per_frame for b in blocks]))


def replay(model: mujoco.MjModel, qpos: np.ndarray, seat_distmax: float = 0.2,
           played_string: np.ndarray | None = None) -> ReplayResult:
    """Pose every frame (qpos only), run collision, and sort contacts into pair classes.

    With `played_string` (T,) (−1: none) the left fingers' contacts with every other string
    form the class `fingers-other_strings`, as the check defines it."""
    poser = ScenePoser(model)
    names = [model.geom(i).name for i in range(model.ngeom)]
    owner = [_geom_class(n) for n in names]
    table = _pair_table()
    classes = sorted(set(table.values()))
    # (ngeom, ngeom) → class index (−1: not a pair class), so contacts sort without Python loops.
    pair_class = np.full((model.ngeom, model.ngeom), -1, dtype=np.int64)
    for i, oi in enumerate(owner):
        for j, oj in enumerate(owner):
            cls = table.get(frozenset((oi, oj)))
            if cls is not None:
                pair_class[i, j] = classes.index(cls)
    seat = model.geom(SEAT_GEOM).id
    seated = [model.geom(BODY_PREFIX + n).id for n in SEATED_CAPSULES]
    t = qpos.shape[0]
    depth = np.zeros((t, len(classes)))
    seat_d = np.zeros(t)
    count = np.zeros(t, dtype=np.int64)
    for f in range(t):
        data = poser.set_qpos(qpos[f], collide=True)
        n = data.ncon
        count[f] = n
        if n:
            geoms = data.contact.geom[:n]
            cls = pair_class[geoms[:, 0], geoms[:, 1]]
            keep = cls >= 0
            np.maximum.at(depth[f], cls[keep], -data.contact.dist[:n][keep])
        seat_d[f] = min(mujoco.mj_geomDistance(model, data, seat, g, seat_distmax, None)
                        for g in seated)
    out = {c: depth[:, k] for k, c in enumerate(classes) if not c.startswith(FINGER_STRINGS)}
    if played_string is not None:
        per_string = np.stack([depth[:, classes.index(f"{FINGER_STRINGS}/{s}")]
                               for s in STRING_NAMES], axis=1)
        played = np.asarray(played_string)
        has = played >= 0
        per_string[np.flatnonzero(has), played[has]] = 0.0
        out[FINGER_STRINGS] = per_string.max(axis=1)
    return ReplayResult(out, seat_d, count)
