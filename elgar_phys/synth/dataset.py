"""The synthetic training set: generated scores, planned, played by the IK performer, sounded.

Clip i draws everything from `np.random.default_rng([seed, i])`: its score, then the seed of its
sound. Scores, plans, audio and features are made in worker processes over the CPU cores; the
performer solves the clips' frames in large batches on the build's device while the workers go
on. Every file is written atomically and a clip counts as done once its motion, audio and
features all exist, so an interrupted build resumes where it stopped. The manifest and the
train-split statistics are rewritten at the end (layout: docs in `elgar_phys.model.windows`).
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import multiprocessing as mp
import os
import time
from collections.abc import Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from elgar_phys.audio.features import FeatureSpec
from elgar_phys.core import atomic
from elgar_phys.errors import UsageError
from elgar_phys.synth.performer import PerformerConfig, PerformerTargets, resolve_sdf

log = logging.getLogger(__name__)

DATASET_FORMAT = "elgar-phys-dataset"
DATASET_VERSION = 1
# The performer's finger hover (PerformerConfig.hover_m) of sets whose manifest predates the field.
LEGACY_HOVER_M = 0.013
SPLITS = ("train", "val", "test")


@dataclass(frozen=True)
class BuildConfig:
    """What to build and how."""

    hours: float = 2.0
    seed: int = 0
    clip_seconds: float = 30.0
    fps: float = 30.0
    sample_rate: int = 16000
    jobs: int = 0  # worker processes; 0 = one per core but one
    device: str = "cpu"  # the performer's device
    batch_frames: int = 30000  # frames per performer solve
    split_fractions: tuple[float, float, float] = (0.90, 0.05, 0.05)  # train, val, test
    performer: PerformerConfig = field(default_factory=PerformerConfig)
    features: FeatureSpec = field(default_factory=FeatureSpec)
    progress: bool = True

    @property
    def num_clips(self) -> int:
        return max(1, math.ceil(self.hours * 3600.0 / self.clip_seconds - 1e-9))


def clip_name(i: int) -> str:
    return f"clip{i:05d}"


def voice_of(i: int) -> str:
    """The two numpy voices alternate between clips."""
    from elgar_phys.synth.sound import VOICES

    return VOICES[i % len(VOICES)]


def split_of(piece: str, seed: int, fractions: tuple[float, float, float]) -> str:
    """train / val / test by a hash of the piece: stable when a build grows or resumes."""
    u = int(hashlib.sha256(f"{seed}:{piece}".encode()).hexdigest()[:12], 16) / 16**12
    if u < fractions[0]:
        return "train"
    return "val" if u < fractions[0] + fractions[1] else "test"


def _paths(out: Path, name: str) -> dict[str, Path]:
    return {"motion": out / "clips" / f"{name}.npz", "wav": out / "clips" / f"{name}.wav",
            "features": out / "features" / f"{name}.npy"}


def clip_done(out: Path, name: str) -> bool:
    return all(p.exists() for p in _paths(out, name).values())


@dataclass
class _Prepared:
    index: int
    targets: PerformerTargets
    seconds: float


def clip_plan(i: int, cfg: BuildConfig):
    """(plan, sound seed) of clip i: its generated score, planned. Everything the clip's sound
    and motion follow from, so another voice can sound the same performance later."""
    from elgar_phys.synth.plan import plan_performance
    from elgar_phys.synth.score import ScoreConfig, generate_score

    rng = np.random.default_rng([cfg.seed, i])
    score = generate_score(rng, ScoreConfig(duration_s=cfg.clip_seconds))
    sound_seed = int(rng.integers(0, 2**31 - 1))
    return plan_performance(score, cfg.fps), sound_seed


def prepare_clip(out: Path, i: int, cfg: BuildConfig) -> _Prepared:
    """Score, plan, audio and features of clip i (audio and features written unless present);
    returns the performer's targets."""
    from elgar_phys.audio.features import compute_features
    from elgar_phys.synth.sound import render_audio, write_wav

    start = time.perf_counter()
    plan, sound_seed = clip_plan(i, cfg)
    paths = _paths(out, clip_name(i))
    if not (paths["wav"].exists() and paths["features"].exists()):
        audio = render_audio(plan.controls, cfg.sample_rate, voice_of(i), sound_seed)
        feats = compute_features(audio, cfg.sample_rate, cfg.features,
                                 num_frames=plan.num_frames)
        paths["wav"].parent.mkdir(parents=True, exist_ok=True)
        write_wav(paths["wav"], audio, cfg.sample_rate)
        atomic.write_npy(paths["features"], feats.astype(np.float16))
    return _Prepared(i, plan.targets, time.perf_counter() - start)


