"""Checkpoints on the shared real recording, with the real performance as the reference.

    .venv/bin/python experiments/real_recording_table.py [--reference ../shared/reference] \
        [--model NAME=CHECKPOINT ...] [--refine] [--seed S] [--revoice]

Each model generates from `spd_cello01/cello01.wav` (seed 0 unless --seed, DDIM 50, w 2); the
sample is checked against the recording's f0 (torchcrepe) and, for BF1 and BCS, against the
captured performance (`cello01_smplx.npz` with the bow of
`cello01_bow_contact_instrument_frame.npz`). The first row is that performance itself. With
--refine each model has a second row: `generate --refine`.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import torch

from elgar_phys.model.diffusion import GUIDANCE

ROOT = Path(__file__).resolve().parents[1]
COLUMNS = (("FCD mm", "fcd_mm", 1.0, ".2f"), ("BSD mm", "bsd_mm", 1.0, ".2f"),
           ("BF1", "bf1", 1.0, ".2f"), ("BCS", "bcs", 1.0, ".2f"),
           ("implied pitch %", "implied_pitch_accuracy", 100.0, ".1f"),
           ("string agreement %", "string_agreement", 100.0, ".1f"),
           ("jerk m/s³", "jerk_m_s3", 1.0, ".0f"))


def row(label: str, report) -> str:
    s = report.summary
    cells = [label] + [format(s[key] * scale, fmt) if s.get(key) is not None else "—"
                       for _, key, scale, fmt in COLUMNS]
    worst = max(report.classes.values(), key=lambda c: c["max_mm"], default=None)
    cells.append(f"{worst['max_mm']:.1f}" if worst else "—")
    return "| " + " | ".join(cells) + " |"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--reference", type=Path, default=ROOT.parent / "shared" / "reference")
    parser.add_argument("--model", action="append", default=None, metavar="NAME=CHECKPOINT",
                        help="default: the shipped model")
    parser.add_argument("--refine", action="store_true")
    parser.add_argument("--guidance", type=float, default=GUIDANCE, help="CFG weight w")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--seed", type=int, default=0, help="the samples' seed")
    parser.add_argument("--revoice", action="store_true",
                        help="each model hears the recording played again in its own voice")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)

    from elgar_phys.audio.targets import targets_from_audio, targets_window
    from elgar_phys.check.measure import CheckConfig, check_motion
    from elgar_phys.model.checkpoint import load_checkpoint
    from elgar_phys.motion.file import load_motion
    from elgar_phys.pipeline.generate import default_model_dir, generate

    spd = args.reference / "spd_cello01"
    wav = spd / "cello01.wav"
    real = load_motion(spd / "cello01_smplx.npz",
                       bow=spd / "cello01_bow_contact_instrument_frame.npz")
    config = CheckConfig(with_mujoco=False)
    header = ["motion", *(c[0] for c in COLUMNS), "penetration max mm"]
    lines = ["| " + " | ".join(header) + " |", "|" + " --- |" * len(header)]
    targets = targets_from_audio(wav, real.num_frames, real.fps)
    lines.append(row("captured performance", check_motion(real, targets, reference=real,
                                                           config=config)))
    for spec in args.model or [f"shipped={default_model_dir()}"]:
        label, _, path = spec.rpartition("=")
        model = load_checkpoint(path, "cpu")
        for refine in (False, True) if args.refine else (False,):
            motion = generate(wav, checkpoint=model, refine=refine, guidance=args.guidance,
                              seed=args.seed, revoice=args.revoice)
            n = min(motion.num_frames, real.num_frames)  # the recording's f0 is computed once
            report = check_motion(motion.slice(0, n), targets_window(targets, 0, n),
                                  reference=real.slice(0, n), config=config)
            lines.append(row((label or path) + (", --refine" if refine else ""), report))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
