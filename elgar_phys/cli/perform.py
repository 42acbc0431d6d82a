"""`elgar-phys perform`: play a MIDI score (or a generated one) with the IK performer."""

from __future__ import annotations

import argparse
import warnings
from pathlib import Path

from elgar_phys.errors import UsageError


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "perform", help="play a MIDI score (or a generated piece) with the IK performer",
        description="Fingers and bows the score, solves the whole-body motion (slow on a CPU; "
                    "--device cuda solves on a GPU) and writes it; --audio also renders the "
                    "sound.")
    p.add_argument("score", type=Path, nargs="?", default=None, help="MIDI file (.mid)")
    p.add_argument("--generate", type=float, default=None, metavar="SECONDS",
                   help="perform a generated piece of this length instead of a MIDI file")
    p.add_argument("-o", "--output", type=Path, required=True, help="motion .npz to write")
    p.add_argument("--audio", type=Path, default=None, help="also write the sound (.wav)")
    p.add_argument("--voice", default="bowed", help="synthesiser voice: bowed | helmholtz")
    p.add_argument("--seed", type=int, default=0, help="seed of the generated piece and voice")
    p.add_argument("--fps", type=float, default=30.0)
    p.add_argument("--iterations", type=int, default=None,
                   help="IK iterations (default: the performer's)")
    p.add_argument("--device", default="cpu", help="the performer's torch device (cpu, cuda)")
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=run)


def _check_args(args: argparse.Namespace) -> None:
    if (args.score is None) == (args.generate is None):
        raise UsageError("give a MIDI file or --generate SECONDS (one of them)")
    if args.generate is not None and not 0 < args.generate <= 3600:
        raise UsageError("--generate takes a length in seconds, 0 < SECONDS <= 3600")
    if args.iterations is not None and args.iterations < 1:
        raise UsageError("--iterations must be at least 1")
    if not args.fps > 0:
        raise UsageError("--fps must be positive")
    for out in (args.output, args.audio):
        if out is None:
            continue
        if args.score is not None and out.resolve() == args.score.resolve():
            raise UsageError(f"{out}: refusing to overwrite the score")
        if not out.parent.exists():
            raise UsageError(f"{out.parent}: output folder does not exist")
    if args.audio is not None and args.audio.resolve() == args.output.resolve():
        raise UsageError("--audio and -o must be different files")


def run(args: argparse.Namespace) -> int:
    import sys
    from dataclasses import replace

    import numpy as np
    import torch

    from elgar_phys.motion.file import save_motion
    from elgar_phys.synth.performer import PerformerConfig, perform
    from elgar_phys.synth.plan import plan_performance
    from elgar_phys.synth.score import ScoreConfig, generate_score, score_from_midi
    from elgar_phys.synth.sound import available_voices, render_audio, write_wav

    _check_args(args)
    if args.audio is not None and args.voice not in available_voices():
        raise UsageError(f"unknown voice {args.voice!r}; choose one of "
                         f"{', '.join(available_voices())}")
    if args.score is not None:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            score = score_from_midi(args.score)
        for w in caught:
            print(f"elgar-phys: warning: {w.message}", file=sys.stderr)
    else:
        score = generate_score(np.random.default_rng(args.seed),
                               ScoreConfig(duration_s=args.generate))
    try:
        plan = plan_performance(score, fps=args.fps)
    except ValueError as err:  # a pitch no string reaches
        raise UsageError(str(err)) from None
    if args.device.startswith("cuda") and not torch.cuda.is_available():
        raise UsageError("--device cuda: no CUDA device is available")
    config = PerformerConfig(fps=args.fps, progress=not args.no_progress, device=args.device)
    if args.iterations is not None:
        config = replace(config, iterations=args.iterations)
    print(f"{len(plan.notes)} notes, {plan.num_frames} frames ({score.duration_s:.1f} s at "
          f"{score.tempo_bpm:g} bpm); solving the motion ...", file=sys.stderr)
    motion = perform(plan.targets, config)
    out = save_motion(motion, args.output)
    written = [str(out)]
    if args.audio is not None:
        sr = 16000
        samples = render_audio(plan.controls, sr=sr, voice=args.voice, seed=args.seed)
        written.append(str(write_wav(args.audio, samples, sr)))
    print(f"wrote {', '.join(written)}")
    return 0
