"""`elgar-phys refine`: project a motion onto the playing and physics constraints."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from elgar_phys.errors import UsageError


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "refine", help="refine a motion until the check passes (or the step budget ends)",
        description="Prints the check report before and after; exit 0 when the refined motion "
                    "passes, 1 when not, 2 on unusable input.")
    p.add_argument("motion", type=Path, help="motion .npz")
    p.add_argument("-o", "--output", type=Path, required=True, help="refined motion .npz")
    p.add_argument("--audio", type=Path, default=None,
                   help="the recording (default: the motion's own f0 or contacts)")
    p.add_argument("--bow", type=Path, default=None,
                   help="bow direction from another file (.npy (T,3) or .npz with bow_dir)")
    p.add_argument("--steps", type=int, default=300, help="step budget (default 300)")
    p.add_argument("--pitch-model", choices=("full", "tiny"), default="full",
                   help="torchcrepe model for the audio's f0")
    p.add_argument("--thresholds", type=Path, default=None,
                   help="JSON of Thresholds fields over the refinement's (FCD 5 mm, BSD 2 mm, "
                   "implied pitch 95 %%, the check's penetration limits)")
    p.add_argument("--no-mujoco", action="store_true",
                   help="skip the MuJoCo replay in the reports before and after")
    p.add_argument("--device", default="cpu",
                   help="cpu | cuda | cuda:N: the solve (torch FK, objective, warp queries) and "
                        "the checks' warp queries (the MuJoCo replay stays on the CPU)")
    p.add_argument("--progress", action="store_true",
                   help="(the bar of rounds is drawn whenever stderr is a terminal; -q hides it)")
    p.set_defaults(func=run)


def _same_file(a: Path, b: Path | None) -> bool:
    return b is not None and Path(b).exists() and a.resolve() == Path(b).resolve()


def run(args: argparse.Namespace) -> int:
    from elgar_phys.audio.decode import AudioError
    from elgar_phys.audio.f0 import PitchConfig
    from elgar_phys.audio.targets import overlap_warning, targets_for_motion, targets_from_audio
    from elgar_phys.check.measure import CheckConfig, Thresholds, check_motion
    from elgar_phys.check.report import format_report
    from elgar_phys.motion.file import load_motion, save_motion
    from elgar_phys.physics.objective import ObjectiveConfig
    from elgar_phys.physics.refine import RefineConfig, joint_deviation_mm, refine_motion

    out = Path(args.output)
    if out.suffix != ".npz":
        raise UsageError(f"{out}: the refined motion is written as .npz")
    for given in (args.motion, args.audio, args.bow):
        if _same_file(out, given):
            raise UsageError(f"{out}: refusing to overwrite an input file")
    if not out.parent.exists():
        raise UsageError(f"{out.parent}: output folder does not exist")
    if out.is_dir():
        raise UsageError(f"{out}: is a folder, expected an output file name")
    if out.exists() and not out.is_file():
        raise UsageError(f"{out}: not a regular file, refusing to write over it")
    if args.audio is not None and not args.audio.is_file():
        raise UsageError(f"{args.audio}: no such audio file")
    if args.steps < 1:
        raise UsageError("--steps must be at least 1")
    try:
        thresholds = (Thresholds.from_json(args.thresholds, base=Thresholds.refined())
                      if args.thresholds else Thresholds.refined())
    except ValueError as err:
        raise UsageError(str(err)) from None
    motion = load_motion(args.motion, bow=args.bow)
    if motion.bow_dir is None:
        raise UsageError(f"{args.motion}: has no bow; pass --bow FILE")
    if args.audio is not None:
        try:
            targets = targets_from_audio(args.audio, motion.num_frames, motion.fps,
                                         pitch_config=PitchConfig(model=args.pitch_model))
        except AudioError as err:
            raise UsageError(str(err)) from None
        warning = overlap_warning(args.audio, args.motion, targets, motion.fps)
        if warning:
            print(warning, file=sys.stderr)
    else:
        targets = targets_for_motion(motion)
        if targets is None:
            print(f"{args.motion}: no f0 or contacts and no --audio: refining the physics only",
                  file=sys.stderr)
    report_config = CheckConfig(with_mujoco=not args.no_mujoco, device=args.device)
    before = check_motion(motion, targets, config=report_config, thresholds=thresholds,
                          name=f"{args.motion.name} (before)")
    print(format_report(before))
    # A motion that passes as it is comes back untouched (checked before the first step).
    # Tangent-plane SDF costs between the exact queries of each 20-step round: on the shared
    # real sample 43 s, implied pitch 97.0 %, against 68 s and 94.5 % with an exact query at
    # every step (experiments/refine_reference.py --sdf-mode linear|tape).
    config = RefineConfig(steps=args.steps, min_steps=0, thresholds=thresholds,
                          objective=ObjectiveConfig(sdf_mode="linear"), progress=True,
                          device=args.device)
    refined, info = refine_motion(motion, targets, config)
    save_motion(refined, out)
    after = check_motion(refined, targets, config=report_config, thresholds=thresholds,
                         name=f"{out.name} (after)")
    print(format_report(after))
    dev = joint_deviation_mm(motion, refined)
    print(f"refined in {info.steps} steps, {info.seconds:.1f} s; mean joint change "
          f"{dev['body_mm']:.1f} mm away from the hands, {dev['hands_mm']:.1f} mm in the hands")
    print(f"wrote {out}")
    return 0 if after.passed else 1
