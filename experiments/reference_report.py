"""The human reference figures: the shared real performance, checked two ways.

1. SPD-GEN's normalised SMPL-X motion (`cello01_smplx.npz`, bow from the aligned capture), the
   full `check` report with the recording's f0.
2. The raw capture keypoints moved into the instrument frame: the same position metrics.

    python experiments/reference_report.py [--reference ../shared/reference] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from elgar_phys.audio.f0 import PitchConfig
from elgar_phys.audio.targets import targets_from_audio
from elgar_phys.capture.keypoints import align_capture
from elgar_phys.check.measure import check_motion, position_metrics
from elgar_phys.check.report import format_report
from elgar_phys.motion.file import load_motion
from elgar_phys.motion.positions import PerformancePositions

ROOT = Path(__file__).resolve().parents[1]
ROWS = ("fcd_mm", "bsd_mm", "implied_pitch_accuracy", "played_pitch_accuracy",
        "string_agreement", "fingertip_contact_ratio", "bow_contact_ratio", "jerk_m_s3")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--reference", type=Path, default=ROOT.parent / "shared" / "reference")
    parser.add_argument("--pitch-model", default="full", choices=("full", "tiny"))
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()
    spd = args.reference / "spd_cello01"
    motion = load_motion(spd / "cello01_smplx.npz",
                         bow=spd / "cello01_bow_contact_instrument_frame.npz")
    targets = targets_from_audio(spd / "cello01.wav", motion.num_frames, motion.fps,
                                 pitch_config=PitchConfig(model=args.pitch_model))
    report = check_motion(motion, targets, reference=motion, name="cello01_smplx.npz")
    print(format_report(report))

    capture = align_capture(np.load(spd / "cello01_kp3d_mm.npy", allow_pickle=False))
    raw = PerformancePositions(capture.left_fingertips, capture.frog, capture.tip,
                               capture.body_keypoints, capture.fps)
    raw_summary, _ = position_metrics(raw, targets)
    print(f"\nraw capture in the instrument frame (Kabsch residual median "
          f"{np.nanmedian(capture.residual_m) * 1e3:.1f} mm)")
    print(f"  {'metric':<26} {'SPD-GEN SMPL-X':>15} {'raw capture':>12}")
    for key in ROWS:
        a, b = report.summary.get(key), raw_summary.get(key)
        fmt = (lambda v: f"{v:.1%}") if "accuracy" in key or "ratio" in key or key.startswith(
            "string") else (lambda v: f"{v:.2f}")
        show = lambda v, f=fmt: "—" if v is None or not np.isfinite(v) else f(v)  # noqa: E731
        print(f"  {key:<26} {show(a):>15} {show(b):>12}")
    print("  (jerk: SMPL-X joints vs the capture's 133 whole-body keypoints, not the same set)")
    if args.json:
        args.json.write_text(json.dumps({"smplx": report.to_json()["summary"],
                                         "raw_capture": report.to_json()["summary"] and {
                                             k: (None if v is None or (isinstance(v, float)
                                                 and not np.isfinite(v)) else v)
                                             for k, v in raw_summary.items()}}, indent=1))


if __name__ == "__main__":
    main()
