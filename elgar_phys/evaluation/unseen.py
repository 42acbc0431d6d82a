"""The benchmark of unseen timbres: the project's études played by cellos it never trained on.

Each étude (elgar_phys.synth.etudes) is planned by the project's own fingering and bowing
planners, sounded by an evaluation-only soundfont through a drawn recording chain
(elgar_phys.synth.conditions), and written to a file; the motion is generated from that file as
a user's would be, and every frame is scored against the **written notes** (the plan's pitch and
string), never against the pitch the project extracts from the audio. The features' own f0 is
scored against the same notes, so a miss can be told apart: the ear (features) or the hand
(model).
"""

from __future__ import annotations

import tempfile
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from elgar_phys.synth.voice_policy import soundfont_role

# Evaluation-only soundfonts of two families (FluidR3 and MuseScore General).
EVALUATION_VOICES = ("sf:fluidr3", "sf:musescore_general")
# The training soundfonts play the same études to choose between models: pieces no model trained
# on, in timbres they did, so that the evaluation fonts never take part in a choice.
SELECTION_VOICES = ("sf:timgm6mb", "sf:csound_gm", "sf:opl3")
# The project's own synthetic voices may play the selection set too: what the model knows best.
OWN_VOICES = ("bowed", "helmholtz")
STEADY_TOLERANCE_CENTS = 50.0


@dataclass(frozen=True)
class UnseenConfig:
    etudes: tuple[str, ...] = ()  # empty: every étude
    voices: tuple[str, ...] = EVALUATION_VOICES
    conditions: bool = True  # a drawn recording chain per piece, seeded by (piece, voice)
    conditions_seed: int = 2026
    sample_rate: int = 16000
    fps: float = 30.0
    seed: int = 0  # the sampler's
    steps: int | None = None  # None: the checkpoint's
    guidance: float | None = None  # None: the checkpoint's
    refine: bool = False
    device: str = "cpu"
    role: str = "evaluation"  # or "selection": the training fonts, for choosing a model
    pitch_model: str | None = None  # the features' tracker; None: the model's own
    pitch_decoder: str | None = None  # the features' CREPE decoder; None: the model's own
    revoice: bool = False  # the model hears the recording played again in its own voice
    refine_pitch: str | None = None  # with refine: GenerateConfig.refine_pitch; None: its own

    def __post_init__(self) -> None:
        if self.role not in ("evaluation", "selection"):
            raise ValueError(f"role must be 'evaluation' or 'selection', not {self.role!r}")
        for voice in self.voices:
            if self.role == "selection" and voice in OWN_VOICES:
                continue
            if not voice.startswith("sf:") or soundfont_role(voice) != self.role.replace(
                    "selection", "training"):
                kind = "evaluation-only" if self.role == "evaluation" else "training"
                raise ValueError(f"{voice}: the {self.role} set plays {kind} soundfonts only")


@dataclass
class Piece:
    """One étude in one voice: its plan (the written notes), the recording and its chain."""

    etude: str
    voice: str
    plan: object  # PlannedPerformance
    audio: np.ndarray
    sample_rate: int
    conditions: dict | None


def render_piece(etude: str, voice: str, config: UnseenConfig) -> Piece:
    from elgar_phys.synth.conditions import apply_conditions, draw_conditions
    from elgar_phys.synth.etudes import etude_names, etude_score
    from elgar_phys.synth.plan import plan_performance
    from elgar_phys.synth.sound import render_audio

    plan = plan_performance(etude_score(etude), config.fps)
    index = etude_names().index(etude)
    rng = np.random.default_rng([config.conditions_seed, index, config.voices.index(voice)])
    audio = render_audio(plan.controls, config.sample_rate, voice,
                         int(rng.integers(0, 2**31 - 1)))
    cond = None
    if config.conditions:
        chain = draw_conditions(rng)
        audio = apply_conditions(audio, config.sample_rate, chain)
        cond = chain.to_dict()
    return Piece(etude, voice, plan, audio, config.sample_rate, cond)


def written_targets(plan):
    """Playing targets from the written notes (the plan's sounding pitch)."""
    from elgar_phys.audio.targets import targets_from_f0

    f0 = plan.controls.f0_hz
    return targets_from_f0(f0, f0 > 0, source="written notes")


def f0_accuracy(f0_hz: np.ndarray, voiced: np.ndarray, plan) -> dict[str, float]:
    """Share of the written notes' steady frames tracked voiced and within 50 cents, and of all
    sounding frames; the misses by whole octaves counted apart."""
    from elgar_phys.core.pitch import within_cents
    from elgar_phys.synth.phrases import steady_frames

    written = plan.controls.f0_hz
    n = min(len(written), len(f0_hz))
    f0, ok_voiced, written = f0_hz[:n], np.asarray(voiced[:n], bool), written[:n]
    ok = ok_voiced & within_cents(f0, written, STEADY_TOLERANCE_CENTS)
    steady = steady_frames(plan.controls)[:n]
    sounding = written > 0
    octaves = np.log2(np.maximum(np.where(ok_voiced & sounding,
                                          f0 / np.where(sounding, written, 1.0), 1.0), 1e-6))
    octave_off = ok_voiced & sounding & ~ok & (np.abs(octaves - np.round(octaves)) < 0.05)
    return {"f0_steady": float(ok[steady].mean()) if steady.any() else float("nan"),
            "f0_sounding": float(ok[sounding].mean()) if sounding.any() else float("nan"),
            "f0_octave_miss": float(octave_off[steady].mean()) if steady.any() else float("nan")}