def _worker_init() -> None:
    import signal

    import torch

    torch.set_num_threads(1)
    # Ctrl-C (or `timeout -s INT`, which signals the whole process group) is the parent's to
    # handle: a worker dying of it mid-task leaves the pool waiting for a result that never
    # comes (a GPU build with 15 workers hung past the interrupt that way).
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _prepare_task(args: tuple[Path, int, BuildConfig]) -> _Prepared:
    return prepare_clip(*args)


def _prepared(out: Path, todo: list[int], cfg: BuildConfig) -> Iterator[_Prepared]:
    """Prepared clips in index order, from a pool of workers (or in-process for one job)."""
    jobs = cfg.jobs or max(1, (os.cpu_count() or 2) - 1)
    tasks = [(out, i, cfg) for i in todo]
    if jobs == 1 or len(todo) <= 1:
        yield from map(_prepare_task, tasks)
        return
    # spawn: the parent may hold a CUDA context, which forked children must not inherit.
    with mp.get_context("spawn").Pool(min(jobs, len(todo)), initializer=_worker_init) as pool:
        yield from pool.imap(_prepare_task, tasks, chunksize=1)


def _perform_and_save(out: Path, batch: list[_Prepared], cfg: PerformerConfig) -> None:
    from elgar_phys.motion.file import save_motion
    from elgar_phys.synth.performer import perform_batch

    motions = perform_batch([p.targets for p in batch], cfg)
    for p, m in zip(batch, motions, strict=True):
        save_motion(m, _paths(out, clip_name(p.index))["motion"])


def build_dataset(out: str | Path, cfg: BuildConfig = BuildConfig()) -> Path:
    """Build (or finish) the dataset in `out`; returns the manifest's path."""
    from elgar_phys.core.log import bar as progress_bar
    from elgar_phys.core.log import bars_enabled

    out = Path(out)
    _pin_performer(out, cfg.performer)
    for sub in ("clips", "features"):
        (out / sub).mkdir(parents=True, exist_ok=True)
    performer = replace(cfg.performer, device=cfg.device, fps=cfg.fps)
    n = cfg.num_clips
    todo = [i for i in range(n) if not clip_done(out, clip_name(i))]
    drawn = cfg.progress and bars_enabled()
    bar = progress_bar(total=n, initial=n - len(todo), desc="clips", unit="clip", leave=True,
                       disable=not drawn)
    batch: list[_Prepared] = []
    started = time.perf_counter()
    done = [n - len(todo)]

    def solve() -> None:
        t = time.perf_counter()
        frames = sum(p.targets.num_frames for p in batch)
        _perform_and_save(out, batch, performer)
        bar.update(len(batch))
        done[0] += len(batch)
        if not drawn:  # one line per solve instead of the bar
            log.info("%d/%d clips: %d clips, %d frames solved in %.1f s (%.0f s so far)",
                     done[0], n, len(batch), frames, time.perf_counter() - t,
                     time.perf_counter() - started)
        batch.clear()

    clips = _prepared(out, todo, cfg)
    try:
        for prepared in clips:
            batch.append(prepared)
            if sum(p.targets.num_frames for p in batch) >= cfg.batch_frames:
                solve()
        if batch:
            solve()
    finally:
        clips.close()  # an interrupted build stops its workers now, not at interpreter exit
        bar.close()
    return write_manifest(out, cfg)


