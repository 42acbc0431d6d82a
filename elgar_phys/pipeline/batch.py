"""Many recordings through one model: a folder or a list of recordings to a folder of motions.

The model (and, inside `elgar_phys.audio.f0`, each CREPE network) is loaded once per process, so
after the first file a short recording costs its own features, sampling and check only. Each
recording gives `<stem>.npz` and then `<stem>.json` (what was asked, the check's full report),
both written atomically; a recording whose record exists, names its motion and was made from
the same audio bytes and settings is done and is skipped, so a killed run resumes where it
stopped. A recording that cannot be read is reported and skipped; the others go on.

Windows are batched across recordings too: `BatchConfig.files_together` recordings (each
short enough for one chunk of the long-form sampler) are sampled in one DDIM loop, their
timelines end to end, so the denoiser sees full batches where one short recording would leave
them nearly empty; each keeps its own seed's noise, so its motion is the one it gets alone (up
to rounding). Guided sampling (`refine`) samples each recording alone. `BatchConfig.jobs` runs
recordings in worker processes, each with its own model load.
"""

from __future__ import annotations

import logging
import os
import time
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np
import torch

from elgar_phys.core import atomic
from elgar_phys.core.inputs import AUDIO_SUFFIXES, InputError, read_bytes, read_json
from elgar_phys.errors import UsageError
from elgar_phys.pipeline.generate import GenerateConfig

log = logging.getLogger(__name__)

RECORD_VERSION = 1
SUMMARY_NAME = "summary.json"
MAX_LIST_BYTES = 16 << 20


@dataclass(frozen=True)
class BatchConfig:
    generate: GenerateConfig = field(default_factory=GenerateConfig)
    checkpoint: Path | None = None  # None: the shipped model
    refine: bool = False
    check: bool = True  # check each motion against its recording (as `check --audio`)
    with_mujoco: bool = True  # the check's MuJoCo cross-check
    jobs: int = 1  # worker processes, each with its own model load
    # Recordings sampled in one DDIM loop. None: 8 on a GPU, where a short recording's windows
    # leave the batches nearly empty; 1 on the CPU, whose passes cost their rows.
    files_together: int | None = None

    def __post_init__(self) -> None:
        if self.jobs < 1:
            raise UsageError("BatchConfig.jobs must be at least 1")
        if self.files_together is not None and self.files_together < 1:
            raise UsageError("BatchConfig.files_together must be at least 1")

    def recordings_together(self) -> int:
        """`files_together` with the device's default filled in; 1 where sampling is guided."""
        import torch

        if self.refine and self.generate.guide.active:
            return 1
        if self.files_together is not None:
            return self.files_together
        return 1 if torch.device(self.generate.device).type == "cpu" else 8

    @cached_property
    def sampling_generate(self) -> GenerateConfig:
        """`generate` with the guidance and steps it leaves open taken from the checkpoint's
        config.json, as each recording is sampled with them."""
        g = self.generate
        if g.guidance is not None and g.steps is not None:
            return g
        from elgar_phys.model.checkpoint import read_config, sampling_config
        from elgar_phys.pipeline.generate import resolve_checkpoint

        return g.with_sampling(sampling_config(read_config(resolve_checkpoint(self.checkpoint))))

    def settings(self) -> dict:
        """What decides a recording's output: a record made with other settings is redone.
        Guidance and steps as sampled (the checkpoint's where `generate` leaves them open), so
        a record says what made it and matches the explicit flags of the same values."""
        import json

        g = self.sampling_generate
        # Through JSON, so a record read back compares equal (tuples as lists).
        return json.loads(json.dumps({
            "seed": g.seed, "guidance": g.guidance, "steps": g.steps, "overlap": g.overlap,
            "precision": g.precision, "refine": self.refine,
            "guide": asdict(g.guide) if self.refine else None,
            "refine_steps": g.refine_steps if self.refine else None,
            "check": self.check, "with_mujoco": self.with_mujoco,
            "checkpoint": str(Path(self.checkpoint).resolve()) if self.checkpoint else None}))


