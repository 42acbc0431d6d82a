"""Motion from audio: features -> long-form DDIM sampling -> a motion file with playing targets.

The written motion carries f0 (from the features' pitch track) and the contact targets
(`contact_string`, `contact_fraction`): for each voiced frame, the string the generated left hand
is nearest among those that can sound f0 (the string FCD measures against), so the file says
what it is meant to play and `elgar-phys check` can read it without the recording.

Long recordings: features are computed in blocks (`FeatureSpec.block_frames`) and the sampler
takes windows in chunks, so memory follows those sizes rather than the recording (the decoded
samples themselves aside: 115 MB for 30 minutes at 16 kHz).
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path

import numpy as np
import torch

from elgar_phys.audio.targets import MIN_VOICED_SHARE
from elgar_phys.errors import UsageError
from elgar_phys.model.checkpoint import CheckpointError, LoadedModel, load_checkpoint
from elgar_phys.motion.file import Motion
from elgar_phys.physics.guidance import GuidanceConfig

MODELS_ENV = "ELGAR_PHYS_MODELS"  # folder of named trained models (--config NAME)
DEFAULT_MODEL = "default"
DEMO_AUDIO = "demo_scale.wav"
MIN_SECONDS = 1.0  # a recording this short or shorter gets a warning
OVERLAP_FRAMES = 120  # 4 s of each 5-s window shared with the next (ELGAR, long-form sampling)


@dataclass(frozen=True)
class GenerateConfig:
    seed: int = 0
    # Classifier-free guidance weight w and DDIM steps. None: the checkpoint's (its config.json's
    # "sampling", model.diffusion.SamplingConfig), filled in by `for_model` once it is loaded:
    # the weight a model samples best at is found after training it.
    guidance: float | None = None
    steps: int | None = None
    overlap: int = OVERLAP_FRAMES
    device: str = "cpu"
    # Windows held in memory at once (long audio) and per forward pass. None: 64 and 16 on
    # the CPU, where larger batches run no faster but hold more (benchmarks/
    # bench_sampling_memory.py), 256 and 64 on a GPU.
    chunk_windows: int | None = None
    batch_windows: int | None = None
    # The denoiser's matrix work: "float32", "bfloat16" (autocast; the DDIM arithmetic and the
    # blend stay float32) or "auto": bfloat16 on a GPU and on CPUs with native bfloat16
    # (AVX512-BF16, AMX), float32 elsewhere. benchmarks/bench_generate.py --precision compares.
    precision: str = "auto"
    # On a GPU, each chunk's denoiser pass is captured as one CUDA graph and replayed at every
    # DDIM step: a short clip's steps are bound by kernel launches (benchmarks/bench_generate.py
    # --cuda-graphs on off compares).
    cuda_graphs: bool = True
    # With refine: the sampler's physics guidance where `guide` is enabled (it is not by
    # default, elgar_phys.physics.guidance), then at most `refine_steps` L-BFGS steps of
    # post-hoc projection (elgar_phys.physics.refine; 0: none), checked every
    # `refine_round_steps` from `refine_min_steps` on and stopped once the refinement's
    # thresholds hold (check.Thresholds.refined). With the finger lift in the warm start the
    # shipped model's demo sample meets them after two rounds of 20, the real recording's too. A
    # sample that crosses the neck in a fast shift needs more: held-out pieces whose 80 steps
    # left an elbow 22.7 / 32.1 mm in the cello's body, or a hand 13.1 mm in the fingerboard,
    # came out at 12.0 / 1.2 / 1.0 mm after 160 (14-15 s more on this CPU for 30 s of audio).
    guide: GuidanceConfig = field(default_factory=GuidanceConfig)
    refine_steps: int = 160
    refine_min_steps: int = 20
    # The projection's SDF active sets are chosen afresh at the start of each round (and every
    # few calls within it, ObjectiveConfig.refresh_every).
    refine_round_steps: int = 20
    refine_block_frames: int = 1800  # longer motions are projected in overlapping blocks
    # The projection's joint-acceleration weight (elgar_phys.physics.objective.ObjectiveWeights). A
    # sample's notes change fast and its jitter is the sampler's: in a short solve the objective's
    # 0.15 (set for captured performances, whose jerk it keeps) holds the hand back from its
    # shifts; held-out pieces, projection alone: implied pitch 95.4 / 94.5 / 93.9 % at 0.02 /
    # 0.05 / 0.15, the demo's jerk 175 / 121 / ~70 against 163 unrefined.
    refine_acceleration: float = 0.05
    # Re-pose short runs of frames that stay deep inside between checks (refine.RepairConfig).
    # With the shipped model it took held-out clip 1's thumb in the fingerboard from 17.3 to
    # 2.0 mm and clip 4's from 15.0 to 6.5 mm and left the other three pieces as they were
    # (experiments/model_table.py --refine [--no-repair]); a sample that passes early is untouched.
    refine_repair: bool = True
    # The pitch the projection plays: "check", the check's own track of the recording (what
    # the verdict then measures; cached, so the check after it reads it again for nothing), or
    # "features", the f0 of the features the model heard. Without a recording: the features'.
    refine_pitch: str = "check"
    # The model hears the recording played again in the project's own voice (the notes of the
    # check's f0, elgar_phys.pipeline.revoice) rather than the recording itself.
    revoice: bool = False

    def windows_at_once(self) -> tuple[int, int]:
        """(chunk_windows, batch_windows) with the device's defaults filled in."""
        cpu = torch.device(self.device).type == "cpu"
        chunk = self.chunk_windows or (64 if cpu else 256)
        return chunk, self.batch_windows or (16 if cpu else 64)

    def __post_init__(self) -> None:
        if self.steps is not None and self.steps < 1:
            raise UsageError("GenerateConfig.steps must be at least 1")
        if self.refine_steps < 0:
            raise UsageError("GenerateConfig.refine_steps must be at least 0")
        if self.refine_min_steps < 0 or self.refine_round_steps < 1:
            raise UsageError("GenerateConfig.refine_min_steps must be at least 0, "
                             "GenerateConfig.refine_round_steps at least 1")
        if self.refine_pitch not in ("check", "features"):
            raise UsageError("GenerateConfig.refine_pitch must be 'check' or 'features', not "
                             f"{self.refine_pitch!r}")
        if self.guidance is not None and not (np.isfinite(self.guidance) and self.guidance >= 0):
            raise UsageError("GenerateConfig.guidance must be a number >= 0")
        if self.precision not in PRECISIONS:
            raise UsageError(f"GenerateConfig.precision must be one of {', '.join(PRECISIONS)}")

    def with_sampling(self, sampling) -> GenerateConfig:
        """This config with guidance and steps it leaves open (None) taken from `sampling`
        (a `SamplingConfig`)."""
        if self.guidance is not None and self.steps is not None:
            return self
        return replace(self, guidance=sampling.guidance if self.guidance is None
                       else self.guidance, steps=sampling.steps if self.steps is None
                       else self.steps)

    def for_model(self, model: LoadedModel) -> GenerateConfig:
        """This config with the checkpoint's sampling defaults where it leaves them open."""
        return self.with_sampling(model.sampling)

    def compute_dtype(self) -> torch.dtype:
        """The dtype of the denoiser's matrix work on `device` (resolving "auto")."""
        if self.precision != "auto":
            return getattr(torch, self.precision)
        return torch.bfloat16 if native_bfloat16(self.device) else torch.float32


