#!/usr/bin/env python3
"""The benchmark of unseen timbres: the project's études in evaluation-only soundfonts.

    .venv/bin/python benchmarks/bench_unseen.py [--model NAME=CHECKPOINT ...] [--seeds 0 1 2]
        [--refine] [--etudes NAME ...] [--voices sf:fluidr3 ...] [--no-conditions]
        [--json rows.json] [--selection]

Every étude (elgar_phys.synth.etudes) is rendered by each evaluation-only soundfont through a
drawn recording chain, generated from that recording as a user's would be, and scored frame by
frame against the written notes. Printed: per model (and --refine) the means over pieces and
seeds, a row per voice family, then a per-piece table (played and implied pitch, FCD, BSD,
written-string agreement, the deepest penetration, the features' f0 on steady frames and the
check's CREPE-full f0). With --selection the training soundfonts play the same études: the
set on which models are compared and chosen, so that the evaluation fonts never take part.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

from elgar_phys.evaluation.unseen import (
    EVALUATION_VOICES,
    SELECTION_VOICES,
    UnseenConfig,
    run_benchmark,
    summarise,
)
from elgar_phys.synth.variants import voice_tag  # a folder name for any label

FIGURES = (("played %", "played_pitch_accuracy", 100), ("implied %", "implied_pitch_accuracy", 100),
           ("FCD mm", "fcd_mm", 1), ("BSD mm", "bsd_mm", 1),
           ("string %", "written_string_agreement", 100),
           ("pen. max mm", "penetration_max_mm", 1), ("pen. frames %", "penetration_frames", 100),
           ("features f0 %", "f0_steady", 100), ("check f0 %", "check_f0_steady", 100))


def table(title: str, groups: dict[str, dict[str, float]]) -> list[str]:
    head = [title, *(f[0] for f in FIGURES)]
    lines = ["| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
    for name, means in groups.items():
        lines.append("| " + " | ".join([name] + [f"{means[key] * scale:.1f}"
                                                 for _, key, scale in FIGURES]) + " |")
    return lines


def model_tables(name: str, rows: list[dict]) -> list[str]:
    """The benchmark's tables for one model's rows: all, per voice, per piece."""
    keys = tuple(f[1] for f in FIGURES)
    seeds = sorted({r.get("seed") for r in rows})
    low = sorted({r["etude"] for r in rows if r.get("played_pitch_accuracy", 1.0) < 0.6})
    return [f"\n{name}: {len(rows)} pieces x seeds {seeds}",
            *table("all", summarise(rows, keys)),
            *table("voice", summarise(rows, keys, by="voice")),
            *table("piece", summarise(rows, keys, by="etude")),
            f"pieces below 60 % played pitch in some voice or seed: {', '.join(low) or 'none'}"]


def print_tables(paths: list[Path]) -> int:
    rows: list[dict] = []
    for path in paths:
        try:
            rows += json.loads(path.read_text())
        except (OSError, ValueError) as err:
            print(f"bench_unseen: error: {path}: {err}", file=sys.stderr)
            return 2
    rows = [{k: (float("nan") if v is None else v) for k, v in r.items()} for r in rows]
    for name in dict.fromkeys(str(r.get("model")) for r in rows):
        print("\n".join(model_tables(name, [r for r in rows if str(r.get("model")) == name])))
    return 0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument("--model", action="append", metavar="NAME=CHECKPOINT",
                        help="default: the shipped model")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0])
    parser.add_argument("--refine", action="store_true", help="generate --refine")
    parser.add_argument("--pitch-decoder", choices=("viterbi", "harmonic", "argmax"),
                        default=None, help="the features' CREPE decoder (default: the model's)")
    parser.add_argument("--refine-pitch", choices=("check", "features"), default=None,
                        help="with --refine: the pitch the projection plays (the check's track "
                             "of the recording or the features' f0; default: generate's)")
    parser.add_argument("--etudes", nargs="+", default=None)
    parser.add_argument("--voices", nargs="+", default=None,
                        help="default: the evaluation-only fonts (with --selection: the "
                             "training fonts)")
    parser.add_argument("--selection", action="store_true",
                        help="the training fonts play the études: the set for choosing a model")
    parser.add_argument("--no-conditions", action="store_true", help="dry, clean recordings")
    parser.add_argument("--steps", type=int, default=50)
    parser.add_argument("--pitch-model", choices=("tiny", "full"), default=None,
                        help="the features' torchcrepe model (default: the checkpoint's)")
    parser.add_argument("--revoice", action="store_true",
                        help="the model hears each recording played again in its own voice")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--json", type=Path, help="write every row here")
    parser.add_argument("--motions", type=Path, metavar="DIR",
                        help="keep every generated motion here (one folder per model), e.g. "
                             "for experiments/realism.py")
    parser.add_argument("--tables", type=Path, nargs="+", metavar="JSON",
                        help="only print the tables of rows that earlier --json runs wrote "
                             "(several files: their rows together, e.g. the two halves of "
                             "the études run side by side)")
    args = parser.parse_args()
    if args.tables:
        return print_tables(args.tables)
    args.voices = args.voices or list(SELECTION_VOICES if args.selection else EVALUATION_VOICES)
    torch.set_num_threads(args.threads)

    from elgar_phys.model.checkpoint import load_checkpoint
    from elgar_phys.pipeline.generate import resolve_checkpoint
    from elgar_phys.synth.sound import available_voices

    missing = [v for v in args.voices if v not in available_voices()]
    if missing:
        print(f"bench_unseen: error: not installed here: {', '.join(missing)}", file=sys.stderr)
        return 2
    models = args.model or [f"shipped={resolve_checkpoint()}"]
    all_rows: list[dict] = []
    started = time.perf_counter()
    for spec in models:
        label, _, path = spec.rpartition("=")
        model = load_checkpoint(path, args.device)
        rows = []
        for seed in args.seeds:
            config = UnseenConfig(etudes=tuple(args.etudes or ()), voices=tuple(args.voices),
                                  conditions=not args.no_conditions, seed=seed,
                                  steps=args.steps, refine=args.refine, device=args.device,
                                  role="selection" if args.selection else "evaluation",
                                  pitch_model=args.pitch_model, revoice=args.revoice,
                                  pitch_decoder=args.pitch_decoder,
                                  refine_pitch=args.refine_pitch)
            rows += [dict(r, seed=seed, model=label or path) for r in run_benchmark(
                model, config, progress=lambda r: print(
                    f"  {r['etude']:<18} {r['voice']:<22} played "
                    f"{r.get('played_pitch_accuracy', float('nan')):.0%} implied "
                    f"{r.get('implied_pitch_accuracy', float('nan')):.0%} features f0 "
                    f"{r.get('f0_steady', float('nan')):.0%}", flush=True),
                motions_dir=args.motions / voice_tag(label or path) if args.motions else None)]
        name = (label or path) + (", --refine" if args.refine else "")
        print("\n".join(model_tables(name, rows)))
        all_rows += rows
    print(f"\n{time.perf_counter() - started:.0f} s")
    if args.json:
        from elgar_phys.core import atomic

        clean = [{k: (None if isinstance(v, float) and not np.isfinite(v) else v)
                  for k, v in r.items()} for r in all_rows]
        atomic.write_text(args.json, json.dumps(clean, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
