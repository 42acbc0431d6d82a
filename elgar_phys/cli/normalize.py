"""`elgar-phys normalize`: a raw SPD capture as a motion of the average body and shared cello."""

from __future__ import annotations

import argparse
from pathlib import Path

from elgar_phys.errors import UsageError


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "normalize", help="raw SPD capture keypoints → a motion of the average body and cello",
        description="Aligns the captured cello onto the shared one, then fits the average body "
                    "by two-stage IK (body, then every finger joint; the left fingertips keep "
                    "their stops on the strings) and re-anchors the bow at the right hand.")
    p.add_argument("capture", type=Path, help="raw keypoints .npy (T, 155, 3), mm")
    p.add_argument("-o", "--output", type=Path, required=True, help="motion .npz to write")
    p.add_argument("--audio", type=Path, default=None,
                   help="the recording: its f0 goes into the motion (else the capture's own "
                        "contact points give the played string and stop)")
    p.add_argument("--fps", type=float, default=30.0, help="the capture's frame rate")
    p.add_argument("--iterations", type=int, nargs=2, default=None, metavar=("STAGE1", "STAGE2"),
                   help="IK steps of the two stages (default 250 300)")
    p.add_argument("--device", default="cpu", help="torch device, e.g. cuda")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import dataclasses

    from elgar_phys.capture.normalize import NormalizeConfig, load_capture, normalize_capture
    from elgar_phys.cli._arguments import check_audio_path, check_output
    from elgar_phys.motion.file import save_motion

    check_audio_path(args.audio)
    check_output(args.output, args.capture, args.audio)
    if not args.fps > 0:
        raise UsageError(f"--fps must be positive, not {args.fps}")
    if args.iterations is not None and min(args.iterations) < 0:
        raise UsageError("--iterations must not be negative")
    kp = load_capture(args.capture)
    config = NormalizeConfig(fps=args.fps, device=args.device)
    if args.iterations is not None:
        config = dataclasses.replace(config, stage1_iterations=args.iterations[0],
                                     stage2_iterations=args.iterations[1])
    f0 = sha = None
    if args.audio is not None:
        import sys

        from elgar_phys.audio.decode import AudioError
        from elgar_phys.audio.targets import overlap_warning, targets_from_audio

        try:
            targets = targets_from_audio(args.audio, len(kp), args.fps)
        except AudioError as err:
            raise UsageError(str(err)) from None
        warning = overlap_warning(args.audio, args.capture, targets, args.fps)
        if warning:
            print(warning, file=sys.stderr)
        f0, sha = targets.f0_hz, targets.audio_sha256
    result = normalize_capture(kp, config, f0=f0, audio_sha256=sha)
    out = save_motion(result.motion, args.output)
    fit = ", ".join(f"{k} {v:.1f}" for k, v in result.residual_mm.items())
    print(f"wrote {out}: {result.motion.num_frames} frames in {result.seconds['total']:.1f} s; "
          f"median distance to the capture (mm): {fit}")
    return 0
