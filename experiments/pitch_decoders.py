"""CREPE's decoders against the written notes of the études played by sampled cellos.

    .venv/bin/python experiments/pitch_decoders.py render --selection --out DIR   # training fonts
    .venv/bin/python experiments/pitch_decoders.py render --out DIR               # evaluation fonts
    .venv/bin/python experiments/pitch_decoders.py table DIR [--per-piece]

`render` plays every étude in each font through its drawn room (as benchmarks/bench_unseen.py
does) and keeps CREPE full's and tiny's activations per piece (one `.npz` each); `table`
decodes them with every decoder of `PitchConfig.decoder` and prints, over the steady frames of
the written notes, the share tracked voiced and within 50 cents (what bench_unseen.py calls the
f0's accuracy), the share left unvoiced, the share voiced off the note, the share of the
rests' frames called voiced, and the check's view: the share of steady frames it would mark
unsure (`targets.UNSURE_BELOW`) and how many of those it keeps are right. The selection set
(training fonts) chooses; the evaluation fonts only measure.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

DECODERS = ("viterbi", "harmonic")
MODELS = ("tiny", "full")


def render(args: argparse.Namespace) -> int:
    from elgar_phys.audio.decode import PITCH_SR, resample
    from elgar_phys.audio.f0 import PitchConfig, crepe_activations, n_frames
    from elgar_phys.evaluation.unseen import (
        EVALUATION_VOICES,
        SELECTION_VOICES,
        UnseenConfig,
        render_piece,
    )
    from elgar_phys.synth.etudes import etude_names
    from elgar_phys.synth.phrases import steady_frames

    voices = SELECTION_VOICES if args.selection else EVALUATION_VOICES
    config = UnseenConfig(voices=voices, role="selection" if args.selection else "evaluation")
    args.out.mkdir(parents=True, exist_ok=True)
    for voice in voices:
        for etude in etude_names():
            file = args.out / f"{voice.replace(':', '_')}__{etude}.npz"
            if file.exists():
                continue
            piece = render_piece(etude, voice, config)
            audio = resample(piece.audio.astype(np.float32), piece.sample_rate, PITCH_SR)
            count = n_frames(len(piece.audio), piece.sample_rate, config.fps)
            arrays = {f"acts_{m}": crepe_activations(audio, count, PitchConfig(model=m))
                      for m in MODELS}
            np.savez(file, samples=audio, written=piece.plan.controls.f0_hz,
                     steady=steady_frames(piece.plan.controls), **arrays)
            print(f"  {file.stem}", flush=True)
    return 0


def score(f0: np.ndarray, voiced: np.ndarray, confidence: np.ndarray, written: np.ndarray,
          steady: np.ndarray) -> dict[str, float]:
    from elgar_phys.audio.targets import UNSURE_BELOW
    from elgar_phys.core.pitch import within_cents

    n = min(len(written), len(f0))
    f0, voiced, written, steady = f0[:n], voiced[:n], written[:n], steady[:n]
    right = voiced & within_cents(f0, written, 50.0)
    rests = written <= 0
    sure = voiced & (confidence[:n] >= UNSURE_BELOW)  # what the check keeps
    return {"right": right[steady].mean(), "unvoiced": (~voiced)[steady].mean(),
            "off": (voiced & ~right)[steady].mean(),
            "rests_voiced": voiced[rests].mean() if rests.any() else np.nan,
            "unsure": (voiced & ~sure)[steady].mean(),
            "sure_right": right[steady & sure].mean() if (steady & sure).any() else np.nan}


def table(args: argparse.Namespace) -> int:
    from elgar_phys.audio.f0 import PitchConfig, track_from_activations

    files = sorted(args.tracks.glob("*.npz"))
    if not files:
        print(f"no pieces in {args.tracks}")
        return 2
    print("| tracker | decoder | pieces | right % | worst piece % | pieces under 97 % "
          "| unvoiced % | off the note % | rests voiced % | unsure % | sure frames right % |")
    print("| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
    per_piece = []
    for model in MODELS:
        for decoder in DECODERS:
            config = PitchConfig(model=model, decoder=decoder)
            rows = []
            for file in files:
                with np.load(file, allow_pickle=False) as d:
                    track = track_from_activations(d[f"acts_{model}"], d["samples"], config)
                    rows.append(score(track.f0_hz, track.voiced, track.confidence,
                                      d["written"], d["steady"]))
            right = np.array([r["right"] for r in rows])
            mean = {k: 100 * np.nanmean([r[k] for r in rows]) for k in rows[0]}
            print(f"| CREPE {model} | {decoder} | {len(rows)} | {mean['right']:.1f} | "
                  f"{100 * right.min():.1f} | {int((right < 0.97).sum())} | "
                  f"{mean['unvoiced']:.1f} | {mean['off']:.1f} | {mean['rests_voiced']:.1f} | "
                  f"{mean['unsure']:.1f} | {mean['sure_right']:.1f} |")
            per_piece.append((f"{model} {decoder}", right))
    if args.per_piece:
        print()
        print("| piece | " + " | ".join(name for name, _ in per_piece) + " |")
        print("| --- |" + " ---: |" * len(per_piece))
        for i, file in enumerate(files):
            print(f"| {file.stem.replace('__', ' ')} | "
                  + " | ".join(f"{100 * r[i]:.1f}" for _, r in per_piece) + " |")
    return 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="command", required=True)
    p = sub.add_parser("render")
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--selection", action="store_true", help="the training fonts")
    p.set_defaults(run=render)
    p = sub.add_parser("table")
    p.add_argument("tracks", type=Path)
    p.add_argument("--per-piece", action="store_true")
    p.set_defaults(run=table)
    args = ap.parse_args()
    return args.run(args)


if __name__ == "__main__":
    raise SystemExit(main())
