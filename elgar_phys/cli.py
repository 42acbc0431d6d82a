"""`elgar-phys`: generate, check, refine and watch cello performance motion."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from pathlib import Path

from elgar_phys.motion import Motion, MotionError, load_motion


class UsageError(ValueError):
    """Bad input from the user: reported as one line on stderr with exit code 2."""


def _load(args: argparse.Namespace) -> Motion:
    return load_motion(args.motion, bow=getattr(args, "bow", None))


def _check_output(out: Path, *inputs: Path | None) -> None:
    for i in inputs:
        if i is not None and Path(i).exists() and out.resolve() == Path(i).resolve():
            raise UsageError(f"{out}: refusing to overwrite an input file")
    if not out.parent.exists():
        raise UsageError(f"{out.parent}: output folder does not exist")


def _check_audio_path(audio: Path | None) -> None:
    if audio is not None and not Path(audio).is_file():
        raise UsageError(f"{audio}: no such audio file")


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
    m = _load(args)
    bow = "absent" if m.bow_dir is None else "present"
    print(f"{args.motion}: {m.num_frames} frames at {m.fps:g} fps ({m.duration_s:.2f} s), "
          f"gender {m.gender}, bow {bow}")
    return 0


def cmd_view(args: argparse.Namespace) -> int:
    _check_audio_path(args.audio)
    m = _load(args)
    from elgar_phys.viewer import view

    view(m, audio=args.audio, loop=not args.once, smplx_model_dir=_smplx_dir(args))
    return 0


def cmd_render(args: argparse.Namespace) -> int:
    _check_audio_path(args.audio)
    out = Path(args.output)
    _check_output(out, args.motion, args.audio, args.bow)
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
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    func: Callable[[argparse.Namespace], int] = args.func
    try:
        return func(args)
    except (MotionError, UsageError) as err:
        print(f"elgar-phys: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
