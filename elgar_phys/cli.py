"""`elgar-phys`: generate, check, refine and watch cello performance motion."""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from collections.abc import Callable
from pathlib import Path

from elgar_phys.errors import UsageError
from elgar_phys.inputs import AUDIO_SUFFIXES, regular_file
from elgar_phys.motion import Motion, MotionError, load_motion

# The scene's offscreen framebuffer (mjcf/common.xml: offwidth, offheight).
MAX_RENDER_SIZE = (1920, 1080)


def _load(args: argparse.Namespace) -> Motion:
    return load_motion(args.motion, bow=getattr(args, "bow", None))


def _check_output(out: Path, *inputs: Path | None, folder: bool = False) -> None:
    """An output path must not be an input, nor an existing folder (unless `folder`), and
    its folder must exist."""
    for i in inputs:
        if i is not None and Path(i).exists() and out.resolve() == Path(i).resolve():
            raise UsageError(f"{out}: refusing to overwrite an input file")
    if out.is_dir() and not folder:
        raise UsageError(f"{out}: is a folder, expected an output file name")
    if out.exists() and not out.is_dir() and not out.is_file():
        raise UsageError(f"{out}: not a regular file, refusing to write over it")
    if not out.parent.is_dir():
        raise UsageError(f"{out.parent}: output folder does not exist")


def _check_audio_path(audio: Path | None, decodable: bool = False) -> None:
    """The recording must be a regular file; `decodable`: and one the decoder reads (checked
    before minutes of rendering, not after)."""
    if audio is None:
        return
    if not Path(audio).exists():
        raise UsageError(f"{audio}: no such audio file")
    regular_file(audio, "audio file")
    if decodable:
        from elgar_phys.audio import AudioError, audio_duration_s

        try:
            audio_duration_s(audio)
        except AudioError as err:
            raise UsageError(str(err)) from None


def _smplx_dir(args: argparse.Namespace) -> str | None:
    d = getattr(args, "smplx_model", None)
    if d is None:
        return None
    if not Path(d).exists():
        raise UsageError(f"{d}: no such SMPL-X model folder")
    try:
        import smplx  # noqa: F401
    except ImportError:
        raise UsageError("--smplx-model needs the smplx package: pip install smplx") from None
    return str(d)


def cmd_info(args: argparse.Namespace) -> int:
    m = _load(args)  # validated: gender is printable text, so it is shown as it is
    bow = "absent" if m.bow_dir is None else "present"
    print(f"{args.motion}: {m.num_frames} frames at {m.fps:g} fps ({m.duration_s:.2f} s), "
          f"gender {m.gender}, bow {bow}")
    return 0


def cmd_view(args: argparse.Namespace) -> int:
    _check_audio_path(args.audio)
    m = _load(args)
    if sys.platform.startswith("linux") and not (os.environ.get("DISPLAY")
                                                 or os.environ.get("WAYLAND_DISPLAY")):
        # GLFW would fail inside MuJoCo's viewer and leave MUJOCO_LOG.TXT behind.
        raise UsageError("no display to open the viewer on (DISPLAY is not set); "
                         "`elgar-phys render motion.npz -o out.mp4` renders offscreen")
    from elgar_phys.viewer import view

    view(m, audio=args.audio, loop=not args.once, smplx_model_dir=_smplx_dir(args))
    return 0


def cmd_render(args: argparse.Namespace) -> int:
    for flag, value, most in (("--width", args.width, MAX_RENDER_SIZE[0]),
                              ("--height", args.height, MAX_RENDER_SIZE[1])):
        if not 16 <= value <= most:
            raise UsageError(f"{flag} must be in 16..{most}, not {value}")
    out = Path(args.output)
    from elgar_phys.viewer import VIDEO_SUFFIXES

    _check_output(out, args.motion, args.audio, args.bow)
    if out.suffix.lower() not in VIDEO_SUFFIXES + (".png",):
        raise UsageError(f"{out}: renders are written as {', '.join(VIDEO_SUFFIXES)} video or "
                         "one .png frame")
    _check_audio_path(args.audio, decodable=out.suffix.lower() != ".png")
    m = _load(args)
    from elgar_phys.gl import RenderingUnavailable, select_offscreen_backend

    try:
        backend = select_offscreen_backend()
    except RenderingUnavailable as err:
        raise UsageError(str(err)) from None
    from elgar_phys.viewer import RenderConfig, render_png, render_video

    config = RenderConfig(camera=args.camera, width=args.width, height=args.height,
                          smplx_model_dir=_smplx_dir(args))
    try:
        if out.suffix.lower() == ".png":
            if not 0 <= args.frame < m.num_frames:
                raise UsageError(f"--frame must be in 0..{m.num_frames - 1}")
            render_png(m, out, args.frame, config)
        else:
            render_video(m, out, config, audio=args.audio)
    except ValueError as err:  # unknown camera and the like
        raise UsageError(str(err)) from None
    print(f"wrote {out} ({backend})")
    return 0


