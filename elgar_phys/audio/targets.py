"""Audio-derived playing targets: f0 per motion frame and where each string would be stopped."""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from elgar_phys.geometry.cello import CelloGeometry, default_cello

# Decoded past the motion's end so the analysis windows of its last frames (and the Viterbi path
# through them) see the recording rather than the zero padding at a cut.
AUDIO_MARGIN_S = 1.0
# A recording with fewer voiced frames than this holds no playable pitch (silence, noise,
# clicks): generate writes the performer at rest, the check leaves the pitch unmeasured.
MIN_VOICED_SHARE = 0.02


@dataclass
class PlayingTargets:
    f0_hz: np.ndarray  # (T,) 0 where unvoiced
    voiced: np.ndarray  # (T,) bool
    candidates: np.ndarray  # (T, 4, 3) stop point on each string, NaN where impossible
    fractions: np.ndarray  # (T, 4) vibrating fraction, NaN where impossible
    mask: np.ndarray  # (T, 4) bool
    source: str  # "audio:<method>" or "motion f0"
    audio_sha256: str | None = None
    audio_duration_s: float | None = None  # the recording's own length (None without audio)
    # (T,) bool: frames the tracker calls voiced but with low confidence; they are left out of
    # `voiced` (and so of every pitch figure) rather than guessed. None: not asked.
    unsure: np.ndarray | None = None

    @property
    def num_frames(self) -> int:
        return len(self.f0_hz)

    def candidates_on(self, t: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(candidates (t, 4, 3), mask (t, 4), fractions (t, 4)) on exactly `t` frames of a
        motion: frames past the targets have no candidate."""
        n = min(t, self.num_frames)
        cand = np.full((t, 4, 3), np.nan)
        cand[:n] = self.candidates[:n]
        mask = np.zeros((t, 4), dtype=bool)
        mask[:n] = self.mask[:n]
        frac = np.full((t, 4), np.nan)
        frac[:n] = self.fractions[:n]
        return cand, mask, frac


def _align_track(track, fps: float, n: int, audio_s: float
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(f0, voiced, confidence) of a pitch track on `n` frames at `fps`, by nearest frame.

    Frames past the recording's end (or past what was tracked) are unvoiced, so a short
    recording leaves the rest of the motion without pitch targets instead of repeating the
    last note.
    """
    times = np.arange(n) / fps
    idx = np.round(times * track.fps).astype(np.int64)
    inside = (idx < len(track)) & (times < audio_s)
    idx = np.minimum(idx, len(track) - 1)
    f0 = np.asarray(track.f0_hz, dtype=np.float64)[idx]
    voiced = np.asarray(track.voiced, dtype=bool)[idx]
    confidence = np.asarray(track.confidence, dtype=np.float64)[idx]
    return np.where(inside, f0, 0.0), voiced & inside, np.where(inside, confidence, 0.0)


def targets_from_f0(f0_hz: np.ndarray, voiced: np.ndarray | None = None,
                    geom: CelloGeometry | None = None, source: str = "motion f0",
                    audio_sha256: str | None = None) -> PlayingTargets:
    geom = geom or default_cello()
    f0 = np.nan_to_num(np.asarray(f0_hz, dtype=np.float64), nan=0.0)
    v = (f0 > 0) if voiced is None else (np.asarray(voiced, dtype=bool) & (f0 > 0))
    points, fractions, mask = geom.contact_candidates(f0, v)
    return PlayingTargets(np.where(v, f0, 0.0), v, points, fractions, mask, source, audio_sha256)


# Voiced frames below this tracker confidence are unsure: marked, and left out of the pitch
# targets (so of every pitch figure) rather than guessed; chosen on the training fonts' études
# (experiments/pitch_certainty.py).
UNSURE_BELOW = 0.7


def targets_from_audio(path: str | Path, num_frames: int, fps: float,
                       geom: CelloGeometry | None = None, pitch_config=None,
                       unsure_below: float | None = UNSURE_BELOW) -> PlayingTargets:
    """f0 of the recording (cached by audio hash) on exactly the motion's `num_frames` frames.

    Only the motion's duration (plus a margin) is decoded, so a long recording costs memory and
    time for the overlap only. `audio_duration_s` on the result lets the caller warn when the
    recording and the motion differ in length. Voiced frames whose CREPE confidence is below
    `unsure_below` are `unsure` and left unvoiced (None, or another tracker: every voiced
    frame counts).
    """
    from elgar_phys.audio.decode import audio_duration_s
    from elgar_phys.audio.f0 import PitchConfig, pitch_track

    if num_frames < 1 or not fps > 0:
        raise ValueError(f"targets need num_frames >= 1 and fps > 0, not {num_frames}, {fps}")
    config = pitch_config or PitchConfig()
    audio_s = audio_duration_s(path)
    track = pitch_track(path, config, max_seconds=num_frames / fps + AUDIO_MARGIN_S)
    f0, voiced, confidence = _align_track(track, fps, num_frames, audio_s)
    unsure = None
    if unsure_below is not None and track.method.startswith("crepe"):  # CREPE's confidence
        unsure = voiced & (confidence < unsure_below)
        voiced = voiced & ~unsure
    targets = targets_from_f0(f0, voiced, geom, source=f"audio:{track.method}",
                              audio_sha256=track.audio_sha256)
    targets.audio_duration_s = audio_s
    targets.unsure = unsure
    return targets


def overlap_warning(audio: str | Path, motion: str | Path, targets: PlayingTargets | None,
                    fps: float) -> str | None:
    """The line to print when recording and motion differ by more than one frame, else None."""
    audio_s = None if targets is None else targets.audio_duration_s
    if audio_s is None:
        return None
    motion_s = targets.num_frames / fps
    if abs(audio_s - motion_s) <= 1.0 / fps:
        return None
    return (f"warning: {audio} lasts {audio_s:.1f} s, {motion} {motion_s:.1f} s: "
            f"audio metrics use the {min(audio_s, motion_s):.1f} s overlap")


def targets_for_motion(motion, geom: CelloGeometry | None = None) -> PlayingTargets | None:
    """Targets a motion carries itself: its `f0`, else the pitch its `contact_string` and
    `contact_fraction` say it plays (synthetic performances); None if it carries neither."""
    geom = geom or default_cello()
    if motion.f0 is not None:
        return targets_from_f0(motion.f0, geom=geom)
    if motion.contact_string is not None and motion.contact_fraction is not None:
        s = np.asarray(motion.contact_string)
        frac = np.clip(np.asarray(motion.contact_fraction, dtype=np.float64), 1e-3, 1.0)
        f0 = np.where(s >= 0, geom.open_pitch_hz[np.maximum(s, 0)] / frac, 0.0)
        return targets_from_f0(f0, geom=geom, source="motion contacts")
    return None


def targets_window(targets: PlayingTargets, start: int, length: int) -> PlayingTargets:
    """The targets of clip frames start .. start + length − 1; frames past the clip are
    unvoiced and have no candidate."""
    cut = replace(targets, f0_hz=targets.f0_hz[start:], voiced=targets.voiced[start:],
                  candidates=targets.candidates[start:], fractions=targets.fractions[start:],
                  mask=targets.mask[start:])
    cand, mask, frac = cut.candidates_on(length)
    n = min(length, cut.num_frames)
    f0, voiced = np.zeros(length), np.zeros(length, dtype=bool)
    f0[:n], voiced[:n] = cut.f0_hz[:n], cut.voiced[:n]
    return replace(cut, f0_hz=f0, voiced=voiced, candidates=cand, fractions=frac, mask=mask)
