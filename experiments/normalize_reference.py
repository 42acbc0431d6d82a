"""Does the fingering survive normalisation? The shared real capture measured three ways.

(a) the raw capture keypoints moved into the instrument frame, (b) SPD-GEN's own normalised
SMPL-X file (average body; bow from the aligned capture), (c) `elgar-phys normalize` of the raw
capture onto the same average body. Position metrics against the recording's f0.

    python experiments/normalize_reference.py [--reference ../shared/reference]
        [--pitch-method pyin]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import torch

from elgar_phys.audio.f0 import PitchConfig
from elgar_phys.audio.targets import targets_from_audio
from elgar_phys.capture.keypoints import align_capture
from elgar_phys.capture.normalize import NormalizeConfig, normalize_capture
from elgar_phys.check.measure import position_metrics
from elgar_phys.motion.file import load_motion
from elgar_phys.motion.positions import PerformancePositions, motion_positions

ROOT = Path(__file__).resolve().parents[1]
ROWS = (("fcd_mm", "FCD (mm)"), ("implied_pitch_accuracy", "implied-pitch accuracy"),
        ("played_pitch_accuracy", "played-pitch accuracy"),
        ("string_agreement", "string agreement"), ("bsd_mm", "BSD (mm)"),
        ("fingertip_contact_ratio", "playing fingertip on the string (≤ 3 mm)"),
        ("bow_contact_ratio", "bow hair on the played string"))


def _show(key: str, v) -> str:
    if v is None or not np.isfinite(v):
        return "—"
    return f"{v:.2f}" if key.endswith("_mm") else f"{100 * v:.1f} %"


def main() -> None:
    torch.set_num_threads(1)
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--reference", type=Path, default=ROOT.parent / "shared" / "reference")
    parser.add_argument("--pitch-method", default="crepe", choices=("crepe", "pyin"))
    parser.add_argument("--out", type=Path, default=None, help="also save the normalised motion")
    args = parser.parse_args()
    spd = args.reference / "spd_cello01"
    kp = np.load(spd / "cello01_kp3d_mm.npy", allow_pickle=False)
    targets = targets_from_audio(spd / "cello01.wav", len(kp), 30.0,
                                 pitch_config=PitchConfig(method=args.pitch_method))

    capture = align_capture(kp)
    raw = PerformancePositions(capture.left_fingertips, capture.frog, capture.tip, None, 30.0)
    spd_gen = load_motion(spd / "cello01_smplx.npz",
                          bow=spd / "cello01_bow_contact_instrument_frame.npz")
    start, cpu = time.perf_counter(), time.process_time()
    result = normalize_capture(kp, NormalizeConfig())
    seconds, cpu = time.perf_counter() - start, time.process_time() - cpu
    if args.out is not None:
        from elgar_phys.motion.file import save_motion

        save_motion(result.motion, args.out)
    columns = {"raw capture": position_metrics(raw, targets)[0],
               "SPD-GEN SMPL-X": position_metrics(motion_positions(spd_gen)[0], targets)[0],
               "elgar-phys normalize": position_metrics(motion_positions(result.motion)[0],
                                                        targets)[0]}
    print(f"cello01, {len(kp)} frames, f0: {targets.source}, "
          f"{targets.voiced.sum()} voiced frames")
    head = "| metric | " + " | ".join(columns) + " |"
    print(head)
    print("| --- |" + " ---: |" * len(columns))
    for key, label in ROWS:
        print(f"| {label} | " + " | ".join(_show(key, c.get(key)) for c in columns.values())
              + " |")
    fit = ", ".join(f"{k} {v:.1f}" for k, v in result.residual_mm.items())
    print(f"\nfit to the capture, median mm: {fit}")
    stages = ", ".join(f"{k} {v:.1f} s" for k, v in result.seconds.items())
    print(f"normalize: {seconds:.1f} s wall, {cpu:.1f} s CPU for {len(kp)} frames ({stages}; "
          f"torch on 1 CPU thread)")


if __name__ == "__main__":
    main()