def _motion_files(paths: list[Path]) -> list[Path]:
    files: list[Path] = []
    for p in paths:
        if p.is_dir():
            found = sorted(q for q in p.glob("*.npz") if not q.name.startswith("."))
            if not found:
                raise UsageError(f"{p}: folder holds no .npz motion files")
            files += found
        else:
            files.append(p)
    return files


def _sibling_audio(motion_path: Path) -> Path | None:
    for suffix in AUDIO_SUFFIXES:
        candidate = motion_path.with_suffix(suffix)
        if candidate.is_file():
            return candidate
    return None


def _check_one(job: dict):
    """Check one file (runs in a worker process); returns (report | None, error | None)."""
    from elgar_phys.audio import AudioError
    from elgar_phys.verdict import VerdictConfig, check_against

    try:
        motion = load_motion(job["motion"], bow=job["bow"])
        reference = load_motion(job["reference"]) if job["reference"] else None
        return check_against(
            motion, job["audio"], reference, job["thresholds"],
            VerdictConfig(with_mujoco=not job["no_mujoco"], pitch_model=job["pitch_model"]),
            name=Path(job["motion"]).name, motion_path=job["motion"],
            warn=lambda line: print(line, file=sys.stderr)), None
    except (MotionError, AudioError, UsageError) as err:
        return None, str(err)


def _run_checks(jobs: list[dict], workers: int) -> list[tuple]:
    """(report, error) per job, in order; several jobs run in worker processes.

    A worker that dies (a native fault) takes its pool down; the jobs without a result then
    run again in a process each, so the others still get their report and the one that
    crashed is named."""
    if workers == 1:
        return [_check_one(j) for j in jobs]
    from concurrent.futures import ProcessPoolExecutor
    from concurrent.futures.process import BrokenProcessPool

    results: list[tuple | None] = [None] * len(jobs)
    with ProcessPoolExecutor(max_workers=workers) as pool:
        futures = [pool.submit(_check_one, j) for j in jobs]
        for i, future in enumerate(futures):
            try:
                results[i] = future.result()
            except BrokenProcessPool:
                pass
    for i, job in enumerate(jobs):
        if results[i] is None:
            with ProcessPoolExecutor(max_workers=1) as alone:
                try:
                    results[i] = alone.submit(_check_one, job).result()
                except BrokenProcessPool:
                    results[i] = (None, f"{job['motion']}: the check's process crashed "
                                        "(a fault in a native library)")
    return results


def cmd_check(args: argparse.Namespace) -> int:
    import os

    from elgar_phys.check import Thresholds
    from elgar_phys.report import format_report, plot_report, write_json

    files = _motion_files(args.motions)
    if args.audio is not None and len(files) > 1:
        raise UsageError("--audio applies to one motion; for several, put <name>.wav beside each")
    _check_audio_path(args.audio)
    for f in (args.reference, args.thresholds):
        if f is not None:
            regular_file(f)
    try:
        thresholds = Thresholds.from_json(args.thresholds) if args.thresholds else Thresholds()
    except ValueError as err:
        raise UsageError(str(err)) from None
    if args.json is not None:
        _check_output(args.json, *files, args.audio, args.reference, args.thresholds)
    if args.plot is not None:
        if len(files) == 1:
            _check_output(args.plot, *files, args.audio, args.reference, args.thresholds)
        elif args.plot.exists() and not args.plot.is_dir():
            raise UsageError(f"{args.plot}: with several motions --plot names a folder")
        else:
            _check_output(args.plot / "x", *files)
    jobs = [dict(motion=str(f), bow=args.bow, reference=args.reference,
                 audio=args.audio if args.audio else _sibling_audio(f),
                 pitch_model=args.pitch_model, no_mujoco=args.no_mujoco, thresholds=thresholds)
            for f in files]
    if args.jobs is not None and args.jobs < 1:
        raise UsageError("--jobs must be at least 1")
    workers = max(1, min(len(jobs), args.jobs or os.cpu_count() or 1))
    results = _run_checks(jobs, workers)
    errors = [e for _, e in results if e is not None]
    reports = [r for r, _ in results if r is not None]
    for r in reports:
        print(format_report(r))
    if errors:
        for e in errors:
            print(f"elgar-phys: error: {_one_line(e)}", file=sys.stderr)
        if not reports:
            return 2
    if args.json is not None and reports:
        write_json(reports, args.json)
    if args.plot is not None and reports:
        if len(reports) == 1:
            plot_report(reports[0], args.plot)
        else:
            args.plot.mkdir(exist_ok=True)
            for r in reports:
                plot_report(r, args.plot / (Path(r.name).stem + ".png"))
    if len(reports) > 1:
        passed = sum(r.passed for r in reports)
        print(f"{passed}/{len(reports)} motions pass")
    if errors:
        return 2
    return 0 if all(r.passed for r in reports) else 1


