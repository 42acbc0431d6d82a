"""Checkpoints: safetensors weights plus one JSON file, never pickle.

A checkpoint is a folder:

    config.json          format tag + version, denoiser / diffusion configs, loss weights,
                         feature spec + FEATURE_VERSION, motion and feature normalisation stats,
                         sampling defaults (CFG guidance weight and DDIM steps that `generate`
                         uses unless told otherwise), training step, data manifest hash,
                         sha256 of every weight file
    model.safetensors    the trained weights (absent in a shipped, EMA-only export)
    ema.safetensors      exponential moving average of the weights (what generation uses)
    training_state/      only for exact resume: optimizer.safetensors + state.json (step,
                         optimizer groups, sampler position) and rng_rank<r>.safetensors +
                         rng_rank<r>.json for every rank of the run

`load_checkpoint` checks everything it reads and raises `CheckpointError` with one line that
says what is wrong: missing files, a corrupt or tampered weight file (its hash), missing or
unexpected keys, wrong shapes, a feature version the code no longer computes.
"""

from __future__ import annotations

import hashlib
import random
import shutil
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from elgar_phys.core import atomic, inputs
from elgar_phys.core.inputs import InputError
from elgar_phys.errors import UsageError

FORMAT_TAG = "elgar-phys-checkpoint"
FORMAT_VERSION = 1
CONFIG_FILE = "config.json"
MODEL_FILE = "model.safetensors"
EMA_FILE = "ema.safetensors"
STATE_DIR = "training_state"
OPTIMIZER_FILE = "optimizer.safetensors"
STATE_FILE = "state.json"


class CheckpointError(UsageError):
    """A checkpoint that cannot be used; the message is one line meant for the user."""


@dataclass
class LoadedModel:
    """Everything generation needs from a checkpoint, ready on one device."""

    denoiser: nn.Module
    diffusion: Any  # elgar_phys.model.diffusion.Diffusion
    feature_spec: Any  # elgar_phys.audio.features.FeatureSpec
    motion_normalizer: Any  # elgar_phys.model.normalizer.Normalizer
    feature_normalizer: Any
    config: dict
    path: Path
    weights: str  # "ema" or "model": which file the denoiser holds

    @property
    def sampling(self):
        """The checkpoint's sampling defaults (`sampling_config`)."""
        return sampling_config(self.config)


# --- small file helpers ---------------------------------------------------------------------