PRECISIONS = ("auto", "float32", "bfloat16")


def native_bfloat16(device: str | torch.device) -> bool:
    """Whether bfloat16 matrix products run natively (faster than float32) on `device`."""
    device = torch.device(device)
    if device.type == "cuda":
        return torch.cuda.is_bf16_supported()
    if device.type == "cpu":
        return bool(torch.ops.mkldnn._is_mkldnn_bf16_supported())
    return False


# --- where models and the demo recording live -----------------------------------------------

def package_data(name: str) -> Path:
    return Path(str(resources.files("elgar_phys.data").joinpath(name)))


def default_model_dir() -> Path:
    return package_data("default_model")


def models_root() -> Path:
    import os

    return Path(os.environ.get(MODELS_ENV, Path.home() / ".cache" / "elgar-phys" / "models"))


def resolve_checkpoint(checkpoint: str | Path | None = None, config: str | None = None) -> Path:
    """The checkpoint folder: `checkpoint` itself, or the model named `config` ("default": the
    model shipped in the package; other names: $ELGAR_PHYS_MODELS/NAME)."""
    if checkpoint is not None and config is not None:
        raise UsageError("give a checkpoint folder or a model name, not both")
    if checkpoint is not None:
        return Path(checkpoint)
    name = config or DEFAULT_MODEL
    path = default_model_dir() if name == DEFAULT_MODEL else models_root() / name
    if not (path / "config.json").is_file():
        where = "shipped in the package" if name == DEFAULT_MODEL else f"in {models_root()}"
        raise CheckpointError(f"no trained model '{name}' {where} ({path}): train one "
                              "(scripts/train_default.sh) or give its checkpoint folder")
    return path