def demo_motion_path() -> Path:
    """The built-in demo performance (made by scripts/make_demo_motion.py with the performer)."""
    from importlib import resources

    return Path(str(resources.files("elgar_phys.data").joinpath("demo_scale.npz")))


def cmd_demo(args: argparse.Namespace) -> int:
    """The built-in performance: check it, write its report and plot, render three frames; then
    the shipped model's motion for the demo recording, plain and refined, checked and
    rendered."""
    import shutil

    from elgar_phys.gl import RenderingUnavailable, select_offscreen_backend

    render_error = None
    if not args.no_render:  # the GL backend must be chosen before MuJoCo is first imported
        try:
            select_offscreen_backend()
        except RenderingUnavailable as err:
            render_error = err
    from elgar_phys.check import check_motion
    from elgar_phys.report import format_report, plot_report, write_json
    from elgar_phys.targets import targets_for_motion

    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "demo.npz"
    shutil.copyfile(demo_motion_path(), path)
    motion = load_motion(path)
    report = check_motion(motion, targets_for_motion(motion), name=path.name)
    print(format_report(report))
    write_json([report], out / "demo_check.json")
    plot_report(report, out / "demo_check.png")
    written = ["demo.npz", "demo_check.json", "demo_check.png"]
    if render_error is not None:
        print(f"no frame rendered: {render_error}")
    elif not args.no_render:
        from elgar_phys.viewer import RenderConfig, render_png

        for camera in ("front", "left_hand", "bow"):
            render_png(motion, out / f"demo_{camera}.png", motion.num_frames // 2,
                       RenderConfig(camera=camera))
            written.append(f"demo_{camera}.png")
    if not args.no_generate:
        written += _demo_generation(out, render=render_error is None and not args.no_render)
    print(f"wrote {out}/: {', '.join(written)}")
    return 0 if report.passed else 1


