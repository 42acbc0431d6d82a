"""Refinement time per second of motion, for both SDF modes, in one run.

    python benchmarks/bench_refine.py [--seconds 10] [--steps 40] [--threads 1]
                                      [--device cpu|cuda] [--budget 300]

The built-in demo performance is tiled back and forth to the requested length and its audio
targets are shifted a semitone up on every other note, so the left hand has work to do in every
stopped note; each mode then runs exactly `--steps` L-BFGS iterations (no early stop). Kernel
compilation and imports are excluded (one warm-up refinement of a second first). `--device`
is RefineConfig.device (torch FK and objective, their warp queries and the checks' warp
queries). `--budget N` adds a row for the solve as `elgar-phys refine` runs it: tangent-plane
SDF costs, a check every 20 steps from the first, stopped once the refinement's thresholds
hold, at most N steps.

    python benchmarks/bench_refine.py --generate [--audio demo PATH ...] [--max-seconds 20]

`generate --refine` against plain generation with the shipped model (or `--checkpoint`), in one
run per recording: plain, post-hoc projection only (the default), guided sampling + post-hoc
projection, and guided sampling alone (`--refine-steps 0`). Features are computed once and cut
to `--max-seconds`; their time counts towards generation. The check's pitch track of the
recording is made first (the check after a generation makes it anyway; the projection plays it)
and every row is measured against it. Prints the check's figures (without MuJoCo), the
projection steps taken and the objective per frame of each result, the time of
each part, and what guidance and projection add to the plain generation time (the target: at
most 50 %).
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch
from timing import add_threads, set_torch_threads

from elgar_phys.audio.targets import targets_for_motion, targets_from_f0
from elgar_phys.motion.file import Motion, load_motion
from elgar_phys.physics.objective import ObjectiveConfig
from elgar_phys.physics.refine import RefineConfig, refine_motion


def tiled_demo(frames: int) -> Motion:
    from elgar_phys.motion.file import demo_motion_path

    m = load_motion(demo_motion_path())
    reps = int(np.ceil(frames / m.num_frames))
    idx = np.concatenate([np.arange(m.num_frames)[:: (1 if k % 2 == 0 else -1)]
                          for k in range(reps)])[:frames]
    return Motion(poses=m.poses[idx], trans=m.trans[idx], betas=m.betas, fps=m.fps,
                  bow_dir=m.bow_dir[idx], contact_string=m.contact_string[idx],
                  contact_fraction=m.contact_fraction[idx])


def shifted_targets(m: Motion):
    f0 = targets_for_motion(m).f0_hz.copy()
    note = np.cumsum(np.r_[0, np.abs(np.diff(f0)) > 1e-6])
    f0 = np.where(note % 2 == 1, f0 * 2.0 ** (1 / 12), f0)
    return targets_from_f0(f0)


def _generate_modes(args) -> dict[str, dict]:
    """GenerateConfig overrides and the refine flag of each compared mode."""
    from elgar_phys.physics.guidance import GuidanceConfig

    guide = GuidanceConfig(enabled=True, **{k: v for k, v in (
        ("strength", args.guide_strength), ("schedule", args.guide_schedule),
        ("start", args.guide_start), ("every", args.guide_every),
        ("max_norm", args.guide_max_norm)) if v is not None})
    steps = {} if args.refine_steps is None else {"refine_steps": args.refine_steps}
    if args.refine_round_steps is not None:
        steps["refine_round_steps"] = args.refine_round_steps
    if args.refine_min_steps is not None:
        steps["refine_min_steps"] = args.refine_min_steps
    return {"plain": {"refine": False, "config": {}},
            "post-hoc only": {"refine": True,
                              "config": {"guide": GuidanceConfig(enabled=False), **steps}},
            "guided + post-hoc": {"refine": True, "config": {"guide": guide, **steps}},
            "guided only": {"refine": True, "config": {"guide": guide, "refine_steps": 0}}}


def _figures(motion: Motion, targets) -> dict[str, float]:
    from elgar_phys.check.measure import CheckConfig, check_motion
    from elgar_phys.physics.objective import PhysicsObjective

    report = check_motion(motion, targets, config=CheckConfig(with_mujoco=False))
    s = report.summary
    worst = max(report.classes.values(), key=lambda c: c["max_mm"])
    with torch.no_grad():
        from elgar_phys.motion.file import to_model_vector

        total = PhysicsObjective()(to_model_vector(motion).float(), targets, refresh=True)
    return {"fcd": s["fcd_mm"], "bsd": s["bsd_mm"], "pitch": s["implied_pitch_accuracy"],
            "string": s["string_agreement"], "pen_mm": worst["max_mm"],
            "pen_frames": max(c["frame_ratio"] for c in report.classes.values()),
            "jerk": s["jerk_m_s3"], "fails": len(report.failures),
            "objective": float(total["total"])}


def bench_generate(args) -> None:
    """Plain generation vs the refine modes, one recording after another."""
    from elgar_phys.model.checkpoint import load_checkpoint
    from elgar_phys.pipeline import generate as gen

    model = load_checkpoint(gen.resolve_checkpoint(args.checkpoint), "cpu")
    spec = model.feature_spec
    modes = _generate_modes(args)
    # One-off costs left out of every row: CREPE's load, the refinement SDFs and warp kernels.
    tic = time.perf_counter()
    gen.input_features(spec, None)
    warm = tiled_demo(30)
    refine_motion(warm, shifted_targets(warm), RefineConfig(steps=5, stop_when_passing=False))
    print(f"one-off warm-up (CREPE, SDFs, kernels, left out): {time.perf_counter() - tic:.1f} s")
    print(f"{args.threads} torch thread(s), DDIM {args.ddim_steps}, seed {args.seed}; guided: "
          f"{modes['guided + post-hoc']['config']['guide']}")
    from elgar_phys.check.verdict import check_targets

    for audio in args.audio:
        path = gen.demo_audio_path() if audio == "demo" else audio
        tic = time.perf_counter()
        feats = gen.input_features(spec, path)
        full_s = len(feats) / spec.fps
        feats = feats[: int(round(args.max_seconds * spec.fps))]
        features_s = (time.perf_counter() - tic) * len(feats) / spec.fps / full_s
        # The check's pitch track: what every row is measured against and the projection
        # plays; made here, before the timed rows, as the check after a generation makes it.
        checked = check_targets(path, len(feats), spec.fps)
        print(f"\n{audio}: {len(feats) / spec.fps:.1f} s (features {features_s:.2f} s, "
              f"scaled from {full_s:.1f} s)")
        print(f"{'mode':<18} {'sample s':>8} {'guide s':>7} {'targets s':>9} {'refine s':>8} "
              f"{'+ % gen':>7} {'+ % wall':>8} {'FCD mm':>7} {'BSD mm':>7} {'pitch':>6} "
              f"{'string':>6} {'pen mm':>7} {'pen fr':>6} {'jerk':>6} {'fails':>5} "
              f"{'steps':>5} {'objective':>9}")
        plain_s = plain_sampling = None
        for name, mode in modes.items():
            config = gen.GenerateConfig(seed=args.seed, steps=args.ddim_steps, **mode["config"])
            r = gen.generate_detailed(path, feats, model, config, refine=mode["refine"])
            t = r.timings
            guide_s = r.guidance.seconds if r.guidance is not None else 0.0
            refine_s = t.get("refine", 0.0)
            if plain_s is None:
                plain_s = features_s + t["sampling"] + t["targets"]
                plain_sampling = t["sampling"]
            # What refinement adds: the guidance's own gradient passes and the projection; and
            # as wall time, the sampling's growth over the plain run (noisier on a busy machine).
            added = 100.0 * (guide_s + refine_s) / plain_s
            wall = 100.0 * (t["sampling"] - plain_sampling + refine_s) / plain_s
            f = _figures(r.motion, checked)
            steps = r.refine_info.steps if r.refine_info is not None else 0
            print(f"{name:<18} {t['sampling']:8.2f} {guide_s:7.2f} {t['targets']:9.2f} "
                  f"{refine_s:8.2f} {added:7.0f} {wall:8.0f} {f['fcd']:7.2f} {f['bsd']:7.2f} "
                  f"{f['pitch']:6.1%} {f['string']:6.1%} {f['pen_mm']:7.1f} "
                  f"{f['pen_frames']:6.1%} {f['jerk']:6.1f} {f['fails']:5d} {steps:5d} "
                  f"{f['objective']:9.1f}", flush=True)
        print(f"plain generation: {plain_s:.2f} s (features + sampling + targets)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--steps", type=int, default=40)
    ap.add_argument("--device", default="cpu", help="cpu | cuda | cuda:N (default cpu)")
    ap.add_argument("--budget", type=int, default=0,
                    help="also time the solve as `elgar-phys refine` runs it, with this step "
                    "budget (0: not)")
    add_threads(ap, 1)
    g = ap.add_argument_group("--generate: generate --refine against plain generation")
    g.add_argument("--generate", action="store_true")
    g.add_argument("--audio", nargs="+", default=["demo"],
                   help="recordings; demo = the shipped one")
    g.add_argument("--max-seconds", type=float, default=20.0)
    g.add_argument("--checkpoint", default=None)
    g.add_argument("--seed", type=int, default=0)
    g.add_argument("--ddim-steps", type=int, default=50)
    g.add_argument("--refine-steps", type=int, default=None)
    g.add_argument("--refine-round-steps", type=int, default=None,
                   help="projection steps between re-selections of the SDF active sets")
    g.add_argument("--refine-min-steps", type=int, default=None,
                   help="projection steps before the first check")
    g.add_argument("--guide-strength", type=float, default=None)
    g.add_argument("--guide-schedule", default=None)
    g.add_argument("--guide-start", type=float, default=None)
    g.add_argument("--guide-every", type=int, default=None)
    g.add_argument("--guide-max-norm", type=float, default=None)
    args = ap.parse_args()
    set_torch_threads(args.threads)
    if args.generate:
        bench_generate(args)
        return
    device = args.device
    warm = tiled_demo(30)
    for mode in ("tape", "linear"):  # kernels of both modes, SDFs and (CUDA) start-up
        refine_motion(warm, shifted_targets(warm), RefineConfig(
            steps=5, stop_when_passing=False, device=device,
            objective=ObjectiveConfig(sdf_mode=mode)))
    m = tiled_demo(int(round(args.seconds * 30)))
    targets = shifted_targets(m)
    where = device if device == "cpu" else f"{device} ({torch.cuda.get_device_name(device)})"
    print(f"{m.num_frames} frames ({m.duration_s:.1f} s), {args.steps} steps, on {where}, "
          f"{torch.get_num_threads()} torch thread(s)")
    print(f"{'SDF mode':<8} {'seconds':>8} {'s per s of motion':>18} {'ms per step':>12} "
          f"{'check after':>12}")
    for mode in ("tape", "linear"):
        config = RefineConfig(steps=args.steps, check_every=args.steps, min_steps=args.steps,
                              stop_when_passing=False, exact_rounds=0,
                              objective=ObjectiveConfig(sdf_mode=mode), device=device)
        sec, info, verdict = _timed_refine(m, targets, config)
        print(f"{mode:<8} {sec:8.2f} {sec / m.duration_s:18.2f} "
              f"{1e3 * sec / args.steps:12.1f} {verdict:>12}")
    if args.budget > 0:  # cli/refine.py's RefineConfig
        config = RefineConfig(steps=args.budget, min_steps=0,
                              objective=ObjectiveConfig(sdf_mode="linear"), device=device)
        sec, info, verdict = _timed_refine(m, targets, config)
        print(f"as `elgar-phys refine` (linear, check every 20, stop once passing, budget "
              f"{args.budget}): {sec:.2f} s, {info.steps} steps, {verdict}")



def _timed_refine(motion, targets, config):
    """(wall seconds, RefineInfo, verdict word) of one refinement."""
    start = time.perf_counter()
    _, info = refine_motion(motion, targets, config)
    sec = time.perf_counter() - start
    return sec, info, "pass" if info.passed else f"{len(info.report.failures)} fails"

if __name__ == "__main__":
    main()
