"""Audio input: decoding, resampling and the f0 track at the motion frame rate.

Everything downstream (contact targets, the FCD/BSD metrics, implied-pitch checks) reads f0 per
motion frame, so the track is sampled at exactly `fps` with frame t centred at t / fps seconds.
CREPE (torchcrepe, with the weights that ship inside the package) is the default estimator;
librosa's pYIN is the fallback when torchcrepe is not installed. Tracks are cached by the audio
file's hash, the configuration and the decoded span, since CREPE-full is slow on a CPU. Decoding
streams and can stop after a given span, so a long recording costs memory and time for the part
that is used only.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import sys
import types
import warnings
from dataclasses import asdict, dataclass
from fractions import Fraction
from functools import lru_cache
from pathlib import Path

import numpy as np
from scipy.ndimage import median_filter

from elgar_phys.audio.decode import (
    PITCH_SR,
    AudioError,
    audio_sha256,
    check_max_seconds,
    load_audio,
    resample,
)
from elgar_phys.core.pitch import cents  # noqa: F401  (one definition, re-exported)

CREPE_WINDOW = 1024  # CREPE's analysis window, samples at 16 kHz.
CREPE_BINS = 360
CREPE_CENTS_PER_BIN = 20.0
CREPE_CENTS_OFFSET = 1997.3794084376191  # cents of bin 0 relative to 10 Hz (CREPE's grid).
CACHE_VERSION = 2  # bump when the estimator changes so stale cached tracks are not reused.


# ---------------------------------------------------------------------------------------------
# Decoding


# ---------------------------------------------------------------------------------------------
# Pitch tracking


@dataclass(frozen=True)
class PitchConfig:
    fps: float = 30.0
    fmin: float = 60.0  # Hz; cello C2 is 65.4 Hz.
    fmax: float = 1100.0  # Hz; covers the cello's practical range (C6 = 1046.5 Hz).
    method: str = "auto"  # "crepe" | "pyin" | "auto" (crepe if torchcrepe imports, else pyin)
    model: str = "full"  # torchcrepe capacity: "full" or "tiny"
    # CREPE bin decoding: "harmonic" (the Viterbi path and the voicing on the activations'
    # harmonic salience, `elgar_phys.audio.salience`), "viterbi" (on the activations, as the
    # features of the shipped models) or "argmax".
    decoder: str = "harmonic"
    voicing_threshold: float = 0.5  # on the smoothed confidence
    confidence_filter: int = 3  # median-filter width (frames) for the confidence; 1 = none
    silence_db: float = -60.0  # frames quieter than this (RMS, dBFS) are unvoiced
    # CREPE frames per forward pass; None: 64 on the CPU, whose caches make 64 faster than 512
    # with the same activations (1.1x at 10 s, 1.2x at 60 s: benchmarks/bench_f0.py --batch-sizes),
    # 512 on a GPU.
    batch_size: int | None = None
    device: str = "cpu"
    # Low notes read at their second or third partial are moved down to the note
    # (`elgar_phys.audio.subharmonic`); CREPE only.
    subharmonic_check: bool = True

    def __post_init__(self) -> None:
        if self.method not in ("crepe", "pyin", "auto"):
            raise ValueError(f"PitchConfig.method must be crepe, pyin or auto, not {self.method!r}")
        if self.model not in ("full", "tiny"):
            raise ValueError(f"PitchConfig.model must be full or tiny, not {self.model!r}")
        if self.decoder not in ("harmonic", "viterbi", "argmax"):
            raise ValueError("PitchConfig.decoder must be harmonic, viterbi or argmax, not "
                             f"{self.decoder!r}")
        if not 0 < self.fmin < self.fmax:
            raise ValueError("PitchConfig needs 0 < fmin < fmax")
        if self.fps <= 0:
            raise ValueError("PitchConfig.fps must be positive")
        if self.batch_size is not None and self.batch_size < 1:
            raise ValueError("PitchConfig.batch_size must be positive")


@dataclass
class PitchTrack:
    """f0 per motion frame; f0_hz is 0 where `voiced` is False."""

    f0_hz: np.ndarray  # (T,) float32
    confidence: np.ndarray  # (T,) float32 in [0, 1], smoothed
    voiced: np.ndarray  # (T,) bool
    fps: float
    method: str = ""  # the estimator that produced it ("crepe-full", "crepe-tiny", "pyin")
    audio_sha256: str | None = None  # of the file it was tracked from, so callers hash once

    @property
    def times(self) -> np.ndarray:
        """Frame centres in seconds."""
        return np.arange(len(self.f0_hz)) / self.fps

    def __len__(self) -> int:
        return len(self.f0_hz)


def n_frames(n_samples: int, sr: float, fps: float) -> int:
    """T = ceil(duration · fps), robust to float round-off at exact multiples."""
    return max(1, math.ceil(n_samples * fps / sr - 1e-9))


def resolve_method(config: PitchConfig) -> str:
    """The estimator `config` will actually use ("crepe" or "pyin")."""
    if config.method != "auto":
        return config.method
    try:
        _import_torchcrepe()
    except Exception as exc:  # not installed, or installed but broken
        warnings.warn(f"torchcrepe unavailable ({exc}); falling back to librosa pyin for f0",
                      stacklevel=2)
        return "pyin"
    return "crepe"


def estimate_f0(samples: np.ndarray, sr: int, config: PitchConfig | None = None) -> PitchTrack:
    """f0, confidence and voicing at exactly `config.fps` frames per second."""
    config = config or PitchConfig()
    samples = np.asarray(samples, dtype=np.float32)
    if samples.ndim != 1:
        raise ValueError(f"estimate_f0 expects mono samples (N,), got shape {samples.shape}")
    if samples.size == 0:
        raise AudioError("cannot estimate f0 of empty audio")
    count = n_frames(samples.size, sr, config.fps)
    method = resolve_method(config)
    if method == "crepe":
        at_pitch_rate = resample(samples, sr, PITCH_SR)
        return track_from_activations(crepe_activations(at_pitch_rate, count, config),
                                      at_pitch_rate, config)
    f0, conf, gate = _pyin_f0(samples, sr, count, config)
    return _finish_track(f0, conf, gate, config, "pyin")


def _finish_track(f0: np.ndarray, conf: np.ndarray, gate: np.ndarray, config: PitchConfig,
                  label: str) -> PitchTrack:
    """Smooth the confidence, apply the gates and zero f0 where unvoiced."""
    conf = np.where(gate, conf, 0.0)
    if config.confidence_filter > 1:
        conf = median_filter(conf, size=config.confidence_filter, mode="nearest")
    in_range = np.isfinite(f0) & (f0 >= config.fmin * 0.97) & (f0 <= config.fmax * 1.03)
    voiced = gate & in_range & (conf >= config.voicing_threshold)
    f0 = np.where(voiced, f0, 0.0)
    return PitchTrack(f0.astype(np.float32), np.clip(conf, 0, 1).astype(np.float32),
                      voiced.astype(bool), float(config.fps), label)


def frame_rms_db(samples: np.ndarray, centres: np.ndarray, width: int) -> np.ndarray:
    """RMS level (dBFS) of a `width`-sample window around each centre, via a cumulative sum."""
    padded = np.pad(samples.astype(np.float64) ** 2, (width // 2, width - width // 2))
    csum = np.concatenate([[0.0], np.cumsum(padded)])
    energy = (csum[centres + width] - csum[centres]) / width
    return 10.0 * np.log10(np.maximum(energy, 1e-20))


# CREPE ---------------------------------------------------------------------------------------


def _import_torchcrepe() -> types.ModuleType:
    """Import torchcrepe without its file-loading and resampling dependencies.

    torchcrepe imports torchaudio (only for loading files), resampy (only for resampling) and
    librosa (only for its own viterbi decoder and loudness) at import time; we do all of that
    ourselves, and torchaudio would drag in a CUDA build of torch. Missing ones are stubbed for
    the duration of the import only, so the network runs where only torch is installed.
    """
    if "torchcrepe" in sys.modules:
        return sys.modules["torchcrepe"]
    stubs = {}
    for name in ("torchaudio", "resampy", "librosa"):
        try:
            __import__(name)
        except Exception:  # missing, or a torchaudio built for another torch
            stubs[name] = sys.modules[name] = types.ModuleType(name)
    try:
        import torchcrepe
    finally:
        for name, stub in stubs.items():
            if sys.modules.get(name) is stub:
                del sys.modules[name]
    return torchcrepe


def torchcrepe_model(capacity: str = "full", device: str = "cpu"):
    """torchcrepe's own network with the weights shipped in its package (no download)."""
    import torch

    torchcrepe = _import_torchcrepe()
    weights = Path(torchcrepe.__file__).parent / "assets" / f"{capacity}.pth"
    if not weights.is_file():
        raise ImportError(f"torchcrepe ships no weights for model {capacity!r} at {weights}")
    model = torchcrepe.Crepe(capacity)
    model.load_state_dict(torch.load(weights, map_location="cpu", weights_only=True))
    return model.to(device).eval()