def _demo_generation(out: Path, render: bool) -> list[str]:
    """The shipped model on the demo recording, plain and with `--refine`: generate, check
    against the recording, render a still. The verdicts are printed, not returned: an
    imperfect sample is a finding, not a failed demo."""
    from elgar_phys.check import check_motion
    from elgar_phys.generate import default_model_dir, demo_audio_path, generate
    from elgar_phys.motion import save_motion
    from elgar_phys.report import format_report, write_json
    from elgar_phys.targets import targets_from_audio

    if not (default_model_dir() / "config.json").is_file():
        print("no shipped model: skipping generation")
        return []
    if render:
        from elgar_phys.viewer import RenderConfig, render_png
    audio = demo_audio_path()
    written: list[str] = []
    verdicts = []
    for name, refine in (("generated", False), ("refined", True)):
        motion = generate(audio, refine=refine)
        path = save_motion(motion, out / f"{name}.npz")
        how = "generate --refine" if refine else "generated"
        report = check_motion(motion, targets_from_audio(audio, motion.num_frames, motion.fps),
                              name=f"{path.name} ({how} from {audio.name})")
        print(format_report(report))
        write_json([report], out / f"{name}_check.json")
        written += [path.name, f"{name}_check.json"]
        verdicts.append(f"{name} {'PASS' if report.passed else 'FAIL'}")
        if render:
            render_png(motion, out / f"{name}_front.png", motion.num_frames // 2,
                       RenderConfig(camera="front"))
            written.append(f"{name}_front.png")
    print(f"the shipped model on {audio.name}: {', '.join(verdicts)}")
    return written


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="elgar-phys", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)

    def motion_args(p: argparse.ArgumentParser) -> None:
        p.add_argument("motion", type=Path, help="motion .npz")
        p.add_argument("--bow", type=Path, default=None,
                       help="bow direction from another file (.npy (T,3) or .npz with bow_dir)")
        p.add_argument("--smplx-model", type=Path, default=None, metavar="DIR",
                       help="use exact joints from SMPL-X model files (needs `pip install smplx`)")

    p = sub.add_parser("info", help="validate a motion file and summarise it")
    motion_args(p)
    p.set_defaults(func=cmd_info)

    p = sub.add_parser("view", help="play a motion in the MuJoCo viewer (space pauses)")
    motion_args(p)
    p.add_argument("--audio", type=Path, default=None)
    p.add_argument("--once", action="store_true", help="play once instead of looping")
    p.set_defaults(func=cmd_view)

    p = sub.add_parser("render", help="render a motion offscreen to .mp4 (or one frame to .png)")
    motion_args(p)
    p.add_argument("-o", "--output", type=Path, required=True)
    p.add_argument("--audio", type=Path, default=None, help="audio to mux into the video")
    p.add_argument("--camera", default="front",
                   help="front | performer | left_hand | bow")
    p.add_argument("--frame", type=int, default=0, help="frame index for .png output")
    p.add_argument("--width", type=int, default=1280)
    p.add_argument("--height", type=int, default=720)
    p.set_defaults(func=cmd_render)

    p = sub.add_parser("check", help="physics-checked evaluation of one or more motions",
                       description="Exit 0: within thresholds; 1: not; 2: unusable input.")
    p.add_argument("motions", type=Path, nargs="+", help="motion .npz files or folders")
    p.add_argument("--bow", type=Path, default=None, help="bow direction from another file")
    p.add_argument("--audio", type=Path, default=None,
                   help="the recording (default: <motion>.wav beside it, else the motion's f0)")
    p.add_argument("--reference", type=Path, default=None,
                   help="reference motion for BF1 and BCS")
    p.add_argument("--json", type=Path, default=None, help="write the full report here")
    p.add_argument("--plot", type=Path, default=None,
                   help="timeline PNG (a folder when checking several motions)")
    p.add_argument("--thresholds", type=Path, default=None, help="JSON of Thresholds fields")
    p.add_argument("--pitch-model", choices=("full", "tiny"), default="full",
                   help="torchcrepe model for f0")
    p.add_argument("--jobs", type=int, default=None, help="parallel processes (default: cores)")
    p.add_argument("--no-mujoco", action="store_true",
                   help="skip the MuJoCo replay (no chair check, no cross-check column)")
    p.set_defaults(func=cmd_check)

    p = sub.add_parser("demo", help="check and render the built-in performance")
    p.add_argument("-o", "--output", type=Path, default=Path("demo_out"))
    p.add_argument("--no-render", action="store_true")
    p.add_argument("--no-generate", action="store_true",
                   help="skip generating from the demo recording with the shipped model")
    p.set_defaults(func=cmd_demo)

    # The other commands live one module each in `elgar_phys.commands`, each with a
    # `register(subparsers)` that adds its parser and sets `func`.
    from elgar_phys import commands

    for name in commands.names():
        importlib.import_module(f"elgar_phys.commands.{name}").register(sub)
    _verbosity_flags(parser, default=0)
    for p in sub.choices.values():  # also after the command's name
        _verbosity_flags(p, default=argparse.SUPPRESS)
    return parser


def _verbosity_flags(p: argparse.ArgumentParser, default) -> None:
    p.add_argument("-v", "--verbose", action="count", default=default,
                   help="more messages on stderr (-vv: debugging)")
    p.add_argument("-q", "--quiet", action="count", default=default,
                   help="no progress bars or messages, only warnings and errors")


def _one_line(text: str) -> str:
    """An error on one line: newlines or terminal escapes from a file name or a library's
    message would break the one-line contract."""
    return "".join(c if c.isprintable() else " " for c in " ".join(text.split()))


def _check_device(name: str) -> None:
    """A --device the machine has, said in one line before any work (torch's own error for a
    CPU-only build is an assertion deep inside the first transfer)."""
    if name in ("cpu", "auto"):
        return
    import torch

    try:
        device = torch.device(name)
    except (RuntimeError, ValueError):
        raise UsageError(f"--device {name}: not a device name (cpu, cuda, cuda:N)") from None
    if device.type == "cpu":
        return
    if device.type != "cuda":
        raise UsageError(f"--device {name}: only cpu and cuda are supported")
    if not torch.cuda.is_available():
        raise UsageError(f"--device {name}: no CUDA device on this machine")
    if device.index is not None and device.index >= torch.cuda.device_count():
        raise UsageError(f"--device {name}: this machine has {torch.cuda.device_count()} "
                         "CUDA device(s)")


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    from elgar_phys import log

    log.configure(args.verbose - args.quiet)
    func: Callable[[argparse.Namespace], int] = args.func
    try:
        if isinstance(getattr(args, "device", None), str):
            _check_device(args.device)
        return func(args)
    except (MotionError, UsageError) as err:
        print(f"elgar-phys: error: {_one_line(str(err))}", file=sys.stderr)
        return 2
    except OSError as err:  # an output the system refuses (/proc, a full disk, permissions)
        where = f"{err.filename}: " if err.filename else ""
        print(f"elgar-phys: error: {where}{_one_line(err.strerror or str(err))}",
              file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
