"""Sound controls for synthetic performances, and rendering them to audio.

A performance plan gives per-frame controls (pitch, bowed string, dynamic, bow speed, note
starts); `render_audio` turns them into a mono waveform with one of several voices of different
timbre, so that a model trained on the audio does not learn one synthesiser's sound.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from elgar_phys.core.atomic import atomic_path

VOICES = ("bowed", "helmholtz")  # numpy/scipy voices; "fluidsynth" too where it is installed
# The physically modelled bowed string (elgar_phys.synth.waveguide): apart from VOICES, whose
# two voices are the old training sets' and which the planner's defaults name.
PHYSICAL_VOICES = ("waveguide",)
N_STRINGS = 4  # C G D A


@dataclass
class SoundControls:
    """Per-frame controls at `fps`; silent frames have f0 = 0 (or string = -1)."""

    fps: float  # control rate, 30
    f0_hz: np.ndarray  # (T,) sounding pitch, 0 where silent (rest / bow lifted)
    string: np.ndarray  # (T,) int, bowed string 0 C .. 3 A, -1 silent
    loudness: np.ndarray  # (T,) 0..1 dynamic (pp ~0.2, mf ~0.55, ff ~1.0)
    bow_speed: np.ndarray  # (T,) m/s, signed: + down-bow (toward the tip), - up-bow
    note_on: np.ndarray  # (T,) bool, a new note starts here (bow change or new pitch)
    # (T,) bool: the bow rests on the string, still, and damps it (a stopped bow before a
    # rest); None: nowhere. A lifted bow lets the string ring out instead.
    damped: np.ndarray | None = None

    def __post_init__(self) -> None:
        if not (np.isfinite(self.fps) and self.fps > 0):
            raise ValueError(f"SoundControls.fps must be positive and finite, not {self.fps!r}")
        self.f0_hz = np.asarray(self.f0_hz, dtype=np.float64)
        self.loudness = np.asarray(self.loudness, dtype=np.float64)
        self.bow_speed = np.asarray(self.bow_speed, dtype=np.float64)
        string = np.asarray(self.string)
        if string.size and not np.all(string == np.round(string)):
            raise ValueError("SoundControls.string must hold integers")
        self.string = string.astype(np.int64)
        self.note_on = np.asarray(self.note_on).astype(bool)
        self.damped = (np.zeros(self.note_on.shape, dtype=bool) if self.damped is None
                       else np.asarray(self.damped).astype(bool))
        count = self.f0_hz.shape[0] if self.f0_hz.ndim == 1 else -1
        for name in ("f0_hz", "string", "loudness", "bow_speed", "note_on", "damped"):
            arr = getattr(self, name)
            if arr.ndim != 1 or arr.shape[0] != count:
                raise ValueError(f"SoundControls.{name} must have shape ({count},) like f0_hz, "
                                 f"got {arr.shape}")
        for name in ("f0_hz", "loudness", "bow_speed"):
            if not np.all(np.isfinite(getattr(self, name))):
                raise ValueError(f"SoundControls.{name} must be finite")
        if np.any(self.f0_hz < 0):
            raise ValueError("SoundControls.f0_hz must be >= 0 (0 = silent)")
        if np.any((self.string < -1) | (self.string >= N_STRINGS)):
            raise ValueError("SoundControls.string must be -1 (silent) or 0..3 (C G D A)")
        if np.any((self.loudness < 0) | (self.loudness > 1)):
            raise ValueError("SoundControls.loudness must lie in [0, 1]")

    def __len__(self) -> int:
        return int(self.f0_hz.shape[0])

    @property
    def sounding(self) -> np.ndarray:
        """(T,) bool: a string is bowed at a pitch in this frame."""
        return (self.f0_hz > 0) & (self.string >= 0)


def available_voices() -> tuple[str, ...]:
    """VOICES, plus "fluidsynth" and "sf:<font>" for each soundfont where the program and
    the fonts are installed."""
    from elgar_phys.synth.fluid import available_soundfonts, fluidsynth_setup

    if fluidsynth_setup() is None:
        return VOICES + PHYSICAL_VOICES
    fonts = tuple(f"sf:{name}" for name in available_soundfonts())
    return VOICES + PHYSICAL_VOICES + ("fluidsynth",) + fonts


def render_audio(controls: SoundControls, sr: int = 16000, voice: str = "bowed",
                 seed: int = 0) -> np.ndarray:
    """Mono float32 samples in [-1, 1], round(len(controls) · sr / fps) long.

    Deterministic for (controls, sr, voice, seed); the seed also picks the instrument body.
    "waveguide" is the physical model; "fluidsynth" and "sf:<font>" (elgar_phys.synth.fluid)
    raise VoiceUnavailable where they are not installed.
    """
    if not isinstance(controls, SoundControls):
        raise TypeError("render_audio expects SoundControls")
    if int(sr) != sr or not 4000 <= sr <= 192000:
        raise ValueError(f"sample rate must be an integer in 4000..192000 Hz, not {sr!r}")
    sr = int(sr)
    if int(seed) != seed or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, not {seed!r}")
    if voice == "fluidsynth" or voice.startswith("sf:"):  # sampled cellos
        from elgar_phys.synth.fluid import render_fluidsynth

        samples = render_fluidsynth(controls, sr) if voice == "fluidsynth" else \
            render_fluidsynth(controls, sr, voice, seed=int(seed))
    elif voice == "waveguide":
        from elgar_phys.synth.waveguide import render_waveguide

        samples = render_waveguide(controls, sr, int(seed))
    elif voice in VOICES:
        from elgar_phys.synth.voices import render_voice

        samples = render_voice(controls, sr, voice, int(seed)) if len(controls) else np.zeros(0)
    else:
        raise ValueError(f"unknown voice {voice!r}; choose one of "
                         f"{', '.join(VOICES + PHYSICAL_VOICES + ('fluidsynth', 'sf:<font>'))}")
    return np.clip(np.nan_to_num(samples), -1.0, 1.0).astype(np.float32)


def write_wav(path: str | os.PathLike, samples: np.ndarray, sr: int) -> Path:
    """Write mono 16-bit PCM atomically: a temporary file in the same folder, then a rename.

    libsndfile (soundfile) where installed, else scipy's wav writer.
    """
    path = Path(path)
    samples = np.asarray(samples, dtype=np.float64)
    if samples.ndim != 1:
        raise ValueError(f"write_wav expects mono samples (N,), got shape {samples.shape}")
    pcm = (np.clip(np.nan_to_num(samples), -1, 1) * 32767).round().astype(np.int16)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:
        try:
            import soundfile as sf
        except ImportError:  # not on every machine
            from scipy.io import wavfile

            wavfile.write(tmp, int(sr), pcm)
        else:
            sf.write(tmp, pcm, int(sr), subtype="PCM_16", format="WAV")
    return path