@lru_cache(maxsize=4)
def crepe_model(capacity: str = "full", device: str = "cpu"):
    """The CREPE network that tracks f0: torchcrepe's weights in `CrepeNet`'s faster layers."""
    from elgar_phys.audio.crepe_net import CrepeNet

    return CrepeNet(torchcrepe_model(capacity)).to(device)


def _crepe_frames(samples: np.ndarray, centres: np.ndarray) -> np.ndarray:
    """(B, 1024) windows around `centres`, normalised as CREPE was trained (zero mean, unit std)."""
    half = CREPE_WINDOW // 2
    padded = np.pad(samples, (half, half))
    frames = padded[centres[:, None] + np.arange(CREPE_WINDOW)[None, :]].astype(np.float32)
    frames -= frames.mean(axis=1, keepdims=True)
    frames /= np.maximum(frames.std(axis=1, keepdims=True), 1e-10)
    return frames


def crepe_activations(samples: np.ndarray, count: int, config: PitchConfig) -> np.ndarray:
    """(T, 360) CREPE bin activations for frames centred at t / fps (16 kHz samples)."""
    import torch

    model = crepe_model(config.model, config.device)
    centres = np.round(np.arange(count) * PITCH_SR / config.fps).astype(np.int64)
    out = np.empty((count, CREPE_BINS), dtype=np.float32)
    step = config.batch_size or (64 if torch.device(config.device).type == "cpu" else 512)
    with torch.inference_mode():
        for start in range(0, count, step):
            batch = centres[start:start + step]
            x = torch.from_numpy(_crepe_frames(samples, batch)).to(config.device)
            out[start:start + len(batch)] = model(x).cpu().numpy()
    return out


