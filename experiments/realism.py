"""Does synthetic motion move like a real cellist? Statistics side by side, with their ratio.

Synthetic: the shipped demo performance, or any motion files / folders of them. Real: the shared
sample (SPD-GEN's normalised SMPL-X with the bow of the aligned capture), or `--real FILES`.
A ratio outside [1/1.5, 1.5] is flagged.

    python experiments/realism.py [MOTION_OR_FOLDER ...] [--real M.npz ... --real-bow B.npz]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch

from elgar_phys.check.realism import clip_signals, motion_statistics, ratio_flags
from elgar_phys.cli.check import motion_files
from elgar_phys.errors import UsageError
from elgar_phys.motion.file import MotionError, demo_motion_path, load_motion

ROOT = Path(__file__).resolve().parents[1]
SPD = ROOT.parent / "shared" / "reference" / "spd_cello01"


def _fmt(v: float) -> str:
    if not np.isfinite(v):
        return "—"
    return f"{v:.3f}" if abs(v) < 10 else f"{v:.1f}"


def _statistics(paths: list[Path], bow: Path | None) -> dict[str, float]:
    clips = []
    for p in paths:
        m = load_motion(p)
        if m.bow_dir is None and bow is not None:
            m = load_motion(p, bow=bow)
        if m.bow_dir is None:
            raise UsageError(f"{p}: has no bow (give one with --real-bow)")
        clips.append(clip_signals(m))
    return motion_statistics(clips)


def main(argv: list[str] | None = None) -> int:
    torch.set_num_threads(1)
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("motions", type=Path, nargs="*", help="synthetic motions or folders")
    parser.add_argument("--real", type=Path, nargs="+", default=[SPD / "cello01_smplx.npz"])
    parser.add_argument("--real-bow", type=Path,
                        default=SPD / "cello01_bow_contact_instrument_frame.npz",
                        help="bow for real motions that have none (SPD-GEN's files)")
    parser.add_argument("--factor", type=float, default=1.5)
    args = parser.parse_args(argv)
    try:
        synthetic_files = motion_files(args.motions or [demo_motion_path()])
        real_files = motion_files(args.real)
        synthetic = _statistics(synthetic_files, None)
        real = _statistics(real_files, args.real_bow)
    except (UsageError, MotionError) as err:
        print(f"realism: error: {err}", file=sys.stderr)
        return 2
    flags = ratio_flags(synthetic, real, args.factor)
    shortest = min(load_motion(p).duration_s for p in synthetic_files + real_files)
    print(f"synthetic: {len(synthetic_files)} motion(s) ({synthetic_files[0].name}"
          f"{', …' if len(synthetic_files) > 1 else ''}); real: "
          f"{', '.join(p.name for p in real_files)}")
    print(f"| statistic | synthetic | real | synthetic / real | outside ×{args.factor:g} |")
    print("| --- | ---: | ---: | ---: | :---: |")
    for key, r in real.items():
        ratio, flag = flags[key]
        print(f"| {key} | {_fmt(synthetic[key])} | {_fmt(r)} | {_fmt(ratio)} | "
              f"{'**!**' if flag else ''} |")
    if shortest < 2.0:
        print(f"(a {shortest:.1f} s clip resolves frequencies only to {1 / shortest:.1f} Hz: "
              f"its lowest velocity band reads low)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
