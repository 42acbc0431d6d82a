"""`elgar-phys view`: play a motion in the MuJoCo viewer."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from elgar_phys.cli._arguments import (
    check_audio_path,
    load_motion_arg,
    motion_args,
    smplx_dir,
)
from elgar_phys.errors import UsageError


def register(subparsers) -> None:
    p = subparsers.add_parser("view", help="play a motion in the MuJoCo viewer (space pauses)")
    motion_args(p)
    p.add_argument("--audio", type=Path, default=None)
    p.add_argument("--once", action="store_true", help="play once instead of looping")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    check_audio_path(args.audio)
    m = load_motion_arg(args)
    if sys.platform.startswith("linux") and not (os.environ.get("DISPLAY")
                                                 or os.environ.get("WAYLAND_DISPLAY")):
        # GLFW would fail inside MuJoCo's viewer and leave MUJOCO_LOG.TXT behind.
        raise UsageError("no display to open the viewer on (DISPLAY is not set); "
                         "`elgar-phys render motion.npz -o out.mp4` renders offscreen")
    from elgar_phys.render.viewer import view

    view(m, audio=args.audio, loop=not args.once, smplx_model_dir=smplx_dir(args))
    return 0
