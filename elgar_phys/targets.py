"""Audio-derived playing targets: f0 per motion frame and where each string would be stopped."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from elgar_phys.cello import CelloGeometry, default_cello


@dataclass
class PlayingTargets:
    f0_hz: np.ndarray  # (T,) 0 where unvoiced
    voiced: np.ndarray  # (T,) bool
    candidates: np.ndarray  # (T, 4, 3) stop point on each string, NaN where impossible
    fractions: np.ndarray  # (T, 4) vibrating fraction, NaN where impossible
    mask: np.ndarray  # (T, 4) bool
    source: str  # "audio:<method>" or "motion f0"
    audio_sha256: str | None = None

    @property
    def num_frames(self) -> int:
        return len(self.f0_hz)


def _resample_to(values: np.ndarray, src_fps: float, dst_fps: float, n: int) -> np.ndarray:
    """Nearest-frame resampling of a per-frame series onto `n` frames at `dst_fps`."""
    idx = np.clip(np.round(np.arange(n) * src_fps / dst_fps).astype(int), 0, len(values) - 1)
    out = values[idx]
    if n * src_fps / dst_fps > len(values) + 1:  # past the end of the audio: silence
        out = out.copy()
        out[np.arange(n) * src_fps / dst_fps >= len(values)] = 0
    return out


def targets_from_f0(f0_hz: np.ndarray, voiced: np.ndarray | None = None,
                    geom: CelloGeometry | None = None, source: str = "motion f0",
                    audio_sha256: str | None = None) -> PlayingTargets:
    geom = geom or default_cello()
    f0 = np.nan_to_num(np.asarray(f0_hz, dtype=np.float64), nan=0.0)
    v = (f0 > 0) if voiced is None else (np.asarray(voiced, dtype=bool) & (f0 > 0))
    points, fractions, mask = geom.contact_candidates(f0, v)
    return PlayingTargets(np.where(v, f0, 0.0), v, points, fractions, mask, source, audio_sha256)


def targets_from_audio(path: str | Path, num_frames: int, fps: float,
                       geom: CelloGeometry | None = None, pitch_config=None) -> PlayingTargets:
    """f0 of the recording (cached by audio hash), aligned to the motion's frames."""
    from elgar_phys.audio import PitchConfig, audio_sha256, pitch_track

    config = pitch_config or PitchConfig()
    track = pitch_track(path, config)
    f0 = _resample_to(np.asarray(track.f0_hz, dtype=np.float64), track.fps, fps, num_frames)
    voiced = _resample_to(np.asarray(track.voiced), track.fps, fps, num_frames)
    return targets_from_f0(f0, voiced, geom, source=f"audio:{track.method}",
                           audio_sha256=audio_sha256(path))
