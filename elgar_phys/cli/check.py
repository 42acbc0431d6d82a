"""`elgar-phys check`: the physics-checked verdict on one or more motion files."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from elgar_phys.cli._arguments import (
    check_audio_path,
    check_output,
    one_line,
)
from elgar_phys.core.inputs import AUDIO_SUFFIXES, regular_file
from elgar_phys.errors import UsageError
from elgar_phys.motion.file import MotionError, load_motion


def register(subparsers) -> None:
    p = subparsers.add_parser("check", help="physics-checked evaluation of one or more motions",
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
    p.add_argument("--device", default="cpu",
                   help="cpu | cuda | cuda:N: where the warp distance queries run (the MuJoCo "
                        "replay, FK and metrics stay on the CPU)")
    p.set_defaults(func=run)


def motion_files(paths: list[Path]) -> list[Path]:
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
    from elgar_phys.audio.decode import AudioError
    from elgar_phys.check.verdict import VerdictConfig, check_against

    try:
        motion = load_motion(job["motion"], bow=job["bow"])
        reference = load_motion(job["reference"]) if job["reference"] else None
        return check_against(
            motion, job["audio"], reference, job["thresholds"],
            VerdictConfig(with_mujoco=not job["no_mujoco"], pitch_model=job["pitch_model"],
                          device=job.get("device", "cpu")),
            name=Path(job["motion"]).name, motion_path=job["motion"],
            warn=lambda line: print(line, file=sys.stderr)), None
    except (MotionError, AudioError, UsageError) as err:
        return None, str(err)


def _run_checks(jobs: list[dict], workers: int, spawn: bool = False) -> list[tuple]:
    """(report, error) per job, in order; several jobs run in worker processes (started
    afresh with `spawn`: a forked process cannot use CUDA).

    A worker that dies (a native fault) takes its pool down; the jobs without a result then
    run again in a process each, so the others still get their report and the one that
    crashed is named."""
    if workers == 1:
        return [_check_one(j) for j in jobs]
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor
    from concurrent.futures.process import BrokenProcessPool

    context = multiprocessing.get_context("spawn") if spawn else None

    def processes(n: int) -> ProcessPoolExecutor:
        return ProcessPoolExecutor(max_workers=n, mp_context=context)

    results: list[tuple | None] = [None] * len(jobs)
    with processes(workers) as pool:
        futures = [pool.submit(_check_one, j) for j in jobs]
        for i, future in enumerate(futures):
            try:
                results[i] = future.result()
            except BrokenProcessPool:
                pass
    for i, job in enumerate(jobs):
        if results[i] is None:
            with processes(1) as alone:
                try:
                    results[i] = alone.submit(_check_one, job).result()
                except BrokenProcessPool:
                    results[i] = (None, f"{job['motion']}: the check's process crashed "
                                        "(a fault in a native library)")
    return results


def run(args: argparse.Namespace) -> int:

    from elgar_phys.check.measure import Thresholds
    from elgar_phys.check.report import format_report, plot_report, write_json

    files = motion_files(args.motions)
    if args.audio is not None and len(files) > 1:
        raise UsageError("--audio applies to one motion; for several, put <name>.wav beside each")
    check_audio_path(args.audio)
    for f in (args.reference, args.thresholds):
        if f is not None:
            regular_file(f)
    try:
        thresholds = Thresholds.from_json(args.thresholds) if args.thresholds else Thresholds()
    except ValueError as err:
        raise UsageError(str(err)) from None
    if args.json is not None:
        check_output(args.json, *files, args.audio, args.reference, args.thresholds)
    if args.plot is not None:
        if len(files) == 1:
            check_output(args.plot, *files, args.audio, args.reference, args.thresholds)
        elif args.plot.exists() and not args.plot.is_dir():
            raise UsageError(f"{args.plot}: with several motions --plot names a folder")
        else:
            check_output(args.plot / "x", *files)
    jobs = [dict(motion=str(f), bow=args.bow, reference=args.reference,
                 audio=args.audio if args.audio else _sibling_audio(f),
                 pitch_model=args.pitch_model, no_mujoco=args.no_mujoco, thresholds=thresholds,
                 device=args.device)
            for f in files]
    if args.jobs is not None and args.jobs < 1:
        raise UsageError("--jobs must be at least 1")
    on_gpu = args.device != "cpu"
    # One GPU serves the motions one after another unless --jobs asks for more processes.
    default_jobs = 1 if on_gpu else os.cpu_count() or 1
    workers = max(1, min(len(jobs), args.jobs or default_jobs))
    results = _run_checks(jobs, workers, spawn=on_gpu)
    errors = [e for _, e in results if e is not None]
    reports = [r for r, _ in results if r is not None]
    for r in reports:
        print(format_report(r))
    if errors:
        for e in errors:
            print(f"elgar-phys: error: {one_line(e)}", file=sys.stderr)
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