@dataclass
class FileResult:
    """One recording's outcome. status: "passed", "failed" (its check), "written" (no check)
    or "error" (not generated: `error` says why)."""

    input: str
    output: str | None
    status: str
    skipped: bool = False  # done by an earlier run
    error: str | None = None
    num_frames: int | None = None
    fcd_mm: float | None = None
    bsd_mm: float | None = None
    implied_pitch: float | None = None
    seconds: float = 0.0
    warnings: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return self.status in ("passed", "written")


# --- what to run ----------------------------------------------------------------------------

def batch_inputs(source: str | os.PathLike) -> list[Path]:
    """The recordings of a folder (its audio files, sorted; hidden ones left out) or of a
    `.txt` list (one path a line, relative to the list's folder; blank lines and `#` comments
    skipped). Listed files that are missing stay in the list: they fail one by one."""
    source = Path(source)
    if source.is_dir():
        found = sorted(p for p in source.iterdir() if p.suffix.lower() in AUDIO_SUFFIXES
                       and not p.name.startswith(".") and p.is_file())
        if not found:
            raise UsageError(f"{source}: folder holds no recordings "
                             f"({', '.join(AUDIO_SUFFIXES)})")
        return found
    if source.suffix.lower() != ".txt":
        raise UsageError(f"{source}: a batch reads a folder or a .txt list of recordings")
    try:
        text = read_bytes(source, "list of recordings", MAX_LIST_BYTES).decode("utf-8")
    except UnicodeDecodeError:
        raise InputError(f"{source}: not a text file of recording paths") from None
    lines = [line.strip() for line in text.splitlines()]
    paths = [source.parent / line for line in lines if line and not line.startswith("#")]
    if not paths:
        raise UsageError(f"{source}: lists no recordings")
    return paths


def output_path(recording: Path, out_dir: Path) -> Path:
    return out_dir / f"{recording.stem}.npz"


def record_path(motion_path: Path) -> Path:
    return motion_path.with_suffix(".json")


def check_outputs(recordings: list[Path], out_dir: Path) -> None:
    """Refuse before any work: two recordings writing one motion, or a motion over an input."""
    seen: dict[Path, Path] = {}
    inputs = {r.resolve() for r in recordings}
    for r in recordings:
        out = output_path(r, out_dir)
        if out in seen:
            raise UsageError(f"{seen[out]} and {r} would both be written as {out}")
        seen[out] = r
        if out.resolve() in inputs or record_path(out).resolve() in inputs:
            raise UsageError(f"{out}: refusing to overwrite an input file")


def _audio_hash(recording: Path) -> str | None:
    from elgar_phys.audio.decode import audio_sha256

    try:
        return audio_sha256(recording)
    except OSError:
        return None


def done_result(recording: Path, out_dir: Path, config: BatchConfig) -> FileResult | None:
    """The earlier run's result when `recording` is done with these settings, else None."""
    out = output_path(recording, out_dir)
    rec = record_path(out)
    if not (out.is_file() and rec.is_file()):
        return None
    try:
        data = read_json(rec, "batch record")
    except UsageError:
        return None  # damaged by hand: made again
    if not isinstance(data, dict) or data.get("version") != RECORD_VERSION:
        return None
    if data.get("settings") != config.settings() or data.get("motion") != out.name:
        return None
    digest = _audio_hash(recording)
    if digest is None or data.get("audio_sha256") != digest:
        return None
    known = {k: data.get("result", {}).get(k) for k in
             ("status", "num_frames", "fcd_mm", "bsd_mm", "implied_pitch", "seconds")}
    if known["status"] not in ("passed", "failed", "written"):
        return None
    return FileResult(str(recording), str(out), skipped=True, **known)


# --- one recording --------------------------------------------------------------------------

