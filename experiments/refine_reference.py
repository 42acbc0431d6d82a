"""Refine the shared real performance and print the check figures before and after.

    python experiments/refine_reference.py [--steps 300] [--sdf-mode tape|linear]
        [--correction-scale MM] [--out R.npz]

The motion is SPD-GEN's normalised SMPL-X file of `../shared/reference/spd_cello01` with the bow
from the aligned capture, the targets the recording's f0 (torchcrepe full). Printed: the
figures the refinement aims at (per pair class penetrating-frame ratio and max depth, FCD, BSD,
implied-pitch accuracy, jerk growth), the mean joint change away from the hands and the time.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import torch

from elgar_phys.audio.f0 import PitchConfig
from elgar_phys.audio.targets import targets_from_audio
from elgar_phys.check.measure import CheckConfig, check_motion
from elgar_phys.check.report import format_report
from elgar_phys.motion.file import load_motion, save_motion
from elgar_phys.physics.objective import ObjectiveConfig
from elgar_phys.physics.refine import RefineConfig, joint_deviation_mm, refine_motion

SPD = Path(__file__).resolve().parents[1].parent / "shared" / "reference" / "spd_cello01"


def figures(report) -> dict[str, float]:
    s = report.summary
    out = {k: s.get(k, float("nan")) for k in ("fcd_mm", "bsd_mm", "implied_pitch_accuracy",
                                               "string_agreement", "jerk_m_s3")}
    for cls, c in report.classes.items():
        out[f"{cls} max mm"] = c["max_mm"]
        out[f"{cls} frames %"] = 100 * c["frame_ratio"]
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--sdf-mode", choices=("tape", "linear"), default="tape")
    ap.add_argument("--correction-scale", type=float, default=ObjectiveConfig().correction_scale_mm,
                    help="mm: accelerations of the change above this cost linearly")
    ap.add_argument("--out", type=Path, default=None, help="write the refined motion here")
    ap.add_argument("--full-report", action="store_true")
    args = ap.parse_args()
    torch.set_num_threads(1)
    if not (SPD / "cello01_smplx.npz").exists():
        print(f"{SPD}: absent, nothing to refine", file=sys.stderr)
        return 0
    motion = load_motion(SPD / "cello01_smplx.npz",
                         bow=SPD / "cello01_bow_contact_instrument_frame.npz")
    targets = targets_from_audio(SPD / "cello01.wav", motion.num_frames, motion.fps,
                                 pitch_config=PitchConfig(model="full"))
    config = CheckConfig(with_mujoco=False)
    before = check_motion(motion, targets, config=config, name="before")
    start = time.perf_counter()
    refined, info = refine_motion(
        motion, targets, RefineConfig(steps=args.steps,
                                      objective=ObjectiveConfig(
                                          sdf_mode=args.sdf_mode,
                                          correction_scale_mm=args.correction_scale)))
    seconds = time.perf_counter() - start
    after = check_motion(refined, targets, config=config, name="after")
    if args.full_report:
        print(format_report(before))
        print(format_report(after))
    fb, fa = figures(before), figures(after)
    print(f"{'figure':<38} {'before':>10} {'after':>10}")
    for key in fb:
        print(f"{key:<38} {fb[key]:10.3f} {fa.get(key, float('nan')):10.3f}")
    jerk = 100 * (fa["jerk_m_s3"] / fb["jerk_m_s3"] - 1)
    dev = joint_deviation_mm(motion, refined)
    print(f"jerk growth {jerk:+.1f} %; mean joint change {dev['body_mm']:.1f} mm away from the "
          f"hands (max {dev['body_max_mm']:.1f}), {dev['hands_mm']:.1f} mm in the hands, "
          f"{dev['left_tips_mm']:.1f} mm at the left fingertips")
    print(f"{info.steps} steps ({args.sdf_mode} SDF) in {seconds:.1f} s "
          f"({seconds / motion.duration_s:.2f} s per s of motion); check "
          f"{'passes' if after.passed else 'fails: ' + '; '.join(after.failures)}")
    if args.out is not None:
        save_motion(refined, args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