def sha256_file(path: str | Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def write_json_atomic(path: Path, data: Any) -> None:
    atomic.write_json(path, data, indent=1, sort_keys=True)


def _cpu_tensors(tensors: Mapping[str, torch.Tensor], dtype: torch.dtype | None = None
                 ) -> dict[str, torch.Tensor]:
    """Detached, contiguous CPU copies (safetensors refuses tensors that share memory)."""
    out = {}
    for name, t in tensors.items():
        t = t.detach().to("cpu")
        if dtype is not None and t.is_floating_point():
            t = t.to(dtype)
        out[name] = t.contiguous().clone()
    return out


def save_tensors(path: Path, tensors: Mapping[str, torch.Tensor],
                 dtype: torch.dtype | None = None) -> None:
    from safetensors.torch import save_file

    with atomic.atomic_path(path) as tmp:
        save_file(_cpu_tensors(tensors, dtype), str(tmp))


def load_tensors(path: Path, device: str | torch.device = "cpu") -> dict[str, torch.Tensor]:
    from safetensors.torch import load_file

    if not path.is_file():
        raise CheckpointError(f"{path}: missing")
    try:
        return load_file(str(path), device=str(device))
    except Exception as err:  # safetensors raises its own error types for a damaged header
        raise CheckpointError(f"{path}: corrupt safetensors file ({_one_line(err)})") from None


def _one_line(err: BaseException) -> str:
    return " ".join(str(err).split())[:200]


# --- weights --------------------------------------------------------------------------------

def unwrap(model: nn.Module) -> nn.Module:
    """The module inside DistributedDataParallel (or the model itself)."""
    return model.module if hasattr(model, "module") else model


def save_checkpoint(directory: str | Path, model: nn.Module | None, config: Mapping[str, Any],
                    feature_spec: Any, normalizers: Mapping[str, Any],
                    extra: Mapping[str, Any] | None = None,
                    ema_state: Mapping[str, torch.Tensor] | None = None,
                    dtype: torch.dtype | None = None) -> Path:
    """Write weights and config.json into `directory` (created; files replaced atomically).

    `config` holds the JSON-able "denoiser", "diffusion" and "loss_weights" dicts and
    optionally "sampling" (`SamplingConfig` fields; missing ones get its defaults, which are
    written too); `normalizers` the "motion" and "features" `Normalizer`s; `extra` anything
    else for config.json (training step, data manifest hash, the train config). `ema_state` is
    the EMA state dict; `dtype` casts floating weights (float16 for the shipped model). `model`
    may be None for an EMA-only export.
    """
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    files: dict[str, str] = {}
    if model is not None:
        save_tensors(directory / MODEL_FILE, unwrap(model).state_dict(), dtype)
        files[MODEL_FILE] = sha256_file(directory / MODEL_FILE)
    if ema_state is not None:
        save_tensors(directory / EMA_FILE, ema_state, dtype)
        files[EMA_FILE] = sha256_file(directory / EMA_FILE)
    if not files:
        raise ValueError("a checkpoint needs the model weights, the EMA weights or both")
    from elgar_phys.model.diffusion import SamplingConfig

    spec = feature_spec.to_dict() if hasattr(feature_spec, "to_dict") else dict(feature_spec)
    sampling = SamplingConfig.from_dict(config.get("sampling", {})).to_dict()
    data = {
        "format": FORMAT_TAG, "format_version": FORMAT_VERSION,
        "denoiser": dict(config["denoiser"]), "diffusion": dict(config["diffusion"]),
        "loss_weights": dict(config.get("loss_weights", {})), "sampling": sampling,
        "feature_spec": spec, "feature_version": int(spec.get("version", 1)),
        "motion_normalizer": normalizers["motion"].to_dict(),
        "feature_normalizer": normalizers["features"].to_dict(),
        "weights": files,
        **dict(extra or {}),
    }
    for stale in (MODEL_FILE, EMA_FILE):
        if stale not in files:
            (directory / stale).unlink(missing_ok=True)
    write_json_atomic(directory / CONFIG_FILE, data)
    return directory


def _read_json(file: Path, what: str):
    """A JSON file of the checkpoint, its errors said as the checkpoint's."""
    try:
        return inputs.read_json(file, what)
    except InputError as err:
        raise CheckpointError(str(err)) from None


def read_config(path: str | Path) -> dict:
    """config.json of a checkpoint folder, checked for its format tag and version and every
    size it would build (`check_config`) before anything is built from it."""
    path = Path(path)
    if not path.exists():
        raise CheckpointError(f"{path}: no such checkpoint")
    if not path.is_dir():
        raise CheckpointError(f"{path}: a checkpoint is a folder with {CONFIG_FILE}")
    file = path / CONFIG_FILE
    if not file.exists():
        raise CheckpointError(f"{path}: not a checkpoint (no {CONFIG_FILE})")
    data = _read_json(file, "checkpoint config")
    if not isinstance(data, dict) or data.get("format") != FORMAT_TAG:
        raise CheckpointError(f"{file}: not an elgar-phys checkpoint")
    version = data.get("format_version")
    if isinstance(version, bool) or not isinstance(version, int) or version < 1:
        raise CheckpointError(f"{file}: 'format_version' must be a positive integer, not "
                              f"{inputs.shown(version)}")
    if version > FORMAT_VERSION:
        raise CheckpointError(f"{file}: checkpoint format {version} is newer than this tool "
                              f"({FORMAT_VERSION})")
    needed = ("denoiser", "diffusion", "feature_spec", "feature_version", "motion_normalizer",
              "feature_normalizer", "weights")
    missing = [k for k in needed if k not in data]
    if missing:
        raise CheckpointError(f"{file}: missing entries {missing}")
    try:
        check_config(data)
    except InputError as err:
        raise CheckpointError(f"{file}: {err}") from None
    return data


@dataclass(frozen=True)
class ConfigLimits:
    """The largest model, schedule and features a checkpoint may ask for: far beyond ELGAR's
    paper model (width 512, depth 8, 1000 diffusion steps), small enough to refuse a config
    that would allocate gigabytes or run for hours before its weights are even compared."""

    width: int = 4096
    depth: int = 64
    heads: int = 64
    layers: int = 16
    ff_mult: float = 16.0
    window: int = 2000
    steps: int = 100_000
    motion_dim: int = 4096
    audio_dim: int = 65_536
    sample_rate: tuple[int, int] = (4000, 192_000)
    fps: tuple[float, float] = (1.0, 1000.0)
    n_fft: int = 1 << 16
    n_mels: int = 1024
    block_frames: int = 1_000_000


CONFIG_LIMITS = ConfigLimits()


def _section(data: dict, name: str) -> dict:
    value = data.get(name)
    if not isinstance(value, dict):
        raise InputError(f"'{name}' must be an object")
    return value


def check_config(data: dict) -> None:
    """InputError naming the field when a size or value of config.json is out of range (see
    `ConfigLimits`) or the normalisation statistics do not fit the model."""
    lim = CONFIG_LIMITS
    num = inputs.number
    den, dif, spec = (_section(data, k) for k in ("denoiser", "diffusion", "feature_spec"))
    ints = {"width": lim.width, "depth": lim.depth, "heads": lim.heads, "window": lim.window,
            "audio_layers": lim.layers, "max_steps": lim.steps, "motion_dim": lim.motion_dim,
            "audio_dim": lim.audio_dim}
    for key, hi in ints.items():
        if key in den:
            num(den[key], f"denoiser.{key}", 0 if key == "audio_layers" else 1, hi, integer=True)
    if den.get("window", 2) < 2:
        raise InputError("'denoiser.window' must be at least 2 frames")
    for key in ("ff_mult", "audio_ff_mult"):
        if key in den:
            num(den[key], f"denoiser.{key}", 0.0, lim.ff_mult)
            if den[key] <= 0:
                raise InputError(f"'denoiser.{key}' must be positive")
    if "dropout" in den:
        num(den["dropout"], "denoiser.dropout", 0.0, 1.0)
    if "steps" in dif:
        num(dif["steps"], "diffusion.steps", 2, lim.steps, integer=True)
    for key in ("cond_drop", "cosine_offset", "max_beta"):
        if key in dif:
            num(dif[key], f"diffusion.{key}", 0.0, 1.0)
    for key, (lo, hi) in (("sample_rate", lim.sample_rate), ("fps", lim.fps)):
        if key in spec:
            num(spec[key], f"feature_spec.{key}", lo, hi, integer=key == "sample_rate")
    for key, hi in (("n_fft", lim.n_fft), ("chroma_n_fft", lim.n_fft), ("n_mels", lim.n_mels),
                    ("block_frames", lim.block_frames), ("precomputed_dim", lim.audio_dim),
                    ("version", 1000)):
        if key in spec:
            num(spec[key], f"feature_spec.{key}", 0 if key == "precomputed_dim" else 1, hi,
                integer=True)
    for key in ("mel_fmin", "mel_fmax", "chroma_fmin", "chroma_fmax"):
        if key in spec:
            num(spec[key], f"feature_spec.{key}", 0.0, 1e6)
    num(data["feature_version"], "feature_version", 1, 1000, integer=True)
    for name in ("motion_normalizer", "feature_normalizer"):
        _check_normalizer(_section(data, name), name)
    if "sampling" in data:
        from elgar_phys.model.diffusion import SamplingConfig

        section = _section(data, "sampling")
        try:
            sampling = SamplingConfig.from_dict(section)
        except ValueError as err:
            raise InputError(f"'sampling': {err}") from None
        num(sampling.steps, "sampling.steps", 1, lim.steps, integer=True)
    dims = {"motion_normalizer": den.get("motion_dim"), "feature_normalizer": den.get("audio_dim")}
    for name, want in dims.items():
        got = len(data[name]["mean"])
        if want is not None and got != want:
            raise InputError(f"'{name}' holds {got} values, the denoiser has {want} channels")
    if not isinstance(data.get("weights"), dict) or not all(
            isinstance(k, str) and isinstance(v, str) for k, v in data["weights"].items()):
        raise InputError("'weights' must map file names to sha256 digests")


def _check_normalizer(d: dict, name: str) -> None:
    for key in ("mean", "std"):
        values = d.get(key)
        if not isinstance(values, list) or not values or len(values) > CONFIG_LIMITS.audio_dim:
            raise InputError(f"'{name}.{key}' must be a list of 1 to "
                             f"{CONFIG_LIMITS.audio_dim} numbers")
        for i, v in enumerate(values):
            inputs.number(v, f"{name}.{key}[{i}]")
    if len(d["mean"]) != len(d["std"]):
        raise InputError(f"'{name}': mean and std differ in length")
    if any(v < 0 for v in d["std"]):
        raise InputError(f"'{name}.std' holds a negative value")
    if "min_std" in d:
        inputs.number(d["min_std"], f"{name}.min_std", 0.0, 1e6)


def safetensors_shapes(file: Path) -> dict[str, tuple[int, ...]]:
    """Tensor shapes from a safetensors header (its first 8 bytes give the header's length),
    without reading the weights."""
    import struct

    try:
        with open(inputs.regular_file(file, "weight file"), "rb") as f:
            head = f.read(8)
            if len(head) != 8:
                raise CheckpointError(f"{file}: corrupt safetensors file (truncated header)")
            (length,) = struct.unpack("<Q", head)
            if length > min(100 << 20, file.stat().st_size):
                raise CheckpointError(f"{file}: corrupt safetensors file (header length)")
            header = inputs.parse_json(f.read(length), str(file))
    except InputError as err:
        raise CheckpointError(str(err)) from None
    if not isinstance(header, dict):
        raise CheckpointError(f"{file}: corrupt safetensors file (header)")
    shapes = {}
    for key, entry in header.items():
        if key == "__metadata__":
            continue
        shape = entry.get("shape") if isinstance(entry, dict) else None
        if not isinstance(shape, list) or not all(
                isinstance(d, int) and not isinstance(d, bool) and d >= 0 for d in shape):
            raise CheckpointError(f"{file}: corrupt safetensors file ('{key}' shape)")
        shapes[key] = tuple(shape)
    return shapes


def check_weights_fit(denoiser_config: Any, file: Path) -> None:
    """CheckpointError unless the weight file holds exactly the tensors (names and shapes) of
    the model `denoiser_config` describes. The model is laid out on the meta device, which
    allocates nothing, so an oversized config is refused before it costs memory."""
    from elgar_phys.model.denoiser import Denoiser

    with torch.device("meta"):
        expected = {k: tuple(v.shape) for k, v in Denoiser(denoiser_config).state_dict().items()}
    _check_shapes(expected, safetensors_shapes(file), file)


def _check_shapes(expected: Mapping[str, tuple[int, ...]], got: Mapping[str, tuple[int, ...]],
                  source: Path) -> None:
    """CheckpointError naming the first missing, unexpected or misshapen tensor."""
    missing = sorted(set(expected) - set(got))
    unexpected = sorted(set(got) - set(expected))
    if missing or unexpected:
        parts = []
        if missing:
            parts.append(f"{len(missing)} missing (first {missing[0]})")
        if unexpected:
            parts.append(f"{len(unexpected)} unexpected (first {unexpected[0]})")
        raise CheckpointError(f"{source}: weights do not fit the model: {', '.join(parts)}")
    for key, want in expected.items():
        if tuple(got[key]) != tuple(want):
            raise CheckpointError(f"{source}: '{key}' has shape {tuple(got[key])}, the model "
                                  f"expects {tuple(want)}")


def verified_tensors(path: Path, config: dict, name: str, device: str | torch.device = "cpu"
                     ) -> dict[str, torch.Tensor]:
    """A weight file of the checkpoint, refused when its hash differs from config.json's."""
    file = path / name
    want = config["weights"].get(name)
    if want is None or not file.is_file():
        raise CheckpointError(f"{path}: {name} is missing")
    if sha256_file(file) != want:
        raise CheckpointError(f"{file}: corrupt (sha256 differs from {CONFIG_FILE})")
    return load_tensors(file, device)


def load_weights(module: nn.Module, tensors: Mapping[str, torch.Tensor], source: Path) -> None:
    """`load_state_dict` with one clear line for missing/unexpected keys and wrong shapes."""
    expected = {k: tuple(v.shape) for k, v in module.state_dict().items()}
    _check_shapes(expected, {k: tuple(v.shape) for k, v in tensors.items()}, source)
    for key, got in tensors.items():
        if got.is_floating_point() and not torch.isfinite(got).all():
            raise CheckpointError(f"{source}: '{key}' holds NaN or Inf")
    module.load_state_dict(dict(tensors), strict=True)


def require_feature_version(config: dict) -> None:
    """CheckpointError unless config.json's features are ones this code computes."""
    from elgar_phys.audio.features import SUPPORTED_FEATURE_VERSIONS

    version = int(config["feature_version"])
    if version not in SUPPORTED_FEATURE_VERSIONS or version != int(
            config.get("feature_spec", {}).get("version", version)):
        raise CheckpointError(
            f"checkpoint was trained on features version {config['feature_version']}, this "
            f"code computes versions {SUPPORTED_FEATURE_VERSIONS}: retrain or use a matching "
            f"release")


def build_from_config(config: dict, device: str | torch.device = "cpu",
                      weights_file: Path | None = None):
    """(denoiser, diffusion, feature spec, motion normalizer, feature normalizer) from
    config.json, the denoiser freshly initialised on `device` (the normalizers follow their
    input's device); CheckpointError when an entry is unusable, or when `weights_file` holds
    other tensors than the model would (checked before the model is built)."""
    from elgar_phys.audio.features import FeatureSpec
    from elgar_phys.model.denoiser import Denoiser, DenoiserConfig
    from elgar_phys.model.diffusion import Diffusion
    from elgar_phys.model.normalizer import Normalizer

    require_feature_version(config)
    try:
        spec = FeatureSpec.from_dict(config["feature_spec"])
        denoiser_config = DenoiserConfig.from_dict(config["denoiser"])
        diffusion = Diffusion(diffusion_config_from_dict(config["diffusion"]))
        motion_norm = Normalizer.from_dict(config["motion_normalizer"])
        feature_norm = Normalizer.from_dict(config["feature_normalizer"])
    except (KeyError, TypeError, ValueError) as err:
        raise CheckpointError(f"config.json: unusable entry ({_one_line(err)})") from None
    if getattr(denoiser_config, "audio_dim", spec.dim) != spec.dim:
        raise CheckpointError(f"config.json: denoiser expects {denoiser_config.audio_dim} "
                              f"feature channels, the feature spec gives {spec.dim}")
    if weights_file is not None:
        check_weights_fit(denoiser_config, weights_file)
    denoiser = Denoiser(denoiser_config).to(device)
    return denoiser, diffusion, spec, motion_norm, feature_norm


def diffusion_config_from_dict(d: Mapping[str, Any]):
    from elgar_phys.model.diffusion import DiffusionConfig

    return DiffusionConfig.from_dict(d)


def diffusion_config_to_dict(config) -> dict:
    return config.to_dict()


def sampling_config(config: Mapping[str, Any]):
    """The `SamplingConfig` of a checkpoint's config.json: its "sampling" section, where a
    checkpoint written before the section gets SamplingConfig's defaults (the guidance weight
    and steps such checkpoints were sampled at)."""
    from elgar_phys.model.diffusion import SamplingConfig

    try:
        return SamplingConfig.from_dict(config.get("sampling", {}))
    except ValueError as err:
        raise CheckpointError(f"config.json: unusable entry 'sampling' ({_one_line(err)})"
                              ) from None


def load_checkpoint(path: str | Path, device: str | torch.device = "cpu",
                    weights: str = "ema") -> LoadedModel:
    """A checkpoint ready for sampling, in eval mode; EMA weights unless `weights="model"` (or
    the checkpoint has no EMA file)."""
    path = Path(path)
    config = read_config(path)
    name = EMA_FILE if weights == "ema" and EMA_FILE in config["weights"] else MODEL_FILE
    if name not in config["weights"] or not (path / name).is_file():
        raise CheckpointError(f"{path}: {name} is missing")
    denoiser, diffusion, spec, motion_norm, feature_norm = build_from_config(
        config, device, weights_file=path / name)
    load_weights(denoiser, verified_tensors(path, config, name, device), path / name)
    denoiser.eval()
    return LoadedModel(denoiser, diffusion, spec, motion_norm, feature_norm, config, path,
                       "ema" if name == EMA_FILE else "model")


def export_checkpoint(src: str | Path, dst: str | Path, dtype: torch.dtype = torch.float16
                      ) -> Path:
    """The shipped form of a checkpoint: config.json + EMA weights in `dtype`, no training
    state (what elgar_phys/data/default_model/ holds)."""
    src, dst = Path(src), Path(dst)
    config = read_config(src)
    name = EMA_FILE if EMA_FILE in config["weights"] else MODEL_FILE
    tensors = verified_tensors(src, config, name)
    dst.mkdir(parents=True, exist_ok=True)
    save_tensors(dst / EMA_FILE, tensors, dtype)
    (dst / MODEL_FILE).unlink(missing_ok=True)
    shutil.rmtree(dst / STATE_DIR, ignore_errors=True)
    out = dict(config)
    out["weights"] = {EMA_FILE: sha256_file(dst / EMA_FILE)}
    out["exported_from"] = {"step": config.get("step"), "dtype": str(dtype).removeprefix("torch.")}
    write_json_atomic(dst / CONFIG_FILE, out)
    return dst


# --- exact-resume state ---------------------------------------------------------------------

def optimizer_to_files(optimizer: torch.optim.Optimizer) -> tuple[dict[str, torch.Tensor], dict]:
    """AdamW-style state as (tensors, JSON): tensors keyed "<param index>/<name>"."""
    sd = optimizer.state_dict()
    tensors: dict[str, torch.Tensor] = {}
    scalars: dict[str, dict[str, Any]] = {}
    for index, state in sd["state"].items():
        for key, value in state.items():
            if isinstance(value, torch.Tensor):
                tensors[f"{index}/{key}"] = value
            else:
                scalars.setdefault(str(index), {})[key] = value
    return tensors, {"param_groups": sd["param_groups"], "scalars": scalars}


def optimizer_from_files(optimizer: torch.optim.Optimizer, tensors: Mapping[str, torch.Tensor],
                         meta: Mapping[str, Any]) -> None:
    state: dict[int, dict[str, Any]] = {}
    for key, value in tensors.items():
        index, name = key.split("/", 1)
        state.setdefault(int(index), {})[name] = value
    for index, values in meta.get("scalars", {}).items():
        state.setdefault(int(index), {}).update(values)
    groups = meta["param_groups"]
    if len(groups) != len(optimizer.param_groups) or any(
            len(g["params"]) != len(h["params"]) for g, h in zip(groups, optimizer.param_groups,
                                                                  strict=True)):
        raise CheckpointError("training state: optimizer groups do not fit the model")
    optimizer.load_state_dict({"state": state, "param_groups": groups})


def rng_state(generators: Mapping[str, torch.Generator] | None = None
              ) -> tuple[dict[str, torch.Tensor], dict]:
    """Every random state a training rank draws from: torch CPU and CUDA, numpy, Python, and
    named torch generators. Returns (tensors, JSON)."""
    tensors = {"torch_cpu": torch.get_rng_state()}
    if torch.cuda.is_available() and torch.cuda.is_initialized():
        tensors["torch_cuda"] = torch.cuda.get_rng_state()
    for name, g in (generators or {}).items():
        tensors[f"generator/{name}"] = g.get_state()
    # The legacy global numpy state: libraries a dataset uses may draw from it.
    kind, keys, pos, has_gauss, cached = np.random.get_state()  # noqa: NPY002
    version, internal, gauss_next = random.getstate()
    meta = {"numpy": [kind, [int(k) for k in keys], int(pos), int(has_gauss), float(cached)],
            "python": [version, list(internal), gauss_next]}
    return tensors, meta


def set_rng_state(tensors: Mapping[str, torch.Tensor], meta: Mapping[str, Any],
                  generators: Mapping[str, torch.Generator] | None = None) -> None:
    torch.set_rng_state(tensors["torch_cpu"].cpu())
    if "torch_cuda" in tensors and torch.cuda.is_available():
        torch.cuda.set_rng_state(tensors["torch_cuda"].cpu())
    for name, g in (generators or {}).items():
        key = f"generator/{name}"
        if key not in tensors:
            raise CheckpointError(f"training state: no random state for generator '{name}'")
        g.set_state(tensors[key].cpu())
    kind, keys, pos, has_gauss, cached = meta["numpy"]
    np.random.set_state((kind, np.asarray(keys, dtype=np.uint32), pos, has_gauss,  # noqa: NPY002
                         cached))
    version, internal, gauss_next = meta["python"]
    random.setstate((version, tuple(internal), gauss_next))


def save_rank_rng(directory: Path, rank: int,
                  generators: Mapping[str, torch.Generator] | None = None) -> None:
    state_dir = directory / STATE_DIR
    state_dir.mkdir(parents=True, exist_ok=True)
    tensors, meta = rng_state(generators)
    save_tensors(state_dir / f"rng_rank{rank}.safetensors", tensors)
    write_json_atomic(state_dir / f"rng_rank{rank}.json", meta)


def load_rank_rng(directory: Path, rank: int,
                  generators: Mapping[str, torch.Generator] | None = None) -> None:
    state_dir = directory / STATE_DIR
    meta_file = state_dir / f"rng_rank{rank}.json"
    if not meta_file.is_file():
        raise CheckpointError(f"{directory}: no random state for rank {rank} (was the run "
                              "started with another number of processes?)")
    tensors = load_tensors(state_dir / f"rng_rank{rank}.safetensors")
    meta = _read_json(meta_file, "random state")
    set_rng_state(tensors, meta, generators)


def save_training_state(directory: Path, optimizer: torch.optim.Optimizer,
                        state: Mapping[str, Any]) -> None:
    """Optimizer tensors + the JSON state (step, sampler position, world size...)."""
    state_dir = directory / STATE_DIR
    state_dir.mkdir(parents=True, exist_ok=True)
    tensors, meta = optimizer_to_files(optimizer)
    save_tensors(state_dir / OPTIMIZER_FILE, tensors)
    write_json_atomic(state_dir / STATE_FILE, {"optimizer": meta, **dict(state)})


def load_training_state(directory: Path, optimizer: torch.optim.Optimizer,
                        device: str | torch.device = "cpu") -> dict:
    state_dir = directory / STATE_DIR
    file = state_dir / STATE_FILE
    if not file.is_file():
        raise CheckpointError(f"{directory}: no training state to resume from")
    data = _read_json(file, "training state")
    if not isinstance(data, dict) or not isinstance(data.get("optimizer"), dict):
        raise CheckpointError(f"{file}: not a training state")
    tensors = load_tensors(state_dir / OPTIMIZER_FILE, device)
    # Adam keeps its step counters on the CPU unless the optimizer is fused/capturable.
    tensors = {k: (v.cpu() if k.endswith("/step") else v) for k, v in tensors.items()}
    optimizer_from_files(optimizer, tensors, data.pop("optimizer"))
    return data
