"""A recording played again in the project's own voice: the model hears the user's notes in a
timbre it was trained on.

The notes are transcribed from the recording's f0 (the check's tracker, so its cached track is
shared), its voicing, onsets and level (`elgar_phys.audio.transcribe`), written as a score at
one beat a second, fingered and bowed by the project's planners and sounded by one of its
synthetic voices, frame for frame in time with the recording. What does not transfer (the
instrument, the room, the microphone) is left behind; so is the player's own bowing, which the
planners choose again from the onsets.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from elgar_phys.audio.f0 import PitchConfig
from elgar_phys.audio.transcribe import TranscribeConfig, TranscribedNote

# The sign of the first polarity column (`audio.features.polarity_columns`) under a down-bow
# in the project's voices: a cue of this sign over a transcribed stroke makes it a down-bow,
# so the revoiced sound turns with the recording's polarity columns, which the model also hears.
DOWN_BOW_CUE = -1


@dataclass(frozen=True)
class RevoiceConfig:
    voice: str = "bowed"
    seed: int = 0
    pitch: PitchConfig = field(default_factory=PitchConfig)  # the check's tracker
    transcribe: TranscribeConfig = field(default_factory=TranscribeConfig)
    # Strokes from the recording's polarity (it turns with the bow) rather than a stroke a
    # note: the selection set played 71.5 % against 68.0 %, and the own voices' held-out
    # pieces keep their bowing (docs/unseen.md).
    bow_from_polarity: bool = True
    # Each stroke goes the way the cue says (`DOWN_BOW_CUE`), so the revoiced bow turns as
    # the polarity columns the model hears do; False: the bowing planner's alternation. It
    # measured neutral on the selection set, so it is off (docs/unseen.md).
    directions_from_polarity: bool = False


def score_of(notes: list[TranscribedNote], num_frames: int, fps: float,
             directions: bool = False):
    """A `synth.score.Score` at 60 bpm (a beat a second) of `notes`, rests between them and to
    `num_frames`; notes that do not start a bow are slurred to the one before. `directions`:
    a stroke goes the way its first note's bow cue says."""
    from elgar_phys.synth.bowing import DOWN, UP
    from elgar_phys.synth.score import Score, ScoreNote

    out, t, group = [], 0, -1
    for i, n in enumerate(notes):
        if n.start > t:
            out.append(ScoreNote(None, t / fps, (n.start - t) / fps))
        follows = i > 0 and notes[i - 1].stop == n.start and not n.new_bow
        if follows:
            if out[-1].slur < 0:  # the note before opens the slur
                group += 1
                out[-1] = replace(out[-1], slur=group)
            slur = group
        else:
            slur = -1
        bow = 0
        if directions and n.cue_sign and not follows:
            bow = DOWN if n.cue_sign == DOWN_BOW_CUE else UP
        out.append(ScoreNote(n.pitch, n.start / fps, (n.stop - n.start) / fps, n.loudness,
                             slur=slur, bow=bow))
        t = n.stop
    if num_frames > t or not out:
        out.append(ScoreNote(None, t / fps, max(num_frames - t, 1) / fps))
    return Score(tuple(out), tempo_bpm=60.0)


def revoiced_samples(path: str | Path, fps: float, sample_rate: int,
                     config: RevoiceConfig = RevoiceConfig(), max_seconds: float | None = None,
                     bow_cue: np.ndarray | None = None
                     ) -> tuple[np.ndarray, list[TranscribedNote]]:
    """The first `max_seconds` (all if None) of the recording at `path` played in
    `config.voice` at `sample_rate`, as long as that span, and the notes it was transcribed
    to. The span is the check's when it covers the same frames, so the f0 track is tracked
    once for both (it is cached by audio, configuration and span). `bow_cue`: the
    recording's first polarity column at the track's frames, where the caller has it."""
    from elgar_phys.audio.decode import PITCH_SR, load_audio
    from elgar_phys.audio.f0 import pitch_track
    from elgar_phys.audio.transcribe import frame_level_db, transcribe
    from elgar_phys.synth.plan import plan_performance
    from elgar_phys.synth.sound import render_audio

    track = pitch_track(path, config.pitch, max_seconds=max_seconds)
    samples, sr = load_audio(path, PITCH_SR, max_seconds)
    count = len(track)
    level = frame_level_db(samples, sr, count, track.fps)
    cue = None
    if config.bow_from_polarity:
        from elgar_phys.audio.features import FeatureSpec, fit_rows, polarity_features

        cue = (polarity_features(samples, sr, FeatureSpec(fps=track.fps), count)[:, 0]
               if bow_cue is None else fit_rows(np.asarray(bow_cue), count))
    notes = transcribe(track.f0_hz, track.voiced, level, track.fps, config.transcribe, cue)
    n_out = int(round(samples.size / sr * sample_rate))
    if not notes:
        return np.zeros(n_out, dtype=np.float32), notes
    frames = int(np.ceil(samples.size / sr * fps))
    if track.fps != fps:
        scale = fps / track.fps
        notes = [TranscribedNote(int(round(n.start * scale)), max(int(round(n.stop * scale)),
                                 int(round(n.start * scale)) + 1), n.pitch, n.loudness,
                                 n.new_bow, n.cue_sign) for n in notes]
    plan = plan_performance(score_of(notes, frames, fps, config.directions_from_polarity),
                            fps=fps)
    audio = render_audio(plan.controls, sr=sample_rate, voice=config.voice, seed=config.seed)
    out = np.zeros(n_out, dtype=np.float32)
    out[:min(n_out, audio.size)] = audio[:n_out]
    return out, notes
