"""Replay a motion in the MuJoCo scene: contacts per pair class, and the body–chair distance.

MuJoCo collides meshes as convex hulls, so the cello body takes part through its convex
decomposition; the warp layer (`queries`) measures the exact concave shell. Both are reported,
MuJoCo's as an independent cross-check.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from elgar_phys.scene.mjcf import BODY_PREFIX, BOW_PREFIX, CELLO_PREFIX
from elgar_phys.scene.pose import ScenePoser

SEAT_GEOM = "room/seat"
SEATED_CAPSULES = ("pelvis", "left_thigh", "right_thigh")
_HAND_PREFIXES = tuple(f"{s}_{f}" for s in ("left", "right")
                       for f in ("index", "middle", "ring", "pinky", "thumb", "palm"))


def _geom_class(name: str) -> str:
    """Coarse owner of a geom: hand, body, bow, cello_body, cello_neck, string, floor, seat."""
    if name.startswith(BODY_PREFIX):
        return "hand" if name[len(BODY_PREFIX):].startswith(_HAND_PREFIXES) else "body"
    if name.startswith(BOW_PREFIX):
        return "bow"
    if name.startswith(CELLO_PREFIX):
        part = name[len(CELLO_PREFIX):]
        if part.startswith("string_"):
            return "string"
        return "cello_neck" if part in ("fingerboard", "neck", "scroll") else "cello_body"
    if name == "room/floor":
        return "floor"
    return "seat" if name == SEAT_GEOM else "room"


_PAIR_TO_CLASS = {
    frozenset(("hand", "cello_body")): "hand-cello_body",
    frozenset(("hand", "cello_neck")): "hand-fingerboard",
    frozenset(("bow", "cello_body")): "bow-cello",
    frozenset(("bow", "cello_neck")): "bow-cello",
    frozenset(("bow", "body")): "bow-body",
    frozenset(("body", "cello_body")): "body-cello",
    frozenset(("body", "cello_neck")): "body-cello",
    frozenset(("body", "floor")): "feet-floor",
    frozenset(("hand", "floor")): "feet-floor",
    frozenset(("body", "seat")): "body-chair",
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


def replay(model: mujoco.MjModel, qpos: np.ndarray, seat_distmax: float = 0.2) -> ReplayResult:
    """Pose every frame (qpos only), run collision, and sort contacts into pair classes."""
    poser = ScenePoser(model)
    names = [model.geom(i).name for i in range(model.ngeom)]
    owner = [_geom_class(n) for n in names]
    classes = sorted(set(_PAIR_TO_CLASS.values()))
    # (ngeom, ngeom) → class index (−1: not a pair class), so contacts sort without Python loops.
    pair_class = np.full((model.ngeom, model.ngeom), -1, dtype=np.int64)
    for i, oi in enumerate(owner):
        for j, oj in enumerate(owner):
            cls = _PAIR_TO_CLASS.get(frozenset((oi, oj)))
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
    depth = {c: depth[:, k] for k, c in enumerate(classes)}
    return ReplayResult(depth, seat_d, count)