def demo_audio_path() -> Path:
    path = package_data(DEMO_AUDIO)
    if not path.is_file():
        raise UsageError(f"no demo recording shipped ({path}); give an audio file")
    return path


# --- features -------------------------------------------------------------------------------

def f0_from_features(features: np.ndarray, spec) -> tuple[np.ndarray, np.ndarray] | None:
    """(f0 Hz, voiced) from the pitch columns of audio features; None for precomputed ones."""
    from elgar_phys.audio.features import PITCH_REF_HZ

    if spec.kind != "audio":
        return None
    col = spec.slices()["pitch"].start
    voiced = features[:, col + 2] > 0.5
    f0 = np.where(voiced, PITCH_REF_HZ * np.exp2(features[:, col].astype(np.float64)), 0.0)
    return f0, voiced


def is_resting(features: np.ndarray, spec) -> bool:
    """No playing in these features (too few voiced frames): the performer rests, unsampled."""
    pitch = f0_from_features(features, spec)
    return pitch is not None and pitch[1].mean() < MIN_VOICED_SHARE


def input_features(spec, audio: str | Path | None = None, features: str | Path | None = None,
                   device: str = "cpu", progress: Callable[[int, int], None] | None = None
                   ) -> np.ndarray:
    """(T, spec.dim) raw features of a recording, or loaded from a precomputed `.npy`."""
    from elgar_phys.audio.decode import AudioError
    from elgar_phys.audio.features import FeatureError, features_from_file, load_feature_array

    try:
        if features is not None:
            return load_feature_array(features, fps=spec.fps, dim=spec.dim)
        if spec.kind != "audio":
            raise UsageError("this model reads precomputed features: give a features .npy")
        path = Path(audio) if audio is not None else demo_audio_path()
        return features_from_file(path, spec, device=device, progress=progress)
    except (AudioError, FeatureError) as err:
        raise UsageError(str(err)) from None


def recording_features(spec, audio: str | Path | None, config: GenerateConfig,
                       progress: Callable[[int, int], None] | None = None) -> np.ndarray:
    """The features the model hears for a recording (the demo's if None): its own, or with
    `config.revoice` those of its notes played in the project's voice."""
    if config.revoice:
        return revoiced_features(spec, audio, config, progress)
    return input_features(spec, audio, None, config.device, progress)


def revoiced_features(spec, audio: str | Path | None, config: GenerateConfig,
                      progress: Callable[[int, int], None] | None = None) -> np.ndarray:
    """The features of the recording played again in the project's own voice
    (`elgar_phys.pipeline.revoice`), frame for frame as long as the recording's own, with the
    recording's own polarity columns: the waveform's sign, which turns with the bow, is the
    cue the model reads the bowing from, and the planners' bowing is not the player's."""
    from elgar_phys.audio.decode import AudioError, audio_duration_s, load_audio
    from elgar_phys.audio.features import (
        FeatureError,
        compute_features,
        num_feature_frames,
        polarity_features,
    )
    from elgar_phys.audio.targets import AUDIO_MARGIN_S
    from elgar_phys.pipeline.revoice import RevoiceConfig, revoiced_samples

    if spec.kind != "audio":
        raise UsageError("this model reads precomputed features: give a features .npy")
    path = Path(audio) if audio is not None else demo_audio_path()
    try:
        count = num_feature_frames(int(round(audio_duration_s(path) * spec.sample_rate)),
                                   spec.sample_rate, spec.fps)
        # The span the check of the motion tracks, so that both read one cached f0 track.
        span = count / spec.fps + AUDIO_MARGIN_S
        revoice = RevoiceConfig(seed=config.seed)
        columns = spec.slices().get("polarity")
        polarity = None
        if columns is not None:
            own, sr = load_audio(path, spec.sample_rate, span)
            polarity = polarity_features(own, sr, spec, count)
        # The same polarity sets the strokes, where it is taken at the track's frame rate.
        cue = polarity[:, 0] if polarity is not None and spec.fps == revoice.pitch.fps else None
        samples, _ = revoiced_samples(path, spec.fps, spec.sample_rate, revoice,
                                      max_seconds=span, bow_cue=cue)
        feats = compute_features(samples, spec.sample_rate, spec, count, config.device,
                                 progress)
        if polarity is not None:
            feats[:, columns] = polarity
        return feats
    except (AudioError, FeatureError) as err:
        raise UsageError(str(err)) from None


