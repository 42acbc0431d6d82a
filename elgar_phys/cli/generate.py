"""`elgar-phys generate [AUDIO] -o motion.npz`: motion from a recording, then its check."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from elgar_phys.errors import UsageError

_GUIDE_FLAGS = {"guide_strength": "strength", "guide_schedule": "schedule",
                "guide_start": "start", "guide_every": "every", "guide_max_norm": "max_norm"}
# The config fields this command sets, as its flags name them, for the library's messages.
FLAG_NAMES = {"GenerateConfig.seed": "--seed", "GenerateConfig.guidance": "--guidance",
              "GenerateConfig.steps": "--steps", "GenerateConfig.device": "--device",
              "GenerateConfig.precision": "--precision",
              "GenerateConfig.refine_steps": "--refine-steps",
              **{f"GuidanceConfig.{field}": "--" + flag.replace("_", "-")
                 for flag, field in _GUIDE_FLAGS.items()}}


def _run(args: argparse.Namespace) -> int:
    from elgar_phys.motion.file import save_motion
    from elgar_phys.pipeline.generate import demo_audio_path, resolve_checkpoint

    if args.audio is not None and (args.audio.is_dir() or args.audio.suffix.lower() == ".txt"):
        return _run_batch(args)
    for flag, given in (("--jobs", args.jobs), ("--together", args.together)):
        if given is not None:
            raise UsageError(f"{flag} applies to a folder or a .txt list of recordings")
    out = Path(args.output)
    if out.suffix != ".npz":
        raise UsageError(f"{out}: the motion file must end in .npz")
    if not out.parent.exists():
        raise UsageError(f"{out.parent}: output folder does not exist")
    for given in (args.audio, args.features):
        if given is not None:
            if not Path(given).is_file():
                raise UsageError(f"{given}: no such file")
            if Path(given).resolve() == out.resolve():
                raise UsageError(f"{out}: refusing to overwrite an input file")
    if args.audio is not None and args.features is not None:
        raise UsageError("give AUDIO or --features, not both")
    if args.json is not None:
        if args.no_check:
            raise UsageError("--json writes the check's report: it contradicts --no-check")
        if Path(args.json).is_dir() or not Path(args.json).parent.is_dir():
            raise UsageError(f"{args.json}: not a file name in an existing folder")
    from elgar_phys.pipeline.generate import generate_detailed

    config = _generate_config(args)
    checkpoint = resolve_checkpoint(args.checkpoint, args.config)
    from elgar_phys.core.log import StageBars

    with StageBars() as progress:
        result = generate_detailed(args.audio, args.features, checkpoint, config,
                                   refine=args.refine, warn=_warn, progress=progress)
    motion = result.motion
    save_motion(motion, out)
    print(f"wrote {out}: {motion.num_frames} frames ({motion.duration_s:.1f} s)")
    t = result.timings
    if result.guidance is not None:
        g = result.guidance
        print(f"guided sampling: {g.calls} objective gradients ({g.seconds:.1f} s of "
              f"{t.get('sampling', 0.0):.1f} s sampling)")
    if result.refine_info is not None:
        info = result.refine_info
        print(f"refined in {info.steps} steps ({info.seconds:.1f} s)")
    if not args.no_check:
        # The check `elgar-phys check OUT --audio AUDIO` prints, figure for figure.
        audio = args.audio if args.features is None else None
        if audio is None and args.features is None:
            audio = demo_audio_path()
        if result.before_refine is not None:
            print("guided sample, before the projection:" if result.guidance is not None
                  else "before refinement:")
            print(_check_table(result.before_refine, audio, out, args))
            print("after refinement:")
        from elgar_phys.motion.file import load_motion

        # The file as written (its float32 poses), as `check` will read it.
        print(_check_table(load_motion(out), audio, out, args))
    return 0


def _run_batch(args: argparse.Namespace) -> int:
    """Many recordings, one model load: a line per recording, a table, summary.json."""
    import time

    from elgar_phys.core.log import StageBars
    from elgar_phys.pipeline.batch import BatchConfig, batch_inputs, run_batch, write_summary
    from elgar_phys.pipeline.generate import resolve_checkpoint

    out = Path(args.output)
    for flag, given in (("--features", args.features), ("--json", args.json)):
        if given is not None:
            raise UsageError(f"{flag} is for one recording; a batch writes each check's "
                             "report to OUTDIR/<name>.json")
    if out.exists() and not out.is_dir():
        raise UsageError(f"{out}: a batch writes into a folder, and this is a file")
    if not out.parent.is_dir():
        raise UsageError(f"{out.parent}: output folder's parent does not exist")
    for flag, given in (("--jobs", args.jobs), ("--together", args.together)):
        if given is not None and given < 1:
            raise UsageError(f"{flag} must be at least 1")
    recordings = batch_inputs(args.audio)
    generate = _generate_config(args)
    checkpoint = resolve_checkpoint(args.checkpoint, args.config)
    config = BatchConfig(generate=generate, checkpoint=checkpoint, refine=args.refine,
                         check=not args.no_check, with_mujoco=not args.no_mujoco,
                         jobs=args.jobs or 1, files_together=args.together)
    start = time.perf_counter()
    results: list = [None] * len(recordings)
    width = len(str(len(recordings)))
    with StageBars() as bars:
        for i, result in run_batch(recordings, out, config, progress=bars):
            bars.close()
            results[i] = result
            print(f"[{i + 1:>{width}}/{len(recordings)}] {_result_line(result)}", flush=True)
            for line in result.warnings:
                _warn_line(line if line.startswith("warning") else f"warning: "
                           f"{Path(result.input).name}: {line}")
            if result.status == "error":
                print(f"elgar-phys: error: {result.error}", file=sys.stderr)
    summary = write_summary(results, out, config, time.perf_counter() - start)
    print(_result_table(results))
    counts = {s: sum(r.status == s for r in results)
              for s in ("passed", "failed", "written", "error")}
    done = sum(r.skipped for r in results)
    said = [f"{counts['passed']} pass", f"{counts['failed']} fail"]
    if counts["written"]:
        said.append(f"{counts['written']} unchecked")
    said.append(f"{counts['error']} unreadable")
    if done:
        said.append(f"{done} done earlier")
    print(f"{len(results)} recordings: {', '.join(said)}; wrote {summary}")
    return 0 if all(r.ok for r in results) else 1


_STATUS = {"passed": "PASS", "failed": "FAIL", "written": "written", "error": "ERROR"}


def _figures(result) -> str:
    parts = []
    if result.fcd_mm is not None:
        parts.append(f"FCD {result.fcd_mm:.2f} mm")
    if result.bsd_mm is not None:
        parts.append(f"BSD {result.bsd_mm:.2f} mm")
    if result.implied_pitch is not None:
        parts.append(f"implied pitch {result.implied_pitch:.1%}")
    return "  ".join(parts)


def _result_line(result) -> str:
    name = Path(result.input).name
    if result.status == "error":
        return f"{name}  ERROR  {result.error}"
    when = "done earlier" if result.skipped else f"{result.seconds:.1f} s"
    return (f"{name} -> {result.output}  {_STATUS[result.status]}  {_figures(result)}  "
            f"({result.num_frames} frames, {when})")


def _result_table(results: list) -> str:
    name_w = max(len("recording"), *(len(Path(r.input).name) for r in results))
    rows = [f"{'recording':<{name_w}}  {'verdict':<7}  {'frames':>6}  {'FCD mm':>7}  "
            f"{'BSD mm':>7}  {'implied pitch':>13}  {'seconds':>7}"]

    def cell(value, spec: str, width: int) -> str:
        return f"{'—' if value is None else format(value, spec):>{width}}"

    for r in results:
        seconds = "earlier" if r.skipped else f"{r.seconds:.1f}"
        rows.append(f"{Path(r.input).name:<{name_w}}  {_STATUS[r.status]:<7}  "
                    f"{cell(r.num_frames, 'd', 6)}  {cell(r.fcd_mm, '.2f', 7)}  "
                    f"{cell(r.bsd_mm, '.2f', 7)}  {cell(r.implied_pitch, '.1%', 13)}  "
                    f"{seconds:>7}")
    return "\n".join(rows)


def _check_table(motion, audio, out: Path, args: argparse.Namespace) -> str:
    from elgar_phys.check.report import format_report
    from elgar_phys.check.verdict import VerdictConfig, check_against

    report = check_against(motion, audio, config=VerdictConfig(with_mujoco=not args.no_mujoco,
                                                               device=args.device),
                           name=out.name, motion_path=out, warn=_warn_line)
    if args.json is not None:
        from elgar_phys.check.report import write_json

        write_json([report], args.json)
    return format_report(report)


def _warn_line(line: str) -> None:
    print(line, file=sys.stderr)


def _generate_config(args: argparse.Namespace):
    """The GenerateConfig of the flags; its errors name the flags. Guidance and steps left
    out stay None: the checkpoint's."""
    from elgar_phys.cli._arguments import flag_error
    from elgar_phys.pipeline.generate import GenerateConfig

    try:
        return GenerateConfig(seed=args.seed, guidance=args.guidance, steps=args.steps,
                              device=args.device, precision=args.precision,
                              revoice=args.revoice, **_refine_options(args))
    except ValueError as err:
        raise flag_error(err, FLAG_NAMES) from None