def written_string_agreement(report, plan) -> float:
    """Share of sounding frames whose bowed string is the written one."""
    bowed = report.series.get("bow_string")
    if bowed is None:
        return float("nan")
    string = plan.controls.string
    n = min(len(bowed), len(string))
    sounding = plan.controls.f0_hz[:n] > 0
    return float(np.mean(bowed[:n][sounding] == string[:n][sounding])) if sounding.any() \
        else float("nan")


def score_motion(motion, piece: Piece) -> dict:
    """The check's figures against the written notes, plus the written-string agreement and
    the deepest penetration over pair classes."""
    from elgar_phys.check.measure import CheckConfig, check_motion

    report = check_motion(motion, written_targets(piece.plan),
                          config=CheckConfig(with_mujoco=False), name=piece.etude)
    row = {k: v for k, v in report.summary.items() if isinstance(v, int | float)}
    row["written_string_agreement"] = written_string_agreement(report, piece.plan)
    depths = {c: float(v["max_mm"]) for c, v in report.classes.items()}
    ratios = {c: float(v["frame_ratio"]) for c, v in report.classes.items()}
    row["penetration_max_mm"] = max(depths.values(), default=0.0)
    row["penetration_frames"] = max(ratios.values(), default=0.0)
    row["worst_class"] = max(depths, key=depths.get, default="")
    return row


def run_piece(piece: Piece, model, config: UnseenConfig,
              pitch_config=None, motions_dir: Path | None = None) -> dict:
    """Generate from the piece's recording (through a file, as a user would) and score it;
    with `motions_dir`, the motion is kept there as `<etude>_<voice tag>_s<seed>.npz`."""
    from elgar_phys.audio.f0 import PitchConfig, estimate_f0
    from elgar_phys.pipeline.generate import (
        GenerateConfig,
        f0_from_features,
        generate_detailed,
        recording_features,
    )
    from elgar_phys.synth.sound import write_wav

    spec = model.feature_spec
    if config.pitch_model is not None:
        spec = replace(spec, pitch_model=config.pitch_model)
    if config.pitch_decoder is not None:
        spec = replace(spec, pitch_decoder=config.pitch_decoder)
    with tempfile.TemporaryDirectory() as tmp:
        path = write_wav(Path(tmp) / f"{piece.etude}.wav", piece.audio, piece.sample_rate)
        features = recording_features(spec, path, GenerateConfig(
            seed=config.seed, device=config.device, revoice=config.revoice))
        options = {} if config.refine_pitch is None else {"refine_pitch": config.refine_pitch}
        motion = generate_detailed(path, features, model, GenerateConfig(
            seed=config.seed, guidance=config.guidance, steps=config.steps,
            device=config.device, **options), refine=config.refine, warn=lambda msg: None).motion
    if motions_dir is not None:
        from elgar_phys.motion.file import save_motion
        from elgar_phys.synth.variants import voice_tag

        save_motion(motion, Path(motions_dir) / f"{piece.etude}_{voice_tag(piece.voice)}"
                    f"_s{config.seed}.npz")
    row = {"etude": piece.etude, "voice": piece.voice, **score_motion(motion, piece)}
    pitch = f0_from_features(features, spec)
    if pitch is not None:
        row.update(f0_accuracy(*pitch, piece.plan))
    track = estimate_f0(piece.audio, piece.sample_rate, pitch_config or PitchConfig(fps=config.fps))
    row.update({f"check_{k}": v for k, v in f0_accuracy(track.f0_hz, track.voiced,
                                                       piece.plan).items()})
    return row


def run_benchmark(model, config: UnseenConfig = UnseenConfig(),
                  progress: Callable[[dict], None] | None = None,
                  motions_dir: Path | None = None) -> list[dict]:
    """Every étude in every voice: one row each (see `run_piece`)."""
    from elgar_phys.synth.etudes import etude_names

    rows = []
    for etude in config.etudes or etude_names():
        for voice in config.voices:
            row = run_piece(render_piece(etude, voice, config), model, config,
                            motions_dir=motions_dir)
            rows.append(row)
            if progress is not None:
                progress(row)
    return rows


def summarise(rows: list[dict], keys: tuple[str, ...], by: str | None = None
              ) -> dict[str, dict[str, float]]:
    """Means of `keys` over all rows ("all"), or per value of the row field `by`."""
    groups: dict[str, list[dict]] = {"all": rows} if by is None else {}
    if by is not None:
        for row in rows:
            groups.setdefault(str(row[by]), []).append(row)
    out = {}
    for name, members in groups.items():
        out[name] = {}
        for key in keys:
            values = [float(r[key]) for r in members
                      if isinstance(r.get(key), int | float) and np.isfinite(r[key])]
            out[name][key] = float(np.mean(values)) if values else float("nan")
    return out