# --- sampling -------------------------------------------------------------------------------

def _model_input(model: LoadedModel, features: np.ndarray, config: GenerateConfig
                 ) -> tuple[torch.Tensor, torch.Generator]:
    """Raw (T, F) features normalised on the config's device, and the generator its seed
    starts there: what a recording's sample is drawn from, alone or with others."""
    device = torch.device(config.device)
    g = torch.Generator(device=device)
    g.manual_seed(config.seed)
    audio = model.feature_normalizer.normalize(
        torch.as_tensor(features, dtype=torch.float32).to(device))
    return audio, g


def sample_motion_vectors(model: LoadedModel, features: np.ndarray, config: GenerateConfig,
                          progress: Callable[[int, int], None] | None = None,
                          chunk_guidance=None) -> torch.Tensor:
    """(T, 309) raw model vectors for (T, F) raw features (any T: the long-form sampler pads
    a short input to one window and takes long ones in chunks of windows). `chunk_guidance`:
    see `sample_long` (`sampling_guidance` builds the physics one)."""
    from elgar_phys.model.longform import sample_long

    config = config.for_model(model)
    window = int(model.denoiser.config.window)
    audio, g = _model_input(model, features, config)
    chunk_windows, batch_windows = config.windows_at_once()
    with torch.no_grad(), model.denoiser.computing_in(config.compute_dtype()) as denoiser:
        x = sample_long(denoiser, model.diffusion, audio, window=window,
                        overlap=min(config.overlap, window - 1), steps=config.steps,
                        guidance=config.guidance, generator=g,
                        chunk_windows=chunk_windows, batch_windows=batch_windows,
                        progress=progress, chunk_guidance=chunk_guidance,
                        cuda_graphs=config.cuda_graphs)
    return model.motion_normalizer.denormalize(x.float()).cpu()


def sample_many_vectors(model: LoadedModel, features: list[np.ndarray], config: GenerateConfig
                        ) -> list[torch.Tensor]:
    """`sample_motion_vectors` of several recordings at once (unguided): those that fit one
    chunk of windows share every denoiser pass (`model.longform.sample_many`), longer ones are
    sampled alone. Each recording's sample is the one it gets alone, up to rounding."""
    from elgar_phys.model.longform import sample_many, windows_needed

    config = config.for_model(model)
    window = int(model.denoiser.config.window)
    overlap = min(config.overlap, window - 1)
    chunk_windows, batch_windows = config.windows_at_once()
    out: list[torch.Tensor | None] = [None] * len(features)
    together = [i for i, f in enumerate(features)
                if windows_needed(len(f), window, overlap) <= chunk_windows]
    for i in sorted(set(range(len(features))) - set(together)):
        out[i] = sample_motion_vectors(model, features[i], config)
    if together:
        audio, generators = zip(*(_model_input(model, features[i], config) for i in together),
                                strict=True)
        with torch.no_grad(), model.denoiser.computing_in(config.compute_dtype()) as denoiser:
            xs = sample_many(denoiser, model.diffusion, list(audio), list(generators),
                             window=window,
                             overlap=overlap, steps=config.steps, guidance=config.guidance,
                             batch_windows=batch_windows, cuda_graphs=config.cuda_graphs)
        for i, x in zip(together, xs, strict=True):
            out[i] = model.motion_normalizer.denormalize(x.float()).cpu()
    return out


def sampling_guidance(model: LoadedModel, targets, config: GenerateConfig):
    """The physics guidance (`elgar_phys.physics.guidance.SamplingGuidance`) of a sample towards
    PlayingTargets `targets` of the whole clip; None when `config.guide` is off."""
    if not config.guide.active:
        return None
    from elgar_phys.physics.guidance import SamplingGuidance

    config = config.for_model(model)
    timesteps = model.diffusion.ddim_timesteps(config.steps)
    return SamplingGuidance(config.guide, targets, model.motion_normalizer, timesteps,
                            model.diffusion.num_steps, device=config.device)