def _shipped_sampling():
    """The shipped model's SamplingConfig, for the help text (None where it is missing)."""
    from elgar_phys.model.checkpoint import read_config, sampling_config
    from elgar_phys.pipeline.generate import default_model_dir

    try:
        return sampling_config(read_config(default_model_dir()))
    except ValueError:  # no shipped model, or an unreadable one: generate will say so
        return None


def _refine_options(args: argparse.Namespace) -> dict:
    """GenerateConfig's guide and refine_steps from the --guide-* and --refine-steps flags."""
    from elgar_phys.physics.guidance import GuidanceConfig

    given = {field: getattr(args, flag) for flag, field in _GUIDE_FLAGS.items()
             if getattr(args, flag) is not None}
    if not args.refine:
        if (given or args.guide or args.no_guide or args.refine_steps is not None
                or args.refine_pitch is not None):
            raise UsageError("--guide, --guide-*, --no-guide, --refine-steps and --refine-pitch "
                             "need --refine")
        return {}
    if args.no_guide and (given or args.guide):
        raise UsageError("--no-guide contradicts --guide and --guide-*")
    # A --guide-* setting asks for the guidance it sets.
    options = {"guide": GuidanceConfig(enabled=args.guide or bool(given), **given)}
    if args.refine_steps is not None:
        options["refine_steps"] = args.refine_steps
    if args.refine_pitch is not None:
        options["refine_pitch"] = args.refine_pitch
    return options