def track_from_activations(acts: np.ndarray, samples: np.ndarray, config: PitchConfig
                           ) -> PitchTrack:
    """The track `estimate_f0` makes from CREPE's (T, 360) activations of `samples` (16 kHz),
    so that one pass of the network serves several decodings."""
    f0, conf, gate = _decode_crepe(np.array(acts, dtype=np.float32), samples, config)
    return _finish_track(f0, conf, gate, config, f"crepe-{config.model}")


def _decode_crepe(acts: np.ndarray, samples: np.ndarray, config: PitchConfig):
    count = len(acts)
    bin_cents = CREPE_CENTS_OFFSET + CREPE_CENTS_PER_BIN * np.arange(CREPE_BINS)
    bin_hz = 10.0 * 2.0 ** (bin_cents / 1200.0)
    if config.decoder == "harmonic":
        from elgar_phys.audio.salience import SalienceConfig, harmonic_salience

        acts = harmonic_salience(acts, bin_hz, SalienceConfig(fold_below_hz=config.fmin))
    acts[:, (bin_hz < config.fmin) | (bin_hz > config.fmax)] = 0.0
    if config.decoder in ("harmonic", "viterbi"):
        path = _viterbi_bins(acts, config.fps)
    else:
        path = acts.argmax(axis=1)
    f0 = 10.0 * 2.0 ** (_local_average_cents(acts, path, bin_cents) / 1200.0)
    conf = acts[np.arange(count), path].astype(np.float64)
    centres = np.round(np.arange(count) * PITCH_SR / config.fps).astype(np.int64)
    gate = frame_rms_db(samples, centres, CREPE_WINDOW) >= config.silence_db
    if config.subharmonic_check:
        from elgar_phys.audio.subharmonic import correct_subharmonics

        f0 = correct_subharmonics(samples, PITCH_SR, centres, f0, gate)
    return f0, conf, gate


def _local_average_cents(acts: np.ndarray, path: np.ndarray, bin_cents: np.ndarray,
                         radius: int = 4) -> np.ndarray:
    """Activation-weighted mean of bin cents within ±radius bins of the chosen bin.

    Gives sub-bin resolution (bins are 20 cents) as in the original CREPE decoder.
    """
    idx = path[:, None] + np.arange(-radius, radius + 1)[None, :]
    inside = (idx >= 0) & (idx < CREPE_BINS)
    idx = np.clip(idx, 0, CREPE_BINS - 1)
    w = np.take_along_axis(acts, idx, axis=1).astype(np.float64) * inside
    total = w.sum(axis=1)
    mean = (w * bin_cents[idx]).sum(axis=1) / np.maximum(total, 1e-12)
    return np.where(total > 0, mean, bin_cents[path])