def resting_motion(num_frames: int, fps: float) -> Motion:
    """The performer at rest, holding the bow still: the first frame of the built-in demo
    performance (same body, root and instrument), repeated."""
    from elgar_phys.motion.file import load_motion

    first = load_motion(package_data("demo_scale.npz")).slice(0, 1)
    rep = lambda a: np.repeat(a, num_frames, axis=0)  # noqa: E731
    return Motion(poses=rep(first.poses), trans=rep(first.trans), betas=first.betas, fps=fps,
                  gender=first.gender, bow_dir=rep(first.bow_dir))


def with_targets(motion: Motion, f0: np.ndarray, voiced: np.ndarray,
                 block_frames: int | None = None, targets=None):
    """The motion with f0 and contact targets attached, and the PlayingTargets they come from.

    The contact string of a voiced frame is the one FCD measures against: the open string when
    f0 is an open-string pitch, else the candidate stop nearest the generated left fingertips.
    FK runs over blocks of `block_frames` frames (default: the check's), so a long motion needs
    the memory of one block. `targets`: the PlayingTargets of (f0, voiced) when the caller has
    them already.
    """
    from elgar_phys.audio.targets import targets_from_f0
    from elgar_phys.check.measure import CheckConfig, contact_strings
    from elgar_phys.motion.positions import chunked_positions

    if targets is None:
        targets = targets_from_f0(f0, voiced, source="features f0")
    pos = chunked_positions(motion, chunk_frames=block_frames or CheckConfig.chunk_frames)
    string = np.where(targets.voiced, contact_strings(pos.left_fingertips, targets)[0], -1)
    rows = np.arange(len(string))
    fraction = np.where(string >= 0, targets.fractions[rows, np.maximum(string, 0)], 1.0)
    fraction = np.nan_to_num(fraction, nan=1.0)
    return replace(motion, f0=targets.f0_hz, contact_string=string,
                   contact_fraction=fraction), targets


@dataclass
class Generation:
    motion: Motion
    # elgar_phys.audio.targets.PlayingTargets: the projection's (GenerateConfig.refine_pitch) where
    # it ran, else those of the features' f0
    targets: object | None
    resting: bool  # no playing found: the performer at rest instead of a sample
    before_refine: Motion | None = None  # the sample (guided, if so) before the projection
    refine_info: object | None = None  # elgar_phys.physics.refine.RefineInfo
    # elgar_phys.physics.guidance.SamplingGuidance, when sampling was guided (its calls and
    # seconds)
    guidance: object | None = None
    # Wall seconds: model (loading), features, sampling (guidance included), targets (and the
    # audio's hash), refine (post-hoc).
    timings: dict[str, float] = field(default_factory=dict)


def generate(audio: str | Path | None = None, features: str | Path | np.ndarray | None = None,
             checkpoint: LoadedModel | str | Path | None = None, seed: int = 0,
             guidance: float | None = None, steps: int | None = None, device: str = "cpu",
             refine: bool = False, overlap: int = OVERLAP_FRAMES,
             warn: Callable[[str], None] | None = None, repair: bool = True,
             revoice: bool = False) -> Motion:
    """Motion for a recording (the shipped demo when neither `audio` nor `features` is given).

    `features` is a (T, F) array or a `.npy` file of raw features in the checkpoint's feature
    spec. Audio without playing (under 2 % voiced frames: silence, noise) gives the resting
    performer and a warning instead of a sample. `guidance`, `steps`: CFG weight and DDIM steps
    (None: the checkpoint's). `refine`: the post-hoc projection of elgar_phys.physics.refine
    (`refine_steps`; the sampler's physics guidance only where `GenerateConfig.guide` asks for
    it); `repair`:
    with `GenerateConfig.refine_repair`; `revoice`: `GenerateConfig.revoice`.
    """
    return generate_detailed(audio, features, checkpoint, GenerateConfig(
        seed=seed, guidance=guidance, steps=steps, overlap=overlap, device=device,
        refine_repair=repair, revoice=revoice),
        refine=refine, warn=warn).motion


