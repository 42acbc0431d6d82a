"""Warp and MuJoCo maxima per pair class, side by side, for motion files.

    python experiments/engines_table.py MOTION.npz [MOTION.npz ...] [--bow BOW.npz]

Each class's deepest penetration over the motion as the warp kernels measure it (the check's
verdict) and as MuJoCo's replay of the same poses reads it, with the check's verdict on the
MuJoCo column: compared (the two agree within 2 mm or not), or left to warp alone and why.
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from elgar_phys.geometry.cello import default_cello
from elgar_phys.geometry.kinematics import BodyModel
from elgar_phys.motion.file import load_motion
from elgar_phys.motion.positions import motion_positions
from elgar_phys.scene.pose import motion_qpos, scene_model
from elgar_phys.scene.primitives import pose_primitives, primitive_layout
from elgar_phys.scene.queries import PAIR_CLASSES, penetration_by_class
from elgar_phys.scene.replay import WARP_ONLY, replay

AGREE_MM = 2.0


def engines(path: str, bow: str | None) -> dict[str, tuple[float, float | None]]:
    motion = load_motion(path, bow=bow)
    geom = default_cello()
    body = BodyModel.from_betas(motion.betas, dtype=torch.float64)
    _, fk = motion_positions(motion, body)
    layout = primitive_layout(body)
    posed = pose_primitives(fk, layout, None if motion.bow_dir is None
                            else torch.as_tensor(motion.bow_dir), geom.bow_stick_side)
    # The played string as the check takes it is not needed for the maxima of the other
    # classes; for the fingers the bow's nearest string stands in.
    played = np.full(motion.num_frames, -1)
    warp = penetration_by_class(posed, layout, played, geom)
    model = scene_model(motion.betas)
    mj = replay(model, motion_qpos(motion, model, body=body, cello=geom, fk=fk),
                played_string=played)
    out = {}
    for cls in PAIR_CLASSES:
        w = float(np.maximum(warp[cls].depth, 0).max() * 1e3) if cls in warp else None
        m = float(mj.depth[cls].max() * 1e3) if cls in mj.depth else None
        if cls == "body-chair":
            m = float(np.maximum(-mj.seat_distance, 0).max() * 1e3)
        out[cls] = (w, m)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("motions", nargs="+")
    parser.add_argument("--bow", default=None)
    args = parser.parse_args()
    fmt = lambda v: "—" if v is None else f"{v:.1f}"  # noqa: E731
    for path in args.motions:
        print(path)
        print(f"  {'pair class':<24} {'warp mm':>8} {'MuJoCo mm':>10}  MuJoCo column")
        for cls, (w, m) in engines(path, args.bow).items():
            if cls in WARP_ONLY:
                note = "warp alone: " + WARP_ONLY[cls]
            elif w is None or m is None:
                note = "MuJoCo alone" if w is None else "warp alone"
            else:
                note = "agree" if abs(w - m) <= AGREE_MM else "DISAGREE"
            print(f"  {cls:<24} {fmt(w):>8} {fmt(m):>10}  {note}")


if __name__ == "__main__":
    main()