def _band_width(fps: float) -> int:
    """Half-width in bins of the transition's local band (see `_transition`)."""
    return max(2, math.ceil(12 * 100.0 / fps))


@lru_cache(maxsize=8)
def _transition(fps: float, jump_prob: float = 0.01) -> np.ndarray:
    """Bin transition matrix: mostly local moves, plus a small chance of any jump.

    The local band spans the pitch change CREPE's reference decoder allows per 10 ms, scaled to
    our frame period; the uniform floor lets note changes larger than the band (octave leaps,
    string crossings) through without the path being forced to slide.
    """
    width = _band_width(fps)
    d = np.abs(np.arange(CREPE_BINS)[:, None] - np.arange(CREPE_BINS)[None, :])
    local = np.maximum(width - d, 0).astype(np.float64)
    local /= local.sum(axis=1, keepdims=True)
    return (1.0 - jump_prob) * local + jump_prob / CREPE_BINS


def _viterbi_bins(acts: np.ndarray, fps: float) -> np.ndarray:
    """Most likely bin sequence given per-frame activations (log-domain Viterbi).

    The transition is a band of half-width `w` over a uniform floor, so the best predecessor of
    a bin is either inside its band or, if better, the best bin overall at the floor's cost
    (inside the band the transition is never below the floor). That makes each frame 360 x
    (2w - 1) candidates instead of 360 x 360, with the same path.
    """
    trans = _transition(float(fps))
    width = _band_width(fps)
    span = 2 * width - 1
    log_floor = math.log(trans[0, -1]) if CREPE_BINS > width else -math.inf
    # band[j, m]: log transition from bin j - (width - 1) + m to bin j (-inf off the ends).
    src = np.arange(CREPE_BINS)[:, None] + np.arange(span)[None, :] - (width - 1)
    inside = (src >= 0) & (src < CREPE_BINS)
    band = np.where(inside, np.log(trans[np.clip(src, 0, CREPE_BINS - 1),
                                         np.arange(CREPE_BINS)[:, None]]), -np.inf)
    emission = acts.astype(np.float64) + 1e-6
    log_em = np.log(emission / emission.sum(axis=1, keepdims=True))
    count = len(acts)
    back = np.empty((count, CREPE_BINS), dtype=np.int64)
    padded = np.full(CREPE_BINS + span - 1, -np.inf)
    windows = np.lib.stride_tricks.sliding_window_view(padded, span)  # a view: follows padded
    rows = np.arange(CREPE_BINS)
    score = log_em[0] - math.log(CREPE_BINS)
    for t in range(1, count):
        padded[width - 1:width - 1 + CREPE_BINS] = score
        cand = windows + band
        best = cand.argmax(axis=1)
        value = cand[rows, best]
        prev = best + rows - (width - 1)
        top = int(score.argmax())
        jump = score[top] + log_floor > value
        back[t] = np.where(jump, top, prev)
        score = np.where(jump, score[top] + log_floor, value) + log_em[t]
    path = np.empty(count, dtype=np.int64)
    path[-1] = int(score.argmax())
    for t in range(count - 1, 0, -1):
        path[t - 1] = back[t, path[t]]
    return path


# pYIN ----------------------------------------------------------------------------------------


def _pyin_rate(fps: float, sr_hint: int = PITCH_SR) -> tuple[Fraction, int]:
    """A sample rate that is a power-of-two hop times fps, so pyin frames fall on t / fps."""
    hop = 2 ** round(math.log2(sr_hint / fps))
    return Fraction(fps).limit_denominator(1001) * hop, hop


def _pyin_f0(samples: np.ndarray, sr: int, count: int, config: PitchConfig):
    import librosa

    rate, hop = _pyin_rate(config.fps)
    y = resample(samples, sr, rate)
    frame_length = 2048 if rate > 11025 else 1024
    f0, flag, prob = librosa.pyin(y, fmin=config.fmin, fmax=config.fmax, sr=float(rate),
                                  frame_length=frame_length, hop_length=hop, center=True)
    f0, flag, prob = (_fit_length(a, count) for a in (f0, flag, prob))
    centres = np.arange(count) * hop
    gate = flag.astype(bool) & (frame_rms_db(y, centres, frame_length) >= config.silence_db)
    return np.nan_to_num(f0, nan=0.0), np.nan_to_num(prob, nan=0.0), gate