def _warn(message: str) -> None:
    print(f"warning: {message}", file=sys.stderr)


def register(subparsers) -> None:
    from elgar_phys.physics.guidance import GuidanceConfig
    from elgar_phys.pipeline.generate import GenerateConfig

    p = subparsers.add_parser(
        "generate", help="generate the performer's motion for a cello recording",
        description="With no AUDIO, the shipped demo recording is used. AUDIO may be a folder "
                    "of recordings or a .txt list of them (one path a line): then -o names "
                    "the folder that gets <name>.npz and <name>.json for each, and "
                    "summary.json; recordings done by an earlier run are skipped. Exit 0: "
                    "every motion passes its check; 1: some fail it or could not be read; "
                    "2: unusable arguments.")
    p.add_argument("audio", type=Path, nargs="?", default=None,
                   help="recording (wav, flac, ogg, mp3, ...), a folder of them or a .txt "
                        "list; default: the demo")
    p.add_argument("-o", "--output", type=Path, required=True,
                   help="motion .npz to write (a folder for a batch)")
    p.add_argument("--seed", type=int, default=0)
    shipped = _shipped_sampling()
    p.add_argument("--guidance", type=float, default=None,
                   help="classifier-free guidance w (default: the model's, from its config.json"
                        + (f"; {shipped.guidance:g} for the shipped one)" if shipped else ")"))
    p.add_argument("--steps", type=int, default=None,
                   help="DDIM steps (default: the model's, from its config.json"
                        + (f"; {shipped.steps} for the shipped one)" if shipped else ")"))
    src = p.add_mutually_exclusive_group()
    src.add_argument("--config", default=None,
                     help="named model: default (shipped) or a folder in $ELGAR_PHYS_MODELS")
    src.add_argument("--checkpoint", type=Path, default=None, help="checkpoint folder")
    p.add_argument("--features", type=Path, default=None,
                   help="precomputed (T, F) features .npy instead of audio")
    p.add_argument("--device", default="cpu",
                   help="cpu | cuda | cuda:N: the model, the features, the refinement and the "
                        "check's warp queries (the MuJoCo replay stays on the CPU)")
    p.add_argument("--precision", default="auto",
                   help="the denoiser's matrix work: auto (bfloat16 where the device runs it "
                        "natively), float32 or bfloat16")
    p.add_argument("--revoice", action="store_true",
                   help="let the model hear the recording's notes played in the project's own "
                        "voice (transcribed from the check's f0) instead of the recording")
    p.add_argument("--refine", action="store_true",
                   help="a short post-hoc projection of the sample onto the physics "
                        "(elgar_phys.physics.refine); with --guide, physics guidance of the "
                        "sampler first (elgar_phys.physics.guidance)")
    d = GuidanceConfig()
    g = p.add_argument_group("with --refine")
    g.add_argument("--guide", action="store_true",
                   help="physics guidance of the sampler before the projection (off by "
                        "default: slower, and no better with the shipped model)")
    g.add_argument("--guide-strength", metavar="S", type=float, default=None,
                   help="step per unit gradient of the objective (weighted mm², normalised "
                        f"motion), 0 = unguided (default {d.strength:g})")
    g.add_argument("--guide-schedule", metavar="NAME", default=None,
                   help="constant | linear | cosine over the diffusion time "
                        f"(default {d.schedule})")
    g.add_argument("--guide-start", metavar="F", type=float, default=None,
                   help=f"guide below this fraction of the diffusion time (default {d.start:g})")
    g.add_argument("--guide-every", metavar="K", type=int, default=None,
                   help=f"guide every k-th of those steps (default {d.every})")
    g.add_argument("--guide-max-norm", metavar="N", type=float, default=None,
                   help=f"cap on each frame's guidance step (default {d.max_norm:g})")
    g.add_argument("--no-guide", action="store_true",
                   help="no guidance, the post-hoc projection only (the default)")
    g.add_argument("--refine-steps", metavar="N", type=int, default=None,
                   help=f"budget of post-hoc L-BFGS steps, 0 = none; it stops earlier once "
                        f"the refinement's thresholds hold (default {GenerateConfig.refine_steps})")
    g.add_argument("--refine-pitch", choices=("check", "features"), default=None,
                   help="the pitch the projection plays: the check's own track of the recording "
                        "(the default: what the check then measures) or the features' f0")
    p.add_argument("--no-check", action="store_true", help="skip the check summary")
    p.add_argument("--json", type=Path, default=None,
                   help="the check's full report (as `check --json` writes it)")
    p.add_argument("--no-mujoco", action="store_true",
                   help="check with the warp kernels only (no MuJoCo cross-check)")
    p.add_argument("--jobs", type=int, default=None, metavar="N",
                   help="with a folder or list: recordings in N worker processes, each "
                        "loading the model once (default 1)")
    p.add_argument("--together", type=int, default=None, metavar="N",
                   help="with a folder or list: recordings sampled in one DDIM loop, their "
                        "windows in shared batches (default 8 on a GPU, 1 on the CPU)")
    p.set_defaults(func=_run)
