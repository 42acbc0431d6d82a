"""Notes from a pitch track: where each played note starts and stops, its pitch, its loudness and
whether it starts a new bow stroke.

A recording of another cello carries its notes in a timbre the model may never have heard; the
notes themselves (f0, voicing, onsets, loudness) are what transfers. `transcribe` reads them
frame by frame from an f0 track and the signal's level, so that they can be played again in a
voice the model knows (`elgar_phys.pipeline.revoice`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import median_filter

LOWEST_MIDI = 36  # C2, the open C string
HIGHEST_MIDI = 81  # A5: higher notes are read an octave down (a harmonic, or a tracker's slip)


@dataclass(frozen=True)
class TranscribeConfig:
    min_note_frames: int = 3  # a shorter run of one pitch joins the note before it
    bridge_frames: int = 2  # unvoiced gaps this short inside a phrase are bridged
    smooth_frames: int = 5  # median over the semitone track (vibrato, tracker jitter)
    onset_db: float = 6.0  # a rise of the level this big out of a dip starts a new stroke
    onset_window: int = 4  # ... the dip within this many frames before the rise
    # Loudness from level: "median" keeps the recording's level contour, the median played
    # frame at `median_loudness` and `db_per_decade` dB of level per decade of loudness (the
    # project's voices' own curve, so a revoiced note is as far above or below the median as
    # the recorded one); "peak": loudness 0.15 .. 1 over `level_range_db` under the loudest.
    loudness_from: str = "median"
    median_loudness: float = 0.55  # mf
    db_per_decade: float = 30.6
    level_range_db: float = 40.0
    max_stroke_s: float = 3.5  # a slur is broken into new strokes after this long
    # True: a pitch change without an onset keeps the bow (a slur). Onsets are faint in a
    # reverberant room, so most slurs read this way are détaché: by default every note is a
    # stroke (benchmarks/bench_unseen.py --selection --revoice, docs/unseen.md).
    slur_pitch_changes: bool = False
    bow_cue_min: float = 0.1  # a bow cue (see `transcribe`) this faint has no sign


@dataclass(frozen=True)
class TranscribedNote:
    start: int  # first frame
    stop: int  # one past the last frame
    pitch: int  # MIDI
    loudness: float  # 0..1
    new_bow: bool  # starts a stroke (after a rest, at an articulated onset, or a long slur)
    cue_sign: int = 0  # the bow cue's sign over the note (+1 / -1); 0: no cue, or too faint


def frame_level_db(samples: np.ndarray, sr: int, count: int, fps: float,
                   width: int = 1024) -> np.ndarray:
    """(count,) RMS level in dBFS of a `width`-sample window centred on each frame."""
    from elgar_phys.audio.f0 import frame_rms_db

    centres = np.round(np.arange(count) * sr / fps).astype(np.int64)
    return frame_rms_db(np.asarray(samples), centres, width)


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """(start, stop) of every run of True."""
    edges = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1), strict=True))


def _bridge(mask: np.ndarray, frames: int) -> np.ndarray:
    """`mask` with False runs of at most `frames` between two True frames set True."""
    out = mask.copy()
    for a, b in _runs(~mask):
        if a > 0 and b < len(mask) and b - a <= frames:
            out[a:b] = True
    return out


def _fold(midi: int) -> int:
    while midi > HIGHEST_MIDI:
        midi -= 12
    while midi < LOWEST_MIDI:
        midi += 12
    return midi


def _onsets(level_db: np.ndarray, config: TranscribeConfig) -> np.ndarray:
    """(T,) bool: the dip out of which the level rises `onset_db` within `onset_window`
    frames (a bow change is the dip: the string stops and starts again)."""
    w = config.onset_window
    padded = np.concatenate([np.full(w, np.inf), level_db])
    windows = np.lib.stride_tricks.sliding_window_view(padded[:-1], w)
    dip = windows.min(axis=1)
    rise = level_db - dip >= config.onset_db
    first = np.flatnonzero(rise & ~np.concatenate([[False], rise[:-1]]))
    out = np.zeros(len(level_db), dtype=bool)
    out[first - w + windows[first].argmin(axis=1)] = True
    return out


def _loudness(level_db: np.ndarray, played: np.ndarray, config: TranscribeConfig
              ) -> np.ndarray:
    """(T,) loudness 0.15 .. 1 from the level (dBFS) of each frame."""
    if config.loudness_from == "peak":
        peak = float(np.max(level_db[played]))
        loud = 0.15 + 0.85 * (1.0 + (level_db - peak) / config.level_range_db)
    elif config.loudness_from == "median":
        median = float(np.median(level_db[played]))
        loud = config.median_loudness * 10.0 ** ((level_db - median) / config.db_per_decade)
    else:
        raise ValueError("TranscribeConfig.loudness_from must be median or peak, not "
                         f"{config.loudness_from!r}")
    return np.clip(loud, 0.15, 1.0)


def transcribe(f0_hz: np.ndarray, voiced: np.ndarray, level_db: np.ndarray, fps: float,
               config: TranscribeConfig = TranscribeConfig(),
               bow_sign: np.ndarray | None = None) -> list[TranscribedNote]:
    """The notes of a monophonic line from its f0 (Hz, 0 where unvoiced), voicing and level
    per frame, in time order without overlaps; frames between notes are rests. `bow_sign`
    (T,): a per-frame cue whose sign turns with the bow (the waveform's polarity); where
    given, a stroke lasts while its sign holds, and a turn starts a new note and stroke."""
    f0 = np.asarray(f0_hz, dtype=np.float64)
    played = _bridge(np.asarray(voiced, dtype=bool) & (f0 > 0), config.bridge_frames)
    if not played.any():
        return []
    frames = np.arange(len(f0))
    known = f0 > 0
    semis = 69.0 + 12.0 * np.log2(np.maximum(f0, 1e-6) / 440.0)
    # Bridged frames take the pitch of their neighbours.
    semis = np.interp(frames, frames[known], semis[known]) if known.any() else semis
    onset = _onsets(level_db, config)
    loud = _loudness(level_db, played, config)
    sign = None
    if bow_sign is not None:  # no sign where the cue is too faint to tell (a sine has none)
        cue = median_filter(np.asarray(bow_sign, dtype=np.float64), size=config.smooth_frames,
                            mode="nearest")
        sign = np.where(np.abs(cue) >= config.bow_cue_min, np.sign(cue), 0.0)
    notes: list[TranscribedNote] = []
    stroke_start = 0
    for a, b in _runs(played):
        smooth = median_filter(semis[a:b], size=min(config.smooth_frames, b - a), mode="nearest")
        rounded = np.round(smooth).astype(np.int64)
        # A new note where the rounded pitch changes for at least min_note_frames, or at an
        # onset; shorter pitch runs stay in the note before them.
        starts = [a]
        for t in range(a + 1, b):
            if t - starts[-1] < config.min_note_frames:
                continue
            here = rounded[t - a]
            held = rounded[t - a:t - a + config.min_note_frames]
            changed = here != rounded[starts[-1] - a] and np.all(held == here) \
                and len(held) == config.min_note_frames
            turned = sign is not None and sign[t] * sign[t - 1] < 0 and bool(
                np.all(sign[t:t + config.min_note_frames] == sign[t]))
            if changed or onset[t] or turned:
                starts.append(t)
        for i, s in enumerate(starts):
            e = starts[i + 1] if i + 1 < len(starts) else b
            pitch = _fold(int(np.round(np.median(smooth[s - a:e - a]))))
            cue_sign = 0 if sign is None else int(np.sign(sign[s:e].sum()))
            if sign is None:
                keeps = config.slur_pitch_changes
            else:  # the stroke goes on while the cue's sign holds (notes[-1]: this run's)
                keeps = i > 0 and cue_sign == notes[-1].cue_sign
            new_bow = (i == 0 or bool(onset[s]) or not keeps
                       or (s - stroke_start) / fps >= config.max_stroke_s)
            if new_bow:
                stroke_start = s
            notes.append(TranscribedNote(int(s), int(e), pitch, float(np.mean(loud[s:e])),
                                         new_bow, cue_sign))
    return notes
