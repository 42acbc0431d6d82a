"""Speed of the synthetic cello voices, and how well a pitch tracker recovers their pitch.

    python benchmarks/bench_sound.py [--seconds 60] [--repeats 5] [--phrases 12] [--notes 40]
                                  [--planned 12] [--planned-seconds 20] [--sr 16000]
                                  [--model tiny] [--skip-recovery]

Speed: one random phrase of about SECONDS, rendered REPEATS times per voice after a warm-up;
the best CPU time (process time, one thread) and wall time give "x real time". The first render
of a new instrument body (cached per process afterwards) is timed apart.

Recovery: PHRASES random phrases of NOTES notes (C2..A5, open strings, slurs, rests, all
dynamics) per voice, tracked with CREPE (torchcrepe's shipped weights, PitchConfig model
MODEL); the share of frames tracked voiced and within 50 cents of the controls' f0, over the
steady frames (one frame away from note edges) and over all sounding frames. The same for
PLANNED clips of generated scores as the performance planner (synth.score, synth.plan) plays
them.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np
import torch
from timing import add_repeats, best_of

from elgar_phys.audio.f0 import PitchConfig
from elgar_phys.synth.body_resonance import body_impulse_response, body_response
from elgar_phys.synth.phrases import controls_from_notes, f0_recovery, random_notes
from elgar_phys.synth.sound import VOICES, render_audio


def phrase_of(seconds: float, seed: int):
    rng = np.random.default_rng(seed)
    notes = []
    while sum(n.seconds for n in notes) < seconds:
        notes += random_notes(rng, 10)
    return controls_from_notes(notes)


def bench_speed(seconds: float, repeats: int, sr: int) -> None:
    controls = phrase_of(seconds, 0)
    duration = len(controls) / controls.fps
    print(f"speed: {duration:.1f} s phrase at {sr} Hz, best of {repeats}, one thread")
    for voice in VOICES:
        body_impulse_response.cache_clear()
        body_response.cache_clear()
        start = time.process_time()
        render_audio(controls, sr, voice, 0)
        cold = time.process_time() - start
        best = best_of(lambda v=voice: render_audio(controls, sr, v, 0), repeats)
        print(f"  {voice:10s} {duration / best.cpu:7.0f}x real time (CPU)  "
              f"{duration / best.wall:7.0f}x (wall)  first render with a new body "
              f"{duration / cold:5.0f}x (CPU)")


def random_phrases(count: int, notes: int):
    for i in range(count):
        yield controls_from_notes(random_notes(np.random.default_rng(1000 + i), notes))


def planned_phrases(count: int, seconds: float):
    """Controls of generated scores as the performance planner plays them."""
    from elgar_phys.synth.plan import plan_performance
    from elgar_phys.synth.score import ScoreConfig, generate_score

    for i in range(count):
        score = generate_score(np.random.default_rng([2000, i]), ScoreConfig(duration_s=seconds))
        yield plan_performance(score, 30.0).controls


def bench_recovery(label: str, make_phrases, sr: int, model: str) -> None:
    config = PitchConfig(method="crepe", model=model)
    print(f"f0 recovery, {label}: crepe-{model}, voiced and within 50 cents")
    for voice in VOICES:
        hit_steady = n_steady = hit_all = n_all = 0
        worst = 1.0
        seconds = 0.0
        for i, controls in enumerate(make_phrases()):
            seconds += len(controls) / controls.fps
            result = f0_recovery(controls, render_audio(controls, sr, voice, i), sr, config)
            steady, sounding = result["steady_frames"], int(controls.sounding.sum())
            hit_steady += result["steady"] * steady
            n_steady += steady
            hit_all += result["sounding"] * sounding
            n_all += sounding
            worst = min(worst, result["steady"])
        print(f"  {voice:10s} steady frames {100 * hit_steady / n_steady:6.2f} % of {n_steady}"
              f"  (worst phrase {100 * worst:.1f} %)   all sounding frames "
              f"{100 * hit_all / n_all:6.2f} % of {n_all}   ({seconds:.0f} s of audio)",
              flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=60.0)
    add_repeats(parser, 5)
    parser.add_argument("--phrases", type=int, default=12)
    parser.add_argument("--notes", type=int, default=40)
    parser.add_argument("--planned", type=int, default=12,
                        help="clips of generated scores as planned (0: none)")
    parser.add_argument("--planned-seconds", type=float, default=20.0)
    parser.add_argument("--sr", type=int, default=16000)
    parser.add_argument("--model", choices=("tiny", "full"), default="tiny")
    parser.add_argument("--skip-recovery", action="store_true")
    args = parser.parse_args()
    torch.set_num_threads(1)
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    bench_speed(args.seconds, args.repeats, args.sr)
    if args.skip_recovery:
        return
    bench_recovery(f"{args.phrases} random phrases x {args.notes} notes (C2..A5)",
                   lambda: random_phrases(args.phrases, args.notes), args.sr, args.model)
    if args.planned:
        bench_recovery(f"{args.planned} planned scores x {args.planned_seconds:g} s",
                       lambda: planned_phrases(args.planned, args.planned_seconds), args.sr,
                       args.model)


if __name__ == "__main__":
    main()