def _pin_performer(out: Path, performer: PerformerConfig) -> None:
    """A resumed build must play its remaining clips as the finished ones were played: the
    first build of a folder records its performer's hover and cello distances in build.json
    (a set from before that file has the hover in its manifest, or is a legacy set), and a
    later one must match them."""
    build, manifest = out / "build.json", out / "manifest.json"
    if build.exists():
        recorded = json.loads(build.read_text())["performer"]
    elif manifest.exists():
        recorded = json.loads(manifest.read_text()).get("performer", {})
        recorded.setdefault("hover_m", LEGACY_HOVER_M)
    else:
        out.mkdir(parents=True, exist_ok=True)
        atomic.write_json(build, {"performer": performer_record(performer)}, indent=1)
        return
    if abs(recorded["hover_m"] - performer.hover_m) > 1e-9:
        raise UsageError(f"{out}: its clips were played with a finger hover of "
                         f"{recorded['hover_m'] * 1e3:g} mm, this build's is "
                         f"{performer.hover_m * 1e3:g} mm (PerformerConfig.hover_m)")
    sdf = resolve_sdf(performer)
    if recorded.get("sdf", sdf) != sdf:
        raise UsageError(f"{out}: its clips were played with the {recorded['sdf']} SDF, this "
                         f"build's is the {sdf} one (--sdf)")


def performer_record(performer: PerformerConfig) -> dict:
    """What a set records of its performer: the settings that change how its clips look."""
    return {"hover_m": performer.hover_m, "sdf": resolve_sdf(performer)}


def write_manifest(out: Path, cfg: BuildConfig) -> Path:
    """manifest.json over every finished clip of the build, and stats.npz of its train split."""
    clips = []
    for i in range(cfg.num_clips):
        name = clip_name(i)
        if not clip_done(out, name):
            continue
        frames = int(np.load(_paths(out, name)["features"], mmap_mode="r").shape[0])
        clips.append({"name": name, "frames": frames, "piece": name, "voice": voice_of(i),
                      "split": split_of(name, cfg.seed, cfg.split_fractions)})
    manifest = {"format": DATASET_FORMAT, "version": DATASET_VERSION, "seed": cfg.seed,
                "fps": cfg.fps, "sample_rate": cfg.sample_rate,
                "clip_seconds": cfg.clip_seconds, "feature_spec": cfg.features.to_dict(),
                "performer": performer_record(cfg.performer), "clips": clips}
    write_stats(out, [c["name"] for c in clips if c["split"] == "train"] or
                [c["name"] for c in clips])
    path = out / "manifest.json"
    atomic.write_json(path, manifest, indent=1)
    return path


def write_stats(out: Path, names: list[str]) -> Path:
    """stats.npz: per-dimension mean and std of motion vectors and features over `names`."""
    from elgar_phys.motion.file import load_motion, to_model_vector

    acc: dict[str, list[np.ndarray]] = {"motion": [], "feature": []}
    for name in names:
        paths = _paths(out, name)
        acc["motion"].append(to_model_vector(load_motion(paths["motion"])).numpy())
        acc["feature"].append(np.load(paths["features"]).astype(np.float64))
    arrays = {}
    for key, rows in acc.items():
        x = np.concatenate(rows) if rows else np.zeros((1, 1))
        arrays[f"{key}_mean"] = x.mean(0)
        arrays[f"{key}_std"] = x.std(0)
    from elgar_phys.core.cache import save_arrays

    return save_arrays(out / "stats.npz", arrays, compress=False)


def prepare_cache(performer: PerformerConfig | None = None) -> list[Path]:
    """Compute (where warp and trimesh exist) or load every cached array the performer needs
    on a machine without them; returns those cache files."""
    from elgar_phys.core import cache
    from elgar_phys.physics.grid_sdf import grid_arrays
    from elgar_phys.synth.seated_pose import _cached_solve, neck_back_profile

    cache.USED.clear()
    _cached_solve.cache_clear()
    neck_back_profile.cache_clear()
    grid_arrays()
    _cached_solve((performer or PerformerConfig()).seated)
    neck_back_profile()
    return sorted(set(cache.USED))
