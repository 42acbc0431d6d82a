"""BVH export: the 55 SMPL-X joints and the bow as Euler-angle channels at the motion's rate.

Units: centimetres (BVH's usual unit; importers such as Blender's take a scale on import).
Axes: +Y up. The project's world (+Z up) is turned by (x, y, z) -> (x, z, -y), -90° about x,
the same turn as the glTF export, so Blender's BVH importer (Y up by default) lands the motion in
the project's world.

Hierarchy: ROOT `pelvis` and its JOINTs, named and parented as the SMPL-X joints
(`skeleton.JOINT_NAMES`, `skeleton.PARENTS`). Each OFFSET is the rest offset from the parent for
the motion's betas, in SMPL-X's canonical frame (+Y up, +Z forward, the T-pose with flat hands):
with every channel at zero the file shows that rest pose. The root's OFFSET is zero and its
position channels carry the world pelvis. End Sites: the fingertips of the project's skeleton
after each distal finger joint; after the feet, jaw and eyes, half their bone again.

Channels: the root has `Xposition Yposition Zposition`, then every joint `Zrotation Xrotation
Yrotation` in degrees, composed in that order, R = Rz·Rx·Ry acting on the child's offset (the
order of most BVH mocap). Each channel is unwrapped along time, so no angle jumps by 360°.

The bow is a second ROOT `bow` with six channels: its origin is the frog, its rest axis +X the
hair frog→tip (End Site at the bow's length), +Z toward the stick; a motion without a bow, or
`ExportOptions.bow` off, has none. BVH holds no meshes and no audio: the cello, the capsule body
and the recording are not written (use glTF or USD for those).
"""

from __future__ import annotations

import io
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from elgar_phys.core import atomic
from elgar_phys.export import ExportOptions
from elgar_phys.export.posing import Z_UP_TO_Y_UP, PosedMotion, pose_for_export
from elgar_phys.geometry import skeleton
from elgar_phys.motion.file import Motion

BOW_ROOT = "bow"


@dataclass(frozen=True)
class BvhConfig:
    units_per_metre: float = 100.0  # centimetres
    euler_order: str = "ZXY"  # channel order; R = R(first)·R(second)·R(third)
    decimals: int = 6
    leaf_extension: float = 0.5  # End Site of a non-finger leaf: this share of its bone again


def joint_order() -> list[int]:
    """SMPL-X joints depth first from the pelvis: the order of BVH's channels."""
    order: list[int] = []

    def visit(j: int) -> None:
        order.append(j)
        for c in skeleton.children(j):
            visit(c)

    visit(0)
    return order


def _end_sites(rest: np.ndarray, config: BvhConfig) -> dict[int, np.ndarray]:
    """Leaf joint -> End Site offset (m, canonical frame)."""
    tips = dict(zip(skeleton.FINGERTIP_PARENTS, skeleton.fingertip_offsets(rest), strict=True))
    out = {}
    for j in range(skeleton.NUM_JOINTS):
        if not skeleton.children(j):
            parent = skeleton.PARENTS[j]
            out[j] = tips.get(j, config.leaf_extension * (rest[j] - rest[parent]))
    return out


def _euler_channels(config: BvhConfig) -> str:
    return " ".join(f"{axis}rotation" for axis in config.euler_order.upper())


def _hierarchy(posed: PosedMotion, with_bow: bool, config: BvhConfig) -> list[str]:
    s = config.units_per_metre
    rot = _euler_channels(config)
    ends = _end_sites(posed.rest, config)
    lines = ["HIERARCHY"]

    def vec(v: np.ndarray) -> str:
        return " ".join(f"{x * s:.{config.decimals}f}" for x in v)

    def joint(j: int, depth: int) -> None:
        pad = "\t" * depth
        parent = skeleton.PARENTS[j]
        name = skeleton.JOINT_NAMES[j]
        if parent < 0:
            lines.extend([f"ROOT {name}", "{", f"\tOFFSET {vec(np.zeros(3))}",
                          f"\tCHANNELS 6 Xposition Yposition Zposition {rot}"])
        else:
            lines.extend([f"{pad}JOINT {name}", f"{pad}{{",
                          f"{pad}\tOFFSET {vec(posed.rest[j] - posed.rest[parent])}",
                          f"{pad}\tCHANNELS 3 {rot}"])
        for c in skeleton.children(j):
            joint(c, depth + 1)
        if j in ends:
            lines.extend([f"{pad}\tEnd Site", f"{pad}\t{{", f"{pad}\t\tOFFSET {vec(ends[j])}",
                          f"{pad}\t}}"])
        lines.append(f"{pad}}}")

    joint(0, 0)
    if with_bow:
        lines.extend([f"ROOT {BOW_ROOT}", "{", f"\tOFFSET {vec(np.zeros(3))}",
                      f"\tCHANNELS 6 Xposition Yposition Zposition {rot}",
                      "\tEnd Site", "\t{", f"\t\tOFFSET {vec(np.array([posed.bow_length, 0, 0]))}",
                      "\t}", "}"])
    return lines


def _euler_degrees(rotations: np.ndarray, order: str) -> np.ndarray:
    """(T, J, 3, 3) -> (T, J, 3) intrinsic Euler angles in `order`, unwrapped along time."""
    t, j = rotations.shape[:2]
    with warnings.catch_warnings():
        # At gimbal lock scipy picks one of the equivalent triples; the rotation is exact.
        warnings.simplefilter("ignore", UserWarning)
        angles = Rotation.from_matrix(rotations.reshape(-1, 3, 3)).as_euler(order.upper(),
                                                                            degrees=True)
    return np.unwrap(angles.reshape(t, j, 3), period=360.0, axis=0)


def motion_rows(posed: PosedMotion, with_bow: bool, config: BvhConfig = BvhConfig()
                ) -> np.ndarray:
    """(T, channels) MOTION values in the hierarchy's order."""
    order = joint_order()
    euler = _euler_degrees(posed.local[:, order], config.euler_order)
    parts = [posed.root * config.units_per_metre, euler.reshape(len(euler), -1)]
    if with_bow:
        parts += [posed.frog * config.units_per_metre,
                  _euler_degrees(posed.bow[:, None], config.euler_order)[:, 0]]
    return np.concatenate(parts, axis=1)


def bvh_text(motion: Motion, options: ExportOptions | None = None,
             config: BvhConfig = BvhConfig()) -> str:
    options = options or ExportOptions()
    posed = pose_for_export(motion, axes=Z_UP_TO_Y_UP)
    with_bow = options.bow and posed.bow is not None
    lines = _hierarchy(posed, with_bow, config)
    lines += ["MOTION", f"Frames: {motion.num_frames}", f"Frame Time: {1.0 / motion.fps:.10f}"]
    buf = io.StringIO()
    np.savetxt(buf, motion_rows(posed, with_bow, config), fmt=f"%.{config.decimals}f")
    return "\n".join(lines) + "\n" + buf.getvalue()


def write(motion: Motion, path: str | Path, options: ExportOptions | None = None,
          config: BvhConfig = BvhConfig()) -> Path:
    """Write `motion` as BVH at `path` (atomically); returns the path."""
    return atomic.write_text(path, bvh_text(motion, options, config))