def generate_detailed(audio: str | Path | None = None,
                      features: str | Path | np.ndarray | None = None,
                      checkpoint: LoadedModel | str | Path | None = None,
                      config: GenerateConfig | None = None, refine: bool = False,
                      warn: Callable[[str], None] | None = None,
                      progress: Callable[[str, int, int], None] | None = None,
                      vectors: torch.Tensor | None = None) -> Generation:
    """`generate` with what happened on the way; `progress(stage, done, total)` for
    "features" blocks, "sampling" windows and "refine" steps. `refine`: physics guidance of
    the sampler (`config.guide`, where the features give f0) and the post-hoc projection
    (`config.refine_steps`). `vectors`: the unguided sample of these features, when the caller
    sampled it with other recordings' (`sample_many_vectors`)."""
    config = config or GenerateConfig()
    timings: dict[str, float] = {}
    clock = time.perf_counter()

    def lap(name: str) -> None:
        nonlocal clock
        now = time.perf_counter()
        timings[name] = timings.get(name, 0.0) + now - clock
        clock = now

    warn = warn or (lambda msg: warnings.warn(msg, stacklevel=3))
    stage = (lambda name: None) if progress is None else (
        lambda name: lambda done, total: progress(name, done, total))
    model = checkpoint if isinstance(checkpoint, LoadedModel) else load_checkpoint(
        resolve_checkpoint(checkpoint), config.device)
    config = config.for_model(model)
    lap("model")
    spec = model.feature_spec
    if isinstance(features, np.ndarray):
        feats = np.asarray(features, dtype=np.float32)
        if feats.ndim != 2 or feats.shape[1] != spec.dim or len(feats) == 0:
            raise UsageError(f"features must be (T, {spec.dim}), got {feats.shape}")
    elif features is None:
        feats = recording_features(spec, audio, config, stage("features"))
    else:
        feats = input_features(spec, audio, features, config.device, stage("features"))
    pitch = f0_from_features(feats, spec)
    resting = is_resting(feats, spec)
    if len(feats) / spec.fps <= MIN_SECONDS:
        warn(f"the recording lasts {len(feats) / spec.fps:.2f} s: too short to show a "
             "performance (the model plays windows of several seconds)")
    lap("features")
    guide = pitch_targets = None
    if resting:
        warn(f"no playing found in the recording ({pitch[1].mean():.1%} voiced frames): "
             "writing the performer at rest")
        motion = resting_motion(len(feats), spec.fps)
    else:
        from elgar_phys.motion.file import from_model_vector

        if refine and pitch is not None:
            from elgar_phys.audio.targets import targets_from_f0

            pitch_targets = targets_from_f0(*pitch, source="features f0")
            guide = sampling_guidance(model, pitch_targets, config)
        if vectors is not None and guide is not None:
            raise ValueError("a sample made elsewhere cannot be guided here")
        if vectors is None:
            vectors = sample_motion_vectors(model, feats, config, stage("sampling"), guide)
        motion = from_model_vector(vectors, fps=spec.fps)
    lap("sampling")
    targets = None
    if pitch is not None:
        motion, targets = with_targets(motion, *pitch, targets=pitch_targets)
    if audio is not None and (features is None or isinstance(features, np.ndarray)):
        from elgar_phys.audio.decode import audio_sha256

        motion = replace(motion, audio_sha256=audio_sha256(audio))
    lap("targets")
    result = Generation(motion, targets, resting, guidance=guide, timings=timings)
    if refine and config.refine_steps > 0:
        from elgar_phys.physics.objective import ObjectiveConfig, ObjectiveWeights
        from elgar_phys.physics.refine import RefineConfig, RepairConfig, refine_in_blocks

        # Tangent-plane SDF costs between exact queries; a check after each round.
        if config.refine_pitch == "check" and audio is not None:
            from elgar_phys.check.verdict import check_targets

            targets = check_targets(audio, motion.num_frames, spec.fps)
        refined, info = refine_in_blocks(motion, targets, RefineConfig(
            steps=config.refine_steps, min_steps=min(config.refine_min_steps, config.refine_steps),
            check_every=max(1, min(config.refine_round_steps, config.refine_steps)),
            objective=ObjectiveConfig(sdf_mode="linear", weights=ObjectiveWeights(
                acceleration=config.refine_acceleration)), device=config.device,
            repair=RepairConfig() if config.refine_repair else None,
            on_round=stage("refine")),
            block_frames=config.refine_block_frames)
        lap("refine")
        result = Generation(refined, targets, resting, motion, info, guide, timings)
    return result
