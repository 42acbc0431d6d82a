#!/usr/bin/env python3
"""When is the check's pitch tracker wrong, and can it tell? Rules for "unsure" frames, measured
against the written notes of the études.

    .venv/bin/python experiments/pitch_certainty.py track --out tracks.npz [--selection]
        [--etudes NAME ...] [--voices sf:NAME ...]
    .venv/bin/python experiments/pitch_certainty.py rules tracks.npz
    .venv/bin/python experiments/pitch_certainty.py lag tracks.npz
    .venv/bin/python experiments/pitch_certainty.py pieces tracks.npz

`track` renders every étude in each soundfont through its drawn recording chain (as
benchmarks/bench_unseen.py does) and stores the written f0, the steady frames, and CREPE full's
and tiny's f0, voicing and confidence (full's also without the low notes' subharmonic check,
from the same pass of the network). `rules` prints, per rule, the share of the voiced steady
frames it calls unsure and how often the remaining ("sure") frames are within 50 cents of the
written note, overall and in the worst piece. With --selection the training fonts play (the set
on which a rule may be chosen); without it the evaluation-only fonts, for measuring one. The
check's rule (`VerdictConfig.unsure_below`) is the confidence one chosen here. `lag` prints the
errors by the frame of the written note they fall in, `pieces` each piece's share right with and
without the low notes' check.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

from elgar_phys.core.pitch import within_cents
from elgar_phys.evaluation.unseen import (
    EVALUATION_VOICES,
    SELECTION_VOICES,
    STEADY_TOLERANCE_CENTS,
    UnseenConfig,
    render_piece,
)


def track(args: argparse.Namespace) -> int:
    from elgar_phys.audio.decode import PITCH_SR, resample
    from elgar_phys.audio.f0 import (
        PitchConfig,
        crepe_activations,
        n_frames,
        track_from_activations,
    )
    from elgar_phys.synth.etudes import etude_names
    from elgar_phys.synth.phrases import steady_frames

    voices = args.voices or list(SELECTION_VOICES if args.selection else EVALUATION_VOICES)
    config = UnseenConfig(voices=tuple(voices), role="selection" if args.selection
                          else "evaluation")
    out: dict[str, np.ndarray] = {}
    names = []
    for etude in args.etudes or etude_names():
        for voice in voices:
            piece = render_piece(etude, voice, config)
            key = f"{etude}|{voice}"
            names.append(key)
            out[f"{key}|written"] = piece.plan.controls.f0_hz.astype(np.float32)
            out[f"{key}|steady"] = steady_frames(piece.plan.controls)
            audio = resample(np.asarray(piece.audio, dtype=np.float32), piece.sample_rate,
                             PITCH_SR)
            count = n_frames(len(piece.audio), piece.sample_rate, config.fps)
            for model in ("full", "tiny"):
                pitch = PitchConfig(model=model, fps=config.fps)
                acts = crepe_activations(audio, count, pitch)
                t = track_from_activations(acts, audio, pitch)
                out[f"{key}|{model}_f0"] = t.f0_hz
                out[f"{key}|{model}_conf"] = t.confidence
                out[f"{key}|{model}_voiced"] = t.voiced
                if model == "full":  # the same pass without the low notes' check
                    plain = replace(pitch, subharmonic_check=False)
                    out[f"{key}|full_unchecked_f0"] = track_from_activations(acts, audio,
                                                                             plain).f0_hz
            print(f"  {key}", flush=True)
    out["names"] = np.array(names)
    np.savez_compressed(args.out, **out)
    return 0


def _near_a_change(f0: np.ndarray, frames: int) -> np.ndarray:
    """Frames within `frames` of one where the track moves by more than the tolerance."""
    moved = np.r_[False, ~within_cents(f0[1:], f0[:-1], STEADY_TOLERANCE_CENTS)]
    return np.convolve(moved.astype(float), np.ones(2 * frames + 1), "same") > 0


RULES = {
    "none": lambda d: np.zeros_like(d["full_voiced"]),
    "confidence < 0.7": lambda d: d["full_conf"] < 0.7,
    "confidence < 0.8": lambda d: d["full_conf"] < 0.8,
    "full and tiny disagree": lambda d: ~within_cents(d["full_f0"], d["tiny_f0"],
                                                      STEADY_TOLERANCE_CENTS),
    "disagree or confidence < 0.7": lambda d: ~within_cents(d["full_f0"], d["tiny_f0"],
                                                            STEADY_TOLERANCE_CENTS)
    | (d["full_conf"] < 0.7),
    "confidence < 0.7 or within 1 frame of a pitch change": lambda d: (d["full_conf"] < 0.7)
    | _near_a_change(d["full_f0"], 1),
    "confidence < 0.7 or within 2 frames of a pitch change": lambda d: (d["full_conf"] < 0.7)
    | _near_a_change(d["full_f0"], 2),
}


def rules(args: argparse.Namespace) -> int:
    data = np.load(args.tracks, allow_pickle=False)
    names = [str(n) for n in data["names"]]
    print("| rule | unsure % of voiced steady frames | sure frames right % | worst piece % "
          "| pieces under 97 % |")
    print("| --- | ---: | ---: | ---: | ---: |")
    rows = [(rule, flag, "full_f0") for rule, flag in RULES.items()]
    if f"{names[0]}|full_unchecked_f0" in data:  # tracks stored before the check lack it
        rows.insert(1, ("none, without the low notes' check", RULES["none"],
                        "full_unchecked_f0"))
    for rule, flag, f0_key in rows:
        right = total = unsure = voiced_all = 0
        worst, under = 1.0, 0
        for key in names:
            d = {k: data[f"{key}|{k}"] for k in ("written", "steady", "full_conf",
                                                  "full_voiced", "tiny_f0")}
            d["full_f0"] = data[f"{key}|{f0_key}"]
            n = min(len(d["written"]), len(d["full_f0"]))
            d = {k: v[:n] for k, v in d.items()}
            voiced = d["steady"] & d["full_voiced"]
            sure = voiced & ~flag(d)
            ok = within_cents(d["full_f0"], d["written"], STEADY_TOLERANCE_CENTS)
            voiced_all += voiced.sum()
            unsure += (voiced & ~sure).sum()
            right += (ok & sure).sum()
            total += sure.sum()
            if sure.any():
                share = (ok & sure).sum() / sure.sum()
                worst = min(worst, share)
                under += share < 0.97
        print(f"| {rule} | {100 * unsure / max(voiced_all, 1):.1f} | "
              f"{100 * right / max(total, 1):.1f} | {100 * worst:.1f} | {under} of "
              f"{len(names)} |")
    return 0


def pieces(args: argparse.Namespace) -> int:
    """Per piece, the share of voiced steady frames within 50 cents of the written note, with
    and without the low notes' check."""
    data = np.load(args.tracks, allow_pickle=False)
    print("| piece | font | with the check % | without % |")
    print("| --- | --- | ---: | ---: |")
    for key in (str(n) for n in data["names"]):
        written, steady = data[f"{key}|written"], data[f"{key}|steady"]
        voiced = data[f"{key}|full_voiced"]
        shares = []
        for f0_key in ("full_f0", "full_unchecked_f0"):
            f0 = data[f"{key}|{f0_key}"]
            n = min(len(written), len(f0))
            counted = steady[:n] & voiced[:n]
            ok = within_cents(f0[:n], written[:n], STEADY_TOLERANCE_CENTS)
            shares.append(100 * ok[counted].mean() if counted.any() else float("nan"))
        etude, voice = key.split("|")
        print(f"| {etude} | {voice} | {shares[0]:.1f} | {shares[1]:.1f} |")
    return 0


