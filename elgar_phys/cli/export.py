"""`elgar-phys export`: a motion into glTF/GLB, BVH, USD or a self-contained web page."""

from __future__ import annotations

import argparse
from pathlib import Path

from elgar_phys.errors import UsageError

# The export's option fields as the command line names them, for the library's messages.
FLAG_NAMES = {"ExportOptions.audio": "--audio", "ExportOptions.bow": "--no-bow",
              "ExportOptions.cello": "--no-cello", "ExportOptions.capsules": "--capsules"}


DESCRIPTION = ("The format follows the output's suffix: .glb .gltf .bvh .usd .usda .usdc .html. "
               "Units, axes and rest pose per format: docs/export.md.")


def register(subparsers) -> None:
    p = subparsers.add_parser("export", description=DESCRIPTION,
                              help="a motion as glTF/GLB, BVH, USD or a web page that plays it")
    p.add_argument("motion", type=Path, help="motion .npz")
    p.add_argument("-o", "--output", type=Path, default=None,
                   help="output file (.glb, .gltf, .bvh, .usd, .usda, .usdc or .html)")
    p.add_argument("--html", type=Path, default=None,
                   help="also write the web view (.html) in the same run")
    p.add_argument("--audio", type=Path, default=None,
                   help="the recording: embedded in the web page and USD, copied beside glTF")
    p.add_argument("--bow", type=Path, default=None,
                   help="bow direction from another file (.npy (T,3) or .npz with bow_dir)")
    p.add_argument("--no-bow", action="store_true", help="leave the bow out")
    p.add_argument("--no-cello", action="store_true", help="leave the cello out")
    p.add_argument("--capsules", action="store_true",
                   help="add the physics' capsule body as meshes on the skeleton")
    p.set_defaults(func=run)


def _outputs(args: argparse.Namespace) -> list[Path]:
    from elgar_phys.cli._arguments import check_audio_path, check_output
    from elgar_phys.export import FORMATS

    outs = [o for o in (args.output, args.html) if o is not None]
    if not outs:
        raise UsageError("name an output: -o FILE and/or --html FILE")
    if args.html is not None and args.html.suffix.lower() != ".html":
        raise UsageError(f"--html {args.html}: the web view is written as .html")
    if len(outs) == 2 and outs[0].resolve() == outs[1].resolve():
        raise UsageError(f"{outs[0]}: -o and --html name the same file")
    for out in outs:
        if out.suffix.lower() not in FORMATS:
            raise UsageError(f"{out.name}: unknown export format (one of "
                             f"{', '.join(sorted(FORMATS))})")
        check_output(out, args.motion, args.audio, args.bow)
    check_audio_path(args.audio)
    return outs


def run(args: argparse.Namespace) -> int:
    from elgar_phys.cli._arguments import flag_error
    from elgar_phys.export import ExportError, ExportOptions, write_export
    from elgar_phys.motion.file import load_motion

    outs = _outputs(args)
    motion = load_motion(args.motion, bow=args.bow)
    options = ExportOptions(audio=args.audio, bow=not args.no_bow, cello=not args.no_cello,
                            capsules=args.capsules)
    for out in outs:
        try:
            written = write_export(motion, out, options)
        except ExportError as err:
            raise flag_error(err, FLAG_NAMES) from None
        except ModuleNotFoundError as err:  # an optional writer's library is not installed
            raise UsageError(f"{out.name}: needs the `{err.name}` package "
                             "(pip install 'elgar-phys[export]')") from None
        print(f"wrote {written}")
    return 0
