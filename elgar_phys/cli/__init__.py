"""`elgar-phys`: generate, check, refine and watch cello performance motion.

Every subcommand is one module here with `register(subparsers)`, which adds its parser and
sets `func` to a callable taking the parsed arguments and returning the exit code. Argument
parsing lives only in this package: the library's errors name config fields, and
`UsageError` or `MotionError` from a command becomes one line on stderr with exit code 2.
"""

from __future__ import annotations

import argparse
import importlib
import os
import pkgutil
import sys
from collections.abc import Callable

from elgar_phys.cli._arguments import one_line
from elgar_phys.errors import UsageError
from elgar_phys.motion.file import MotionError


def names() -> list[str]:
    """Module names of the registered subcommands, sorted so `--help` is stable."""
    return sorted(m.name for m in pkgutil.iter_modules(__path__) if not m.name.startswith("_"))


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="elgar-phys", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    for name in names():
        importlib.import_module(f"elgar_phys.cli.{name}").register(sub)
    _verbosity_flags(parser, default=0)
    for p in sub.choices.values():  # also after the command's name
        _verbosity_flags(p, default=argparse.SUPPRESS)
    return parser


def _verbosity_flags(p: argparse.ArgumentParser, default) -> None:
    p.add_argument("-v", "--verbose", action="count", default=default,
                   help="more messages on stderr (-vv: debugging)")
    p.add_argument("-q", "--quiet", action="count", default=default,
                   help="no progress bars or messages, only warnings and errors")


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


def configure_threads(device: str) -> None:
    """On the CPU, as many torch threads as there are idle cores, unless OMP_NUM_THREADS says
    otherwise: the command line's choice, made once before the work starts."""
    if "OMP_NUM_THREADS" in os.environ or not device.startswith(("cpu", "auto")):
        return
    import torch

    if device == "auto" and torch.cuda.is_available():
        return
    from elgar_phys.core.threads import threads_for_idle_cpus

    torch.set_num_threads(threads_for_idle_cpus())


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    from elgar_phys.core import log

    log.configure(args.verbose - args.quiet)
    func: Callable[[argparse.Namespace], int] = args.func
    try:
        if isinstance(getattr(args, "device", None), str):
            _check_device(args.device)
            configure_threads(args.device)
        return func(args)
    except (MotionError, UsageError) as err:
        print(f"elgar-phys: error: {one_line(str(err))}", file=sys.stderr)
        return 2
    except OSError as err:  # an output the system refuses (/proc, a full disk, permissions)
        where = f"{err.filename}: " if err.filename else ""
        print(f"elgar-phys: error: {where}{one_line(err.strerror or str(err))}",
              file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