def run_one(recording: Path, out_dir: Path, model, config: BatchConfig,
            progress: Callable[[str, int, int], None] | None = None,
            features: np.ndarray | None = None, vectors: torch.Tensor | None = None
            ) -> FileResult:
    """Generate, write and check one recording with a loaded model; errors of the recording
    (unreadable audio, a motion the check refuses) come back as an "error" result.
    `features`, `vectors`: its features and sample, where `run_group` made them already."""
    from elgar_phys.audio.decode import AudioError
    from elgar_phys.motion.file import MotionError

    start = time.perf_counter()
    out = output_path(recording, out_dir)
    result = FileResult(str(recording), None, "error")
    report = None
    try:
        report = _generate_and_check(recording, out, model, config, progress, result,
                                     features, vectors)
    except (UsageError, MotionError, AudioError) as err:
        result.error = " ".join(str(err).split())
    except OSError as err:
        where = f"{err.filename}: " if err.filename else ""
        result.error = f"{where}{err.strerror or err}"
    result.seconds = time.perf_counter() - start
    if result.status != "error":
        _write_record(recording, out, config, result, report)
    return result


def _generate_and_check(recording: Path, out: Path, model, config: BatchConfig,
                        progress, result: FileResult, features: np.ndarray | None = None,
                        vectors: torch.Tensor | None = None) -> dict | None:
    """Fills `result` as the work goes; returns the check's report as JSON (None unchecked)."""
    from elgar_phys.core.inputs import regular_file
    from elgar_phys.motion.file import load_motion, save_motion
    from elgar_phys.pipeline.generate import generate_detailed

    regular_file(recording, "recording")
    generation = generate_detailed(recording, features, model, config.generate,
                                   refine=config.refine, warn=result.warnings.append,
                                   progress=progress, vectors=vectors)
    save_motion(generation.motion, out)
    result.output, result.num_frames = str(out), generation.motion.num_frames
    result.status = "written"
    if not config.check:
        return None
    from elgar_phys.check.verdict import VerdictConfig, check_against

    # The file as written, against the recording, as `check OUT --audio RECORDING` does.
    report = check_against(load_motion(out), recording,
                           config=VerdictConfig(with_mujoco=config.with_mujoco,
                                                  device=config.generate.device),
                           name=out.name, motion_path=out, warn=result.warnings.append)
    s = report.summary
    result.status = "passed" if report.passed else "failed"
    result.fcd_mm, result.bsd_mm = _number(s.get("fcd_mm")), _number(s.get("bsd_mm"))
    result.implied_pitch = _number(s.get("implied_pitch_accuracy"))
    return report.to_json()


def _number(value) -> float | None:
    import math

    return float(value) if isinstance(value, int | float) and math.isfinite(value) else None


def _write_record(recording: Path, out: Path, config: BatchConfig, result: FileResult,
                  report: dict | None) -> None:
    """The completion mark, written after the motion: without it the recording is redone."""
    summary = {k: getattr(result, k) for k in
               ("status", "num_frames", "fcd_mm", "bsd_mm", "implied_pitch", "seconds")}
    atomic.write_json(record_path(out), {
        "version": RECORD_VERSION, "input": str(recording), "motion": out.name,
        "audio_sha256": _audio_hash(recording), "settings": config.settings(),
        "result": summary, "warnings": result.warnings,
        "check": report}, indent=1)


# --- many recordings ------------------------------------------------------------------------

def run_batch(recordings: list[Path], out_dir: Path, config: BatchConfig,
              progress: Callable[[str, int, int], None] | None = None
              ) -> Iterator[tuple[int, FileResult]]:
    """(index, result) for every recording, done ones first (skipped), then as each finishes;
    the model is loaded once per process, and only when some recording needs it."""
    out_dir = Path(out_dir)
    check_outputs(recordings, out_dir)
    todo = []
    for i, r in enumerate(recordings):
        done = done_result(r, out_dir, config)
        if done is not None:
            yield i, done
        else:
            todo.append(i)
    if not todo:
        return
    out_dir.mkdir(parents=True, exist_ok=True)
    if config.jobs == 1 or len(todo) == 1:
        model = load_model(config)
        size = config.recordings_together()
        for k in range(0, len(todo), size):
            group = todo[k:k + size]
            yield from zip(group, run_group([recordings[i] for i in group], out_dir, model,
                                            config, progress), strict=True)
    else:
        yield from _in_workers(recordings, todo, out_dir, config)


