"""Audio features for the model, one row per motion frame (frame t centred at t / fps seconds).

Per frame: log-mel spectrum, chroma, onset strength (spectral flux of the log-mel), f0 and
voicing (CREPE through `elgar_phys.audio.f0`, the shipped weights), for each of the four
strings whether it can sound that f0 and the stop fraction it would be stopped at (from
`elgar_phys.geometry.cello`) and, from version 2, the waveform's polarity (`polarity_columns`): the
Helmholtz corner travels the other way when the bow turns, so the waveform flips sign at each
bow change, which no power spectrum can see. Everything is numpy + torch (+ torchcrepe): no
librosa, so it runs on a machine without it. Long recordings are processed in blocks of
frames, so memory follows the block, not the recording (the samples themselves aside).

Precomputed features (ELGAR's 4800-d Jukebox arrays, say) come in through `load_feature_array`,
described by a FeatureSpec of kind "precomputed".
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, replace
from fractions import Fraction
from functools import lru_cache

import numpy as np

from elgar_phys.core.config import ConfigDict

FEATURE_VERSION = 2  # what new datasets and checkpoints get
SUPPORTED_FEATURE_VERSIONS = (1, 2)  # 1: no polarity columns (the model shipped before)
N_CHROMA = 12
N_PITCH = 3  # log2 f0 above C2 (0 where unvoiced), confidence, voiced flag
N_CONTACT = 8  # per string: playable flag, stop fraction (0 where unplayable)
N_POLARITY = 2  # skewness of the waveform's first and second differences (version 2)
PITCH_REF_HZ = 65.406  # C2, the cello's lowest open string
POLARITY_FLOOR = 1e-3  # RMS (full scale 1) below which a frame's polarity fades to 0


class FeatureError(ValueError):
    """Audio or a feature array that cannot be used; the message is meant for the user."""


@dataclass(frozen=True)
class FeatureSpec(ConfigDict):
    """How features are made; stored in checkpoints and dataset manifests (to_dict). A spec read
    back (from_dict) refuses keys it does not know, and __post_init__ versions this code does
    not compute."""

    version: int = FEATURE_VERSION
    kind: str = "audio"  # "audio": computed here; "precomputed": loaded (T, D) arrays
    sample_rate: int = 16000
    fps: float = 30.0
    n_fft: int = 1024  # mel analysis window (64 ms at 16 kHz)
    n_mels: int = 80
    mel_fmin: float = 30.0
    mel_fmax: float = 8000.0
    # Chroma needs finer bins than the mel window gives at the cello's low notes (C2 to C#2 is
    # 3.9 Hz): 4096 samples at 16 kHz resolve 3.9 Hz.
    chroma_n_fft: int = 4096
    chroma_fmin: float = 55.0
    chroma_fmax: float = 4000.0
    pitch_model: str = "tiny"  # torchcrepe capacity: "tiny" (fast) or "full"
    pitch_decoder: str = "viterbi"
    block_frames: int = 1800  # frames per processing block (60 s at 30 fps)
    precomputed_dim: int = 0  # width of precomputed arrays (kind "precomputed")

    def __post_init__(self) -> None:
        if int(self.version) not in SUPPORTED_FEATURE_VERSIONS:
            raise FeatureError(f"feature spec version {self.version} is not one this tool "
                               f"computes {SUPPORTED_FEATURE_VERSIONS}")
        if self.kind not in ("audio", "precomputed"):
            raise ValueError(f"FeatureSpec.kind must be audio or precomputed, not {self.kind!r}")
        if self.kind == "precomputed" and self.precomputed_dim < 1:
            raise ValueError("a precomputed FeatureSpec needs precomputed_dim >= 1")
        if self.fps <= 0 or self.sample_rate <= 0 or self.block_frames < 1:
            raise ValueError("FeatureSpec needs positive fps, sample_rate and block_frames")

    @property
    def dim(self) -> int:
        if self.kind == "precomputed":
            return self.precomputed_dim
        return sum(self._widths().values())

    def _widths(self) -> dict[str, int]:
        widths = {"mel": self.n_mels, "chroma": N_CHROMA, "onset": 1, "pitch": N_PITCH,
                  "contact": N_CONTACT}
        if self.version >= 2:
            widths["polarity"] = N_POLARITY
        return widths

    def slices(self) -> dict[str, slice]:
        """Where each group of columns sits (kind "audio")."""
        out, start = {}, 0
        for name, width in self._widths().items():
            out[name] = slice(start, start + width)
            start += width
        return out

    def leads(self, newer: FeatureSpec) -> bool:
        """Whether these are `newer`'s features at an earlier version, every column group at
        the same place (later versions only append groups): newer arrays then hold these
        as their first `self.dim` columns."""
        if self.kind != "audio" or self.version >= newer.version:
            return False
        if replace(self, version=newer.version) != newer:
            return False
        slices = newer.slices()
        return all(slices.get(name) == cols for name, cols in self.slices().items())


# ---------------------------------------------------------------------------------------------
# Spectral analysis


def hz_to_mel(f: np.ndarray) -> np.ndarray:
    """HTK mel scale."""
    return 2595.0 * np.log10(1.0 + np.asarray(f, dtype=np.float64) / 700.0)


def mel_to_hz(m: np.ndarray) -> np.ndarray:
    return 700.0 * (10.0 ** (np.asarray(m, dtype=np.float64) / 2595.0) - 1.0)


@lru_cache(maxsize=8)
def mel_filterbank(sr: int, n_fft: int, n_mels: int, fmin: float, fmax: float) -> np.ndarray:
    """(n_mels, n_fft // 2 + 1) triangular filters evenly spaced in mel, each of unit area in
    Hz (so a band's output does not grow with its width)."""
    if not 0 <= fmin < fmax <= sr / 2:
        raise ValueError(f"mel range needs 0 <= fmin < fmax <= sr/2, got {fmin}, {fmax}")
    edges = mel_to_hz(np.linspace(hz_to_mel(fmin), hz_to_mel(fmax), n_mels + 2))
    bins = np.arange(n_fft // 2 + 1) * sr / n_fft
    lo, centre, hi = edges[:-2, None], edges[1:-1, None], edges[2:, None]
    rise = (bins[None] - lo) / (centre - lo)
    fall = (hi - bins[None]) / (hi - centre)
    fb = np.maximum(0.0, np.minimum(rise, fall))
    fb *= 2.0 / (hi - lo)  # unit area of each triangle
    fb.flags.writeable = False
    return fb


@lru_cache(maxsize=8)
def chroma_filterbank(sr: int, n_fft: int, fmin: float, fmax: float) -> np.ndarray:
    """(12, n_fft // 2 + 1) weights of each FFT bin in each pitch class (C = 0), a Gaussian of
    0.5 semitone in the circular distance to the class, for bins between fmin and fmax."""
    freqs = np.arange(n_fft // 2 + 1) * sr / n_fft
    inside = (freqs >= fmin) & (freqs <= fmax)
    with np.errstate(divide="ignore"):
        semis = 12.0 * np.log2(np.where(inside, freqs, 1.0) / PITCH_REF_HZ)  # 0 at C
    d = (semis[None] - np.arange(N_CHROMA)[:, None] + 6.0) % 12.0 - 6.0
    fb = np.exp(-0.5 * (d / 0.5) ** 2) * inside[None]
    fb.flags.writeable = False
    return fb


@lru_cache(maxsize=8)
def _hann(n: int) -> np.ndarray:
    return (0.5 - 0.5 * np.cos(2 * np.pi * np.arange(n) / n)).astype(np.float32)


def frames_at(samples: np.ndarray, centres: np.ndarray, width: int) -> np.ndarray:
    """(len(centres), width) float32 windows of `samples` centred at the given sample indices,
    zero outside the signal. Only the span the windows cover is copied (zero-padded), and each
    window is one contiguous row of it."""
    first = np.asarray(centres, dtype=np.int64) - width // 2
    if first.size == 0:
        return np.zeros((0, width), np.float32)
    lo, hi = int(first.min()), int(first.max()) + width
    span = np.zeros(hi - lo, np.float32)
    a, b = max(lo, 0), min(hi, samples.size)
    if b > a:
        span[a - lo:b - lo] = samples[a:b]
    return np.lib.stride_tricks.sliding_window_view(span, width)[first - lo]


def power_spectrum(samples: np.ndarray, centres: np.ndarray, n_fft: int, device: str = "cpu"):
    """(F, n_fft // 2 + 1) float32 tensor on `device`: |STFT|^2 of Hann windows at the
    centres, normalised by the window's sum so a full-scale sine peaks near 0.25 whatever n_fft.
    torch's FFT: threaded on the CPU, and on the GPU where generation runs there."""
    import torch

    w = torch.from_numpy(_hann(n_fft)).to(device)
    frames = torch.from_numpy(frames_at(samples, centres, n_fft)).to(device)
    spec = torch.fft.rfft(frames * w, dim=-1)
    return (spec.real.square() + spec.imag.square()) / float(w.sum()) ** 2


def _filtered(samples: np.ndarray, centres: np.ndarray, n_fft: int, bank: np.ndarray,
              device: str) -> np.ndarray:
    """(F, bands) power through a filterbank (bands, n_fft // 2 + 1)."""
    import torch

    power = power_spectrum(samples, centres, n_fft, device)
    return (power @ torch.from_numpy(bank.T.astype(np.float32)).to(device)).cpu().numpy()


def frame_centres(start: int, stop: int, sr: int, fps: float) -> np.ndarray:
    """Sample index of the centre of frames start..stop-1 (frame t at t / fps seconds)."""
    return np.round(np.arange(start, stop) * (sr / fps)).astype(np.int64)


def _log_mel(samples: np.ndarray, centres: np.ndarray, spec: FeatureSpec,
             device: str = "cpu") -> np.ndarray:
    fb = mel_filterbank(spec.sample_rate, spec.n_fft, spec.n_mels, spec.mel_fmin, spec.mel_fmax)
    mel = _filtered(samples, centres, spec.n_fft, fb, device)
    return np.log(mel + 1e-8).astype(np.float32)


def _chroma(samples: np.ndarray, centres: np.ndarray, spec: FeatureSpec,
            device: str = "cpu") -> np.ndarray:
    """Chroma energy normalised to the frame's strongest class; near-silent frames fade to 0."""
    fb = chroma_filterbank(spec.sample_rate, spec.chroma_n_fft, spec.chroma_fmin,
                           spec.chroma_fmax)
    c = _filtered(samples, centres, spec.chroma_n_fft, fb, device)
    peak = c.max(axis=1, keepdims=True)
    return (c / np.maximum(peak, 1e-7)).astype(np.float32)


def polarity_columns(samples: np.ndarray, centres: np.ndarray, width: int) -> np.ndarray:
    """(F, 2) skewness of the first and second differences of the waveform in Hann windows.

    Skewness is odd in the signal: negating the waveform (the bow turning) negates it, while
    every power spectrum stays the same. The differences weight the upper harmonics, where a
    sawtooth's corner shows. Frames quieter than POLARITY_FLOOR fade to 0; tanh(skew / 2)
    bounds the transients.
    """
    x = frames_at(samples, centres, width + 2)
    w = _hann(width)
    w /= w.sum()
    level2 = np.square(x[:, 2:]) @ w
    gate = level2 / (level2 + POLARITY_FLOOR ** 2)
    out = np.empty((len(centres), N_POLARITY), np.float32)
    diff = x
    for k in range(N_POLARITY):
        diff = np.diff(diff, axis=1)
        y = diff[:, -width:]
        y = y - (y @ w)[:, None]
        y2 = np.square(y)
        m2 = (y2 @ w).astype(np.float64)
        skew = ((y2 * y) @ w) / np.maximum(m2, 1e-30) ** 1.5
        out[:, k] = np.tanh(0.5 * skew) * gate
    return out


# ---------------------------------------------------------------------------------------------
# Pitch and contact candidates


def _pitch_config(spec: FeatureSpec, device: str):
    from elgar_phys.audio.f0 import PitchConfig

    return PitchConfig(fps=spec.fps, method="crepe", model=spec.pitch_model,
                       decoder=spec.pitch_decoder, device=device)


def _exact_frame_step(sr: int, fps: float) -> int:
    """Smallest frame count whose duration is a whole number of samples (3 at 16 kHz, 30 fps)."""
    return (Fraction(sr) / Fraction(fps).limit_denominator(1001)).denominator


def _pitch_block(samples: np.ndarray, start: int, stop: int, spec: FeatureSpec, config,
                 margin: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(f0, confidence, voiced) of frames start..stop-1, tracked over the block plus `margin`
    frames of context each side, so the smoothing and Viterbi path at the block's edges see the
    recording, as they would in one pass over all of it."""
    from elgar_phys.audio.f0 import estimate_f0

    sr, fps = spec.sample_rate, spec.fps
    step = _exact_frame_step(sr, fps)
    first = max(0, start - margin) // step * step  # starts on a whole sample
    last = stop + margin
    s0 = round(first * sr / fps)
    s1 = min(samples.size, math.ceil(last * sr / fps))
    f0 = np.zeros(stop - start, np.float32)
    conf = np.zeros(stop - start, np.float32)
    voiced = np.zeros(stop - start, bool)
    if s1 - s0 < 2:
        return f0, conf, voiced
    track = estimate_f0(samples[s0:s1], sr, config)
    lo, hi = start - first, min(stop - first, len(track))
    n = max(0, hi - lo)
    f0[:n], conf[:n], voiced[:n] = track.f0_hz[lo:hi], track.confidence[lo:hi], \
        track.voiced[lo:hi]
    return f0, conf, voiced


def pitch_columns(f0: np.ndarray, confidence: np.ndarray, voiced: np.ndarray) -> np.ndarray:
    """(T, 3): log2(f0 / C2) where voiced (0 elsewhere), confidence, voiced flag."""
    with np.errstate(divide="ignore", invalid="ignore"):
        octaves = np.where(voiced & (f0 > 0), np.log2(np.maximum(f0, 1e-6) / PITCH_REF_HZ), 0.0)
    return np.stack([octaves, confidence, voiced.astype(np.float64)], -1).astype(np.float32)


def contact_columns(f0: np.ndarray, voiced: np.ndarray, geom=None) -> np.ndarray:
    """(T, 8): for strings C G D A, [playable flag, stop fraction (0 where unplayable)]."""
    from elgar_phys.geometry.cello import default_cello

    geom = geom or default_cello()
    _, fractions, mask = geom.contact_candidates(f0, voiced)
    frac = np.where(mask, np.nan_to_num(fractions, nan=0.0), 0.0)
    return np.stack([mask.astype(np.float64), frac], -1).reshape(len(f0), -1).astype(np.float32)


# ---------------------------------------------------------------------------------------------
# Entry points


def num_feature_frames(n_samples: int, sr: float, fps: float) -> int:
    """Frames covering the recording: ceil(duration * fps), at least 1."""
    return max(1, math.ceil(n_samples * fps / sr - 1e-9))


def compute_features(samples: np.ndarray, sr: int, spec: FeatureSpec = FeatureSpec(),
                     num_frames: int | None = None, device: str = "cpu",
                     progress=None) -> np.ndarray:
    """(T, spec.dim) float32 features of mono `samples` at `sr`; T = num_frames or from the
    length. Frames past the end of the audio see silence. `progress(done, total)` is called
    after each block."""
    from elgar_phys.audio.decode import resample

    if spec.kind != "audio":
        raise FeatureError("this feature spec describes precomputed features; load them with "
                           "load_feature_array")
    samples = np.asarray(samples, dtype=np.float32)
    if samples.ndim != 1 or samples.size == 0:
        raise FeatureError(f"features need non-empty mono samples (N,), got {samples.shape}")
    if not np.all(np.isfinite(samples)):
        raise FeatureError("audio holds NaN or Inf samples")
    samples = resample(samples, sr, spec.sample_rate)
    sr = spec.sample_rate
    total = num_frames if num_frames is not None else num_feature_frames(samples.size, sr,
                                                                         spec.fps)
    if total < 1:
        raise FeatureError(f"num_frames must be >= 1, not {total}")
    config = _pitch_config(spec, device)
    margin = int(math.ceil(spec.fps))  # 1 s of context around each block for the pitch track
    out = np.empty((total, spec.dim), np.float32)
    cols = spec.slices()
    for start in range(0, total, spec.block_frames):
        stop = min(total, start + spec.block_frames)
        # One frame before the block so the first onset of a block has its predecessor.
        centres = frame_centres(max(start - 1, 0), stop, sr, spec.fps)
        log_mel = _log_mel(samples, centres, spec, device)
        flux = np.maximum(np.diff(log_mel, axis=0), 0.0).mean(axis=1)
        onset = flux if start > 0 else np.concatenate([[0.0], flux])
        own = centres[-(stop - start):]  # the block's frames, without the one before it
        out[start:stop, cols["mel"]] = log_mel[-(stop - start):]
        out[start:stop, cols["chroma"]] = _chroma(samples, own, spec, device)
        out[start:stop, cols["onset"]] = onset[:, None]
        f0, conf, voiced = _pitch_block(samples, start, stop, spec, config, margin)
        out[start:stop, cols["pitch"]] = pitch_columns(f0, conf, voiced)
        out[start:stop, cols["contact"]] = contact_columns(f0, voiced)
        if "polarity" in cols:
            out[start:stop, cols["polarity"]] = polarity_columns(samples, own, spec.n_fft)
        if progress is not None:
            progress(stop, total)
    return out


def polarity_features(samples: np.ndarray, sr: int, spec: FeatureSpec, num_frames: int
                      ) -> np.ndarray:
    """(num_frames, N_POLARITY) the polarity columns alone (`polarity_columns`) of mono
    `samples` at `sr`, as `compute_features` makes them."""
    from elgar_phys.audio.decode import resample

    samples = resample(np.asarray(samples, dtype=np.float32), sr, spec.sample_rate)
    centres = frame_centres(0, num_frames, spec.sample_rate, spec.fps)
    return polarity_columns(samples, centres, spec.n_fft)


def features_from_file(path: str | os.PathLike, spec: FeatureSpec = FeatureSpec(),
                       num_frames: int | None = None, device: str = "cpu",
                       progress=None) -> np.ndarray:
    """Features of an audio file (any format `elgar_phys.audio.decode.load_audio` decodes); with
    `num_frames`, only that span (plus a second of context) is decoded."""
    from elgar_phys.audio.decode import load_audio

    max_s = None if num_frames is None else num_frames / spec.fps + 1.0
    samples, sr = load_audio(path, spec.sample_rate, max_seconds=max_s)
    if num_frames is None:
        num_frames = num_feature_frames(samples.size, sr, spec.fps)
    return compute_features(samples, sr, spec, num_frames, device, progress)


def load_feature_array(path: str | os.PathLike, rate: float | None = None, fps: float = 30.0,
                       num_frames: int | None = None, dim: int | None = None) -> np.ndarray:
    """(T, D) float32 features from a `.npy` file (never unpickled), e.g. Jukebox embeddings.

    `rate` is the array's frame rate; given and different from `fps`, rows are linearly
    interpolated to frame times t / fps. `num_frames` cuts or pads (with the last row) to that
    many rows; `dim` checks the width.
    """
    from elgar_phys.core.inputs import LIMITS, NUMERIC, ArraySpec, InputError, read_npy

    try:  # the header (shape, dtype) is checked before the data is read
        arr = read_npy(path, ArraySpec(None, NUMERIC, max_elements=LIMITS.max_frames * 1024),
                       "features array")
    except InputError as err:
        raise FeatureError(str(err)) from None
    if arr.ndim == 3 and arr.shape[0] == 1:
        arr = arr[0]
    if arr.ndim != 2 or arr.shape[0] == 0:
        raise FeatureError(f"{path}: features must be (T, D), got shape {arr.shape}")
    if not np.issubdtype(arr.dtype, np.number):
        raise FeatureError(f"{path}: features must be numeric, got dtype {arr.dtype}")
    if not np.all(np.isfinite(arr)):
        raise FeatureError(f"{path}: features hold NaN or Inf")
    if dim is not None and arr.shape[1] != dim:
        raise FeatureError(f"{path}: features are {arr.shape[1]}-d, the model wants {dim}")
    arr = arr.astype(np.float32, copy=False)
    if rate is not None:
        if not rate > 0:
            raise FeatureError(f"feature rate must be positive, not {rate}")
        if abs(rate - fps) > 1e-9:
            arr = resample_rows(arr, rate, fps)
    if num_frames is not None:
        arr = fit_rows(arr, num_frames)
    return arr


def resample_rows(arr: np.ndarray, rate: float, fps: float) -> np.ndarray:
    """Linear interpolation of (N, D) rows at `rate` onto frames t / fps covering the same span;
    frames past the last row repeat it."""
    count = max(1, math.ceil(len(arr) * fps / rate - 1e-9))
    pos = np.arange(count) * (rate / fps)
    i0 = np.minimum(np.floor(pos).astype(np.int64), len(arr) - 1)
    i1 = np.minimum(i0 + 1, len(arr) - 1)
    w = (pos - i0).clip(0.0, 1.0)[:, None].astype(np.float32)
    return (arr[i0] * (1 - w) + arr[i1] * w).astype(np.float32)


def fit_rows(arr: np.ndarray, count: int) -> np.ndarray:
    """Cut to `count` rows, or pad with the last row."""
    if len(arr) >= count:
        return arr[:count]
    return np.concatenate([arr, np.repeat(arr[-1:], count - len(arr), 0)])