HARMONIC_RATIOS = (2.0, 3.0, 4.0, 0.5)


def lag(args: argparse.Namespace) -> int:
    """Errors by the frame of the written note they fall in: a tracker that follows the
    previous note into the next one (a slow attack, a long release, the room) errs early."""
    data = np.load(args.tracks, allow_pickle=False)
    names = [str(n) for n in data["names"]]
    last = 8
    wrong, total = np.zeros(last + 1), np.zeros(last + 1)
    jumps = 0
    for key in names:
        written, steady = data[f"{key}|written"], data[f"{key}|steady"]
        f0, voiced = data[f"{key}|full_f0"], data[f"{key}|full_voiced"]
        n = min(len(written), len(f0))
        written, steady, f0, voiced = written[:n], steady[:n], f0[:n], voiced[:n]
        starts = np.flatnonzero(np.r_[True, np.diff(written) != 0])
        frame = np.arange(n) - starts[np.searchsorted(starts, np.arange(n), side="right") - 1]
        counted = steady & voiced & (written > 0)
        ok = within_cents(f0, written, STEADY_TOLERANCE_CENTS)
        bucket = np.minimum(frame, last)
        np.add.at(total, bucket[counted], 1)
        np.add.at(wrong, bucket[counted & ~ok], 1)
        for ratio in HARMONIC_RATIOS:
            jumps += int((counted & within_cents(f0, written * ratio,
                                                 STEADY_TOLERANCE_CENTS)).sum())
    print("| frame of the note | steady voiced frames | tracked off the written note % |")
    print("| --- | ---: | ---: |")
    for k in range(last + 1):
        if total[k]:
            label = f"{k} and later" if k == last else str(k)
            print(f"| {label} | {int(total[k])} | {100 * wrong[k] / total[k]:.1f} |")
    print(f"{int(wrong.sum())} of {int(total.sum())} frames off the written note; {jumps} of "
          "them an octave, a twelfth or two octaves up, or an octave down")
    return 0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("track")
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--selection", action="store_true")
    p.add_argument("--etudes", nargs="+")
    p.add_argument("--voices", nargs="+")
    p.set_defaults(func=track)
    p = sub.add_parser("rules")
    p.add_argument("tracks", type=Path)
    p.set_defaults(func=rules)
    p = sub.add_parser("pieces")
    p.add_argument("tracks", type=Path)
    p.set_defaults(func=pieces)
    p = sub.add_parser("lag")
    p.add_argument("tracks", type=Path)
    p.set_defaults(func=lag)
    args = parser.parse_args()
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