def run_group(recordings: list[Path], out_dir: Path, model, config: BatchConfig,
              progress: Callable[[str, int, int], None] | None = None) -> Iterator[FileResult]:
    """`run_one` of each recording, the playing ones sampled together first. A recording whose
    features cannot be made here is left to `run_one`, which reports why."""
    from elgar_phys.pipeline.generate import is_resting, recording_features, sample_many_vectors

    if len(recordings) == 1:
        log.info("%s: generating", recordings[0].name)
        yield run_one(recordings[0], out_dir, model, config, progress)
        return
    features: list[np.ndarray | None] = []
    for r in recordings:
        try:
            features.append(recording_features(model.feature_spec, r, config.generate))
        except (UsageError, OSError):
            features.append(None)
    playing = [i for i, f in enumerate(features)
               if f is not None and not is_resting(f, model.feature_spec)]
    log.info("sampling %d recordings together", len(playing))
    vectors: list[torch.Tensor | None] = [None] * len(recordings)
    for i, v in zip(playing, sample_many_vectors(model, [features[i] for i in playing],
                                                 config.generate), strict=True):
        vectors[i] = v
    for r, f, v in zip(recordings, features, vectors, strict=True):
        yield run_one(r, out_dir, model, config, progress, f, v)


def load_model(config: BatchConfig):
    from elgar_phys.model.checkpoint import load_checkpoint
    from elgar_phys.pipeline.generate import resolve_checkpoint

    return load_checkpoint(resolve_checkpoint(config.checkpoint), config.generate.device)


_worker_model = None  # the model of a worker process, loaded once by _start_worker


def _start_worker(config: BatchConfig, threads: int) -> None:
    import torch

    global _worker_model
    torch.set_num_threads(threads)
    _worker_model = load_model(config)


def _work(recording: Path, out_dir: Path, config: BatchConfig) -> FileResult:
    return run_one(recording, out_dir, _worker_model, config)


def _in_workers(recordings: list[Path], todo: list[int], out_dir: Path, config: BatchConfig
                ) -> Iterator[tuple[int, FileResult]]:
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed
    from concurrent.futures.process import BrokenProcessPool

    workers = min(config.jobs, len(todo))
    threads = max(1, (os.cpu_count() or 1) // workers)
    # Fresh interpreters: a forked copy of a process holding torch's and warp's threads and
    # handles is not safe to run on.
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(workers, mp_context=context, initializer=_start_worker,
                             initargs=(config, threads)) as pool:
        futures = {pool.submit(_work, recordings[i], out_dir, config): i for i in todo}
        for future in as_completed(futures):
            i = futures[future]
            try:
                yield i, future.result()
            except BrokenProcessPool:
                yield i, FileResult(str(recordings[i]), None, "error",
                                    error="its worker process died (a fault in a native "
                                          "library, or out of memory)")


def summary(results: list[FileResult], out_dir: Path, config: BatchConfig,
            seconds: float) -> dict:
    counts = {status: sum(r.status == status for r in results)
              for status in ("passed", "failed", "written", "error")}
    counts["skipped"] = sum(r.skipped for r in results)
    return {"version": RECORD_VERSION, "output_folder": str(out_dir),
            "settings": config.settings(), "counts": counts, "seconds": round(seconds, 3),
            "files": [asdict(r) for r in results]}


def write_summary(results: list[FileResult], out_dir: Path, config: BatchConfig,
                  seconds: float, name: str = SUMMARY_NAME) -> Path:
    """The batch's JSON summary in `out_dir` (`name`: one per worker where several share it)."""
    path = Path(out_dir) / name
    out_dir.mkdir(parents=True, exist_ok=True)
    atomic.write_json(path, summary(results, out_dir, config, seconds), indent=1)
    return path