def _fit_length(a: np.ndarray, count: int) -> np.ndarray:
    if len(a) >= count:
        return a[:count]
    return np.concatenate([a, np.zeros(count - len(a), dtype=a.dtype)])


# ---------------------------------------------------------------------------------------------
# Cache


def cache_root() -> Path:
    """`$ELGAR_PHYS_CACHE` if set, else ~/.cache/elgar-phys."""
    env = os.environ.get("ELGAR_PHYS_CACHE")
    return Path(env).expanduser() if env else Path.home() / ".cache" / "elgar-phys"


def _cache_key(audio_hash: str, config: PitchConfig, method: str,
               max_seconds: float | None = None) -> str:
    """Hash of everything that changes the track (batch size and device do not)."""
    fields = asdict(config)
    fields.pop("batch_size")
    fields.pop("device")
    fields["method"] = method
    if method == "pyin":
        fields.pop("model")
        fields.pop("decoder")
    span = None if max_seconds is None else round(float(max_seconds), 6)
    blob = json.dumps({"v": CACHE_VERSION, "audio": audio_hash, "config": fields,
                       "max_seconds": span}, sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()


def pitch_track(path: str | os.PathLike, config: PitchConfig | None = None,
                cache_dir: str | os.PathLike | None = None, use_cache: bool = True,
                max_seconds: float | None = None) -> PitchTrack:
    """f0 track of the first `max_seconds` of an audio file (all if None).

    Computed once per (file contents, config, max_seconds) and cached as npz. Only that span is
    decoded, so checking a short motion against a long recording stays cheap.
    """
    config = config or PitchConfig()
    check_max_seconds(max_seconds)
    audio_hash = audio_sha256(path)
    method = resolve_method(config)
    folder = Path(cache_dir) if cache_dir is not None else cache_root() / "f0"
    file = folder / f"{_cache_key(audio_hash, config, method, max_seconds)[:32]}.npz"
    if use_cache:
        cached = _read_cached(file, audio_hash)
        if cached is not None:
            return cached
    samples, sr = load_audio(path, PITCH_SR, max_seconds)
    track = estimate_f0(samples, sr, config)
    track.audio_sha256 = audio_hash
    if use_cache:
        _write_cached(file, track, audio_hash)
    return track


def _read_cached(file: Path, audio_hash: str) -> PitchTrack | None:
    """The cached track, or None if absent, unreadable or for other audio."""
    from elgar_phys.core.inputs import NUMERIC, TEXT, ArraySpec, InputError, read_npz

    if not file.exists():
        return None
    frames = ArraySpec(("T",), NUMERIC + "b")
    specs = {"f0_hz": frames, "confidence": frames, "voiced": frames,
             "fps": ArraySpec(scalar=True), "method": ArraySpec(kinds=TEXT, scalar=True),
             "audio_sha256": ArraySpec(kinds=TEXT, scalar=True)}
    try:  # a damaged cache (a killed run, a full disk) is a miss, never an error
        data = read_npz(file, specs, "f0 cache")
        if set(data) != set(specs) or str(data["audio_sha256"]) != audio_hash:
            return None
        fps = float(data["fps"])
        if not (np.isfinite(fps) and fps > 0 and np.all(np.isfinite(data["f0_hz"]))):
            return None
        return PitchTrack(data["f0_hz"], data["confidence"], data["voiced"].astype(bool), fps,
                          str(data["method"]), audio_hash)
    except (InputError, OSError, KeyError, ValueError, TypeError):
        return None


def _write_cached(file: Path, track: PitchTrack, audio_hash: str) -> None:
    """Atomic write (temp file + rename) so a killed run never leaves a half-written cache."""
    from elgar_phys.core.atomic import atomic_open

    file.parent.mkdir(parents=True, exist_ok=True)
    with atomic_open(file, "wb") as f:
        np.savez(f, f0_hz=track.f0_hz, confidence=track.confidence, voiced=track.voiced,
                 fps=np.float64(track.fps), method=np.str_(track.method),
                 audio_sha256=np.str_(audio_hash))
