"""The one check path: a motion measured against its recording the same way whoever asks.

`elgar-phys check motion.npz --audio a.wav` and `elgar-phys generate a.wav` both come here, so
for one motion and one recording they print the same figures: the recording's f0 from the
check's own tracker (cached by the audio's hash), the MuJoCo cross-check and every pair class.
Without a recording the targets come from the motion's own f0.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from elgar_phys.audio.targets import MIN_VOICED_SHARE, UNSURE_BELOW
from elgar_phys.check.measure import CheckConfig, CheckReport, Thresholds, check_motion
from elgar_phys.motion.file import Motion


@dataclass(frozen=True)
class VerdictConfig:
    with_mujoco: bool = True
    pitch_model: str = "full"  # the check's tracker: torchcrepe "full" or "tiny"
    # See elgar_phys.audio.targets; None: all frames count.
    unsure_below: float | None = UNSURE_BELOW
    device: str = "cpu"  # the check's warp queries (CheckConfig.device)


def check_targets(audio: str | Path, num_frames: int, fps: float,
                  config: VerdictConfig = VerdictConfig()):
    """The playing targets the check measures a motion of `num_frames` against: the check's
    own tracker on the recording (cached by the audio's hash), unsure frames left out."""
    from elgar_phys.audio.f0 import PitchConfig
    from elgar_phys.audio.targets import targets_from_audio

    return targets_from_audio(audio, num_frames, fps,
                              pitch_config=PitchConfig(model=config.pitch_model),
                              unsure_below=config.unsure_below)


def check_against(motion: Motion, audio: str | Path | None = None,
                  reference: Motion | None = None, thresholds: Thresholds | None = None,
                  config: VerdictConfig = VerdictConfig(), name: str = "motion",
                  motion_path: str | Path | None = None,
                  warn: Callable[[str], None] | None = None) -> CheckReport:
    """The check of `motion` against `audio` (or its own f0 without one); warnings (a length
    mismatch, a recording without playable pitch) go to `warn`."""
    from elgar_phys.audio.targets import overlap_warning, targets_for_motion

    warn = warn or (lambda message: None)
    if audio is not None:
        targets = check_targets(audio, motion.num_frames, motion.fps, config)
        mismatch = overlap_warning(audio, motion_path or name, targets, motion.fps)
        if mismatch:
            warn(mismatch)
        if targets.voiced.mean() < MIN_VOICED_SHARE:
            warn(f"warning: {audio}: no playable pitch found ({targets.voiced.mean():.1%} "
                 "voiced frames): the pitch figures are not measured and the check fails")
    else:
        targets = targets_for_motion(motion)
    return check_motion(motion, targets, reference,
                        CheckConfig(with_mujoco=config.with_mujoco, device=config.device),
                        thresholds, name=name)
