"""FK forward + backward time: the level-by-level FK against the joint-by-joint definition.

    python benchmarks/bench_kinematics.py [--frames 196 600 1800] [--repeats 20] [--threads 1]

Both run on the same random poses (float32, CPU), interleaved, with a backward pass of a
weighted sum of the joints, as a refinement step takes it. Prints milliseconds per pass and the
ratio, measured in one run.
"""

from __future__ import annotations

import argparse
from functools import partial

import torch
from timing import add_repeats, add_threads, best_of, set_torch_threads

from elgar_phys.geometry.kinematics import BodyModel
from elgar_phys.geometry.rotations import axis_angle_to_matrix


def _timed(fn, repeats: int) -> float:
    return best_of(fn, repeats).wall * 1e3


def _joint_by_joint(body, rot, trans, w) -> None:
    (body.forward_joint_by_joint(rot, trans)[1] * w).sum().backward()


def _level_by_level(body, rot, trans, w) -> None:
    (body(rot, trans).joints * w).sum().backward()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, nargs="+", default=[196, 600, 1800])
    add_repeats(ap, 20)
    add_threads(ap, 1)
    args = ap.parse_args()
    set_torch_threads(args.threads)
    body = BodyModel()
    print(f"{args.threads} torch thread(s); best of {args.repeats}, forward + backward")
    print(f"{'frames':>7} {'joint by joint ms':>18} {'level by level ms':>18} {'ratio':>6}")
    for t in args.frames:
        g = torch.Generator().manual_seed(t)
        rot = axis_angle_to_matrix(torch.randn(t, 55, 3, generator=g) * 0.4).requires_grad_(True)
        trans = torch.randn(t, 3, generator=g) * 0.1
        w = torch.randn(t, 55, 3, generator=g)

        joints = partial(_joint_by_joint, body, rot, trans, w)
        levels = partial(_level_by_level, body, rot, trans, w)
        a = b = float("inf")
        for _ in range(3):  # interleaved rounds: a slow spell of the machine hits both
            a = min(a, _timed(joints, args.repeats))
            b = min(b, _timed(levels, args.repeats))
        print(f"{t:7d} {a:18.2f} {b:18.2f} {a / b:6.2f}")


if __name__ == "__main__":
    main()
