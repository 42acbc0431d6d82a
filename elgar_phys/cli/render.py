"""`elgar-phys render`: a motion offscreen to video or one frame to PNG."""

from __future__ import annotations

import argparse
from pathlib import Path

from elgar_phys.cli._arguments import (
    MAX_RENDER_SIZE,
    check_audio_path,
    check_output,
    load_motion_arg,
    motion_args,
    smplx_dir,
)
from elgar_phys.errors import UsageError


def register(subparsers) -> None:
    p = subparsers.add_parser("render",
                              help="render a motion offscreen to .mp4 (or one frame to .png)")
    motion_args(p)
    p.add_argument("-o", "--output", type=Path, required=True)
    p.add_argument("--audio", type=Path, default=None, help="audio to mux into the video")
    p.add_argument("--camera", default="front",
                   help="front | performer | left_hand | bow")
    p.add_argument("--frame", type=int, default=0, help="frame index for .png output")
    p.add_argument("--width", type=int, default=1280)
    p.add_argument("--height", type=int, default=720)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    for flag, value, most in (("--width", args.width, MAX_RENDER_SIZE[0]),
                              ("--height", args.height, MAX_RENDER_SIZE[1])):
        if not 16 <= value <= most:
            raise UsageError(f"{flag} must be in 16..{most}, not {value}")
    out = Path(args.output)
    from elgar_phys.render.viewer import VIDEO_SUFFIXES

    check_output(out, args.motion, args.audio, args.bow)
    if out.suffix.lower() not in VIDEO_SUFFIXES + (".png",):
        raise UsageError(f"{out}: renders are written as {', '.join(VIDEO_SUFFIXES)} video or "
                         "one .png frame")
    check_audio_path(args.audio, decodable=out.suffix.lower() != ".png")
    m = load_motion_arg(args)
    from elgar_phys.scene.offscreen import RenderingUnavailable, select_offscreen_backend

    try:
        backend = select_offscreen_backend()
    except RenderingUnavailable as err:
        raise UsageError(str(err)) from None
    from elgar_phys.render.viewer import RenderConfig, render_png, render_video

    config = RenderConfig(camera=args.camera, width=args.width, height=args.height,
                          smplx_model_dir=smplx_dir(args))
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
