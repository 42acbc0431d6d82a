"""Checkpoints against a dataset's held-out pieces, as the paper's Table 1 (plus physics).

    .venv/bin/python experiments/model_table.py --data DIR [--split test] [--refine] \
        --model "HICL + BICL=elgar_phys/data/default_model" [--model NAME=CKPT ...]

Each clip of the split is generated from its recording's features with every checkpoint, then
checked against the recording's f0 (torchcrepe) with the clip's own performance as the reference
for BF1 and BCS. Printed: mean FCD, BSD, BF1, BCS, implied-pitch accuracy, string agreement,
the worst penetration over pair classes (max depth, share of penetrating frames; means over the
clips, then the worst clip's), jerk and played-pitch accuracy, per model; with --refine, each
model's `generate --refine` samples (the defaults) in a second row (--only-refined: that row
alone; --no-repair: without the repair of stuck runs; --guide: with the sampler's physics
guidance, `generate --refine --guide`). --per-clip also prints every clip's
figures, --per-class every pair class's penetration over all clips; --clips limits the split to
the clips named; --revoice generates from each clip's recording played again in the model's
own voice (`generate --revoice`) rather than from the set's features.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch

from elgar_phys.model.diffusion import GUIDANCE

COLUMNS = (("FCD mm", "fcd_mm", 1e0), ("BSD mm", "bsd_mm", 1e0), ("BF1", "bf1", 1e0),
           ("BCS", "bcs", 1e0), ("implied pitch %", "implied_pitch_accuracy", 1e2),
           ("string agreement %", "string_agreement", 1e2))


def held_out(data: Path, split: str) -> list[str]:
    manifest = json.loads((data / "manifest.json").read_text())
    return [c["name"] for c in manifest["clips"] if split in ("all", c["split"])]


def evaluate(data: Path, names: list[str], checkpoint: str, steps: int, guidance: float,
             device: str, refine: bool = False, repair: bool = True, seed: int = 0,
             revoice: bool = False, guide: bool = False) -> list[dict]:
    from elgar_phys.audio.features import FeatureSpec
    from elgar_phys.audio.targets import targets_from_audio
    from elgar_phys.check.measure import CheckConfig, check_motion
    from elgar_phys.model.checkpoint import load_checkpoint
    from elgar_phys.motion.file import load_motion
    from elgar_phys.physics.guidance import GuidanceConfig
    from elgar_phys.pipeline.generate import GenerateConfig, generate_detailed, recording_features

    model = load_checkpoint(checkpoint, device)
    manifest = json.loads((data / "manifest.json").read_text())
    # A model of an older feature version reads the leading columns of the set's features.
    columns = model.feature_spec.dim if model.feature_spec.leads(
        FeatureSpec.from_dict(manifest["feature_spec"])) else None
    rows = []
    for name in names:
        features = np.load(data / "features" / f"{name}.npy").astype(np.float32)[:, :columns]
        if revoice:  # the clip's recording played again in the model's own voice
            features = recording_features(model.feature_spec, data / "clips" / f"{name}.wav",
                                          GenerateConfig(seed=seed, device=device, revoice=True))
        config = GenerateConfig(seed=seed, guidance=guidance, steps=steps, device=device,
                                refine_repair=repair, guide=GuidanceConfig(enabled=guide))
        # The clip's recording goes along, as a user's would: `--refine` plays its pitch.
        motion = generate_detailed(data / "clips" / f"{name}.wav", features, model, config,
                                   refine=refine).motion
        reference = load_motion(data / "clips" / f"{name}.npz")
        targets = targets_from_audio(data / "clips" / f"{name}.wav", motion.num_frames,
                                     motion.fps)
        report = check_motion(motion, targets, reference=reference,
                              config=CheckConfig(with_mujoco=False), name=name)
        row = dict(report.summary)
        depths = [c["max_mm"] for c in report.classes.values()]
        ratios = [c["frame_ratio"] for c in report.classes.values()]
        row["penetration_max_mm"] = float(max(depths, default=0.0))
        row["penetration_frames"] = float(max(ratios, default=0.0))
        row["clip"] = name
        row["frames"] = motion.num_frames
        row["classes"] = {c: (v["max_mm"], v["frame_ratio"]) for c, v in report.classes.items()}
        row["worst_class"] = max(report.classes, key=lambda c: report.classes[c]["max_mm"],
                                 default="")
        rows.append(row)
    return rows


def mean(rows: list[dict], key: str) -> float:
    values = [r[key] for r in rows if r.get(key) is not None and np.isfinite(r[key])]
    return float(np.mean(values)) if values else float("nan")


def class_table(label: str, rows: list[dict]) -> list[str]:
    """Every pair class over all clips: the deepest frame, the mean of the clips' deepest, and
    the share of all frames that penetrate."""
    total = sum(r["frames"] for r in rows)
    lines = [f"{label}, by pair class:", "| pair class | deepest mm | mean of clips' deepest mm "
             "| frames % |", "| --- | ---: | ---: | ---: |"]
    for name in dict.fromkeys(c for r in rows for c in r["classes"]):
        depths = [r["classes"][name][0] for r in rows if name in r["classes"]]
        frames = sum(r["classes"][name][1] * r["frames"] for r in rows if name in r["classes"])
        lines.append(f"| {name} | {max(depths):.1f} | {np.mean(depths):.1f} | "
                     f"{100 * frames / total:.1f} |")
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, required=True)
    parser.add_argument("--split", default="test",
                        help="train | val | test | all (a set built with another seed)")
    parser.add_argument("--model", action="append", required=True, metavar="NAME=CHECKPOINT")
    parser.add_argument("--steps", type=int, default=50)
    parser.add_argument("--seed", type=int, default=0, help="the samples' seed")
    parser.add_argument("--guidance", type=float, default=GUIDANCE)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--refine", action="store_true",
                        help="a second row per model: generate --refine with its defaults")
    parser.add_argument("--no-repair", action="store_true",
                        help="refine without GenerateConfig.refine_repair (stuck runs' repair)")
    parser.add_argument("--only-refined", action="store_true", help="skip the plain rows")
    parser.add_argument("--guide", action="store_true",
                        help="refine with the sampler's physics guidance (generate --guide)")
    parser.add_argument("--revoice", action="store_true",
                        help="generate from each recording played again in the model's voice")
    parser.add_argument("--clips", nargs="+", default=None, help="only these clips of the split")
    parser.add_argument("--per-clip", action="store_true", help="also every clip's figures")
    parser.add_argument("--per-class", action="store_true",
                        help="also every pair class's penetration over all clips")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    names = [n for n in held_out(args.data, args.split) if not args.clips or n in args.clips]
    if not names:
        raise SystemExit(f"{args.data}: no clips in split {args.split!r}")
    header = ["model", *(c[0] for c in COLUMNS), "penetration max mm", "penetrating frames %",
              "worst clip: max mm", "worst clip: frames %", "jerk m/s³", "played pitch %"]
    lines = ["| " + " | ".join(header) + " |", "|" + " --- |" * len(header)]
    start = time.perf_counter()
    classes: list[str] = []
    for spec in args.model:
        label, _, checkpoint = spec.rpartition("=")
        modes = (True,) if args.only_refined else (False, True) if args.refine else (False,)
        for refine in modes:
            rows = evaluate(args.data, names, checkpoint, args.steps, args.guidance,
                            args.device, refine, not args.no_repair, args.seed, args.revoice,
                            args.guide)
            cells = [(label or checkpoint) + (", --revoice" if args.revoice else "")
                     + (", --refine" if refine else "")
                     + (" (no repair)" if refine and args.no_repair else "")
                     + (" (guided)" if refine and args.guide else "")]
            cells += [f"{mean(rows, key) * scale:.2f}" if key in ("bf1", "bcs")
                      else f"{mean(rows, key) * scale:.1f}" for _, key, scale in COLUMNS]
            cells += [f"{mean(rows, 'penetration_max_mm'):.1f}",
                      f"{100 * mean(rows, 'penetration_frames'):.1f}",
                      f"{max(r['penetration_max_mm'] for r in rows):.1f}",
                      f"{100 * max(r['penetration_frames'] for r in rows):.2f}",
                      f"{mean(rows, 'jerk_m_s3'):.0f}",
                      f"{100 * mean(rows, 'played_pitch_accuracy'):.1f}"]
            lines.append("| " + " | ".join(cells) + " |")
            if args.per_class:
                classes += class_table(cells[0], rows)
            if args.per_clip:
                for r in rows:
                    print(f"{cells[0]}: {r['clip']} FCD {r['fcd_mm']:.2f} BSD {r['bsd_mm']:.2f} "
                          f"BF1 {r['bf1']:.3f} BCS {r['bcs']:.3f} pitch "
                          f"{r['implied_pitch_accuracy']:.1%} worst {r['worst_class']} "
                          f"{r['penetration_max_mm']:.1f} mm, {r['penetration_frames']:.2%} "
                          f"of frames, jerk {r['jerk_m_s3']:.0f}", flush=True)
    print(f"{len(names)} {args.split} clips (pieces) of {args.data}, "
          f"DDIM {args.steps}, w = {args.guidance}, seed {args.seed}, "
          f"{time.perf_counter() - start:.0f} s")
    print("\n".join(lines))
    if classes:
        print("\n".join(classes))


if __name__ == "__main__":
    main()
