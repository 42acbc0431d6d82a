"""More voices for one performance: a set's clips sounded again by other voices and rooms.

A clip's score, plan and sound seed follow from (set seed, clip index) alone
(`elgar_phys.synth.dataset.clip_plan`), so the audio of another voice can be rendered and its
features computed anywhere, apart from the motion: on a machine that has FluidSynth and the
training soundfonts, say, while the performer runs on a GPU machine that has neither. The
variants folder holds

```
VARIANTS/variants.json            seed, clip_seconds, fps, feature_spec, clips: {name:
                                  [{voice, features, conditions, frames}]}
VARIANTS/voices/<tag>/<name>.npy  (T, F) float16 features of that voice
```

and `merge_variants` copies it into a built set, listing each clip's variants in its manifest
entry, where `WindowDataset(..., variants=True)` finds them. Sound and motion agree note for
note: the same plan drives both.
"""

from __future__ import annotations

import json
import multiprocessing as mp
import shutil
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from elgar_phys.audio.features import FeatureSpec
from elgar_phys.core import atomic
from elgar_phys.errors import UsageError
from elgar_phys.synth.manifest import load_manifest

VARIANTS_FILE = "variants.json"
VARIANTS_FORMAT = "elgar-phys-voice-variants"


@dataclass(frozen=True)
class VariantConfig:
    """Which voices sound the clips of a set again, and in which rooms."""

    seed: int = 0  # the set's seed
    hours: float = 1.0
    clip_seconds: float = 30.0
    fps: float = 30.0
    sample_rate: int = 16000
    # Clip i gets `per_clip` voices, taken in turn from this list from position i. The
    # waveguide is not among the defaults: it still falls into multiple slipping on some
    # notes (sounding a harmonic of the note the motion plays).
    voices: tuple[str, ...] = ("sf:timgm6mb", "sf:csound_gm", "sf:opl3")
    per_clip: int = 1
    conditions: bool = True  # random recording conditions (elgar_phys.synth.conditions)
    jobs: int = 1
    features: FeatureSpec = field(default_factory=FeatureSpec)


def voice_tag(voice: str) -> str:
    """A folder name for a voice name ("sf:timgm6mb" -> "sf_timgm6mb")."""
    return "".join(c if c.isalnum() or c in "-_" else "_" for c in voice)


def clip_voices(i: int, cfg: VariantConfig) -> list[str]:
    n = len(cfg.voices)
    return [cfg.voices[(i + k) % n] for k in range(min(cfg.per_clip, n))]


def _build_config(cfg: VariantConfig):
    from elgar_phys.synth.dataset import BuildConfig

    return BuildConfig(hours=cfg.hours, seed=cfg.seed, clip_seconds=cfg.clip_seconds,
                       fps=cfg.fps, sample_rate=cfg.sample_rate, features=cfg.features)


def _sound(i: int, voice: str, k: int, cfg: VariantConfig) -> tuple[np.ndarray, dict | None]:
    """Audio of clip i in `voice` (its k-th variant), and the recording conditions applied."""
    from elgar_phys.synth.dataset import clip_plan
    from elgar_phys.synth.sound import render_audio

    plan, sound_seed = clip_plan(i, _build_config(cfg))
    # A stream apart from the clip's own sound seed, so variant k of clip i never repeats the
    # numpy voice's draws.
    rng = np.random.default_rng([cfg.seed, i, 1 + k, 0x5EED])
    audio = render_audio(plan.controls, cfg.sample_rate, voice, int(rng.integers(0, 2**31 - 1)))
    conditions = None
    if cfg.conditions:
        from elgar_phys.synth.conditions import apply_conditions, draw_conditions

        cond = draw_conditions(rng)
        audio = apply_conditions(audio, cfg.sample_rate, cond)
        conditions = cond.to_dict()
    return audio, conditions


def _render_clip(args: tuple[int, VariantConfig, Path]) -> tuple[str, list[dict]]:
    from elgar_phys.audio.features import compute_features
    from elgar_phys.synth.dataset import clip_name, clip_plan

    i, cfg, out = args
    name = clip_name(i)
    frames = clip_plan(i, _build_config(cfg))[0].num_frames
    entries = []
    for k, voice in enumerate(clip_voices(i, cfg)):
        rel = Path("voices") / voice_tag(voice) / f"{name}.npy"
        meta = out / rel.with_suffix(".json")
        if not ((out / rel).exists() and meta.exists()):
            audio, conditions = _sound(i, voice, k, cfg)
            feats = compute_features(audio, cfg.sample_rate, cfg.features, num_frames=frames)
            atomic.write_npy(out / rel, feats.astype(np.float16))
            atomic.write_json(meta, {"conditions": conditions})
        conditions = json.loads(meta.read_text())["conditions"]
        entries.append({"voice": voice, "features": rel.as_posix(), "conditions": conditions,
                        "frames": frames})
    return name, entries


def render_variants(out: str | Path, cfg: VariantConfig = VariantConfig()) -> Path:
    """Render every clip's variant voices and their features into `out` (resumable: finished
    files are kept); returns the variants.json written at the end."""
    from elgar_phys.synth.voice_policy import assert_training_voices

    out = Path(out)
    assert_training_voices({"clips": [{"name": "variants", "voices": list(cfg.voices)}]})
    n = _build_config(cfg).num_clips
    tasks = [(i, cfg, out) for i in range(n)]
    if cfg.jobs > 1:
        with mp.get_context("spawn").Pool(cfg.jobs) as pool:
            results = dict(pool.imap(_render_clip, tasks))
    else:
        results = dict(map(_render_clip, tasks))
    record = {"format": VARIANTS_FORMAT, "seed": cfg.seed, "clip_seconds": cfg.clip_seconds,
              "fps": cfg.fps, "sample_rate": cfg.sample_rate,
              "feature_spec": cfg.features.to_dict(), "voices": list(cfg.voices),
              "clips": dict(sorted(results.items()))}
    path = out / VARIANTS_FILE
    atomic.write_json(path, record, indent=1)
    return path


def merge_variants(dataset: str | Path, variants: str | Path) -> Path:
    """Copy a variants folder into a built set and list each clip's variants in its manifest.
    The set must be of the same seed, clip length and feature spec; a clip's variant must
    have as many frames as its motion."""
    dataset, variants = Path(dataset), Path(variants)
    manifest = load_manifest(dataset)
    record = json.loads((variants / VARIANTS_FILE).read_text())
    for key in ("seed", "clip_seconds", "fps", "feature_spec"):
        if record[key] != manifest[key]:
            raise UsageError(f"{variants}: its {key} ({record[key]}) is not the set's "
                             f"({manifest[key]})")
    for clip in manifest["clips"]:
        entries = record["clips"].get(clip["name"], [])
        for entry in entries:
            if entry["frames"] != clip["frames"]:
                raise UsageError(f"{variants}: {clip['name']} has {entry['frames']} frames "
                                 f"as {entry['voice']}, {clip['frames']} in the set")
            target = dataset / entry["features"]
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(variants / entry["features"], target)
        clip["variants"] = entries
        clip["voices"] = [clip.get("voice", "")] + [e["voice"] for e in entries]
    manifest["variant_voices"] = record["voices"]
    path = dataset / "manifest.json"
    atomic.write_json(path, manifest, indent=1)
    return path
