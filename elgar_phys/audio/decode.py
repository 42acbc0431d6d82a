"""Decoding a recording: any format libsndfile or ffmpeg reads, streamed, resampled, hashed."""

from __future__ import annotations

import hashlib
import math
import os
import re
import subprocess
import tempfile
from fractions import Fraction
from pathlib import Path

import numpy as np
from scipy.signal import resample_poly

from elgar_phys.core.native_stderr import native_stderr_muted
from elgar_phys.core.pitch import cents  # noqa: F401  (one definition, re-exported)

PITCH_SR = 16000  # CREPE's sample rate; also the default decoding rate.


class AudioError(ValueError):
    """The audio file is missing, cannot be decoded or holds no samples."""


DECODE_BLOCK = 1 << 16  # frames per libsndfile read: bounds the multichannel buffer


SANE_RATES = (1000, 1_000_000)  # Hz; a header outside this is corrupt (and the filter huge)


COUNT_SR = 8000  # Hz; rate at which ffmpeg decodes when only counting samples


def load_audio(path: str | os.PathLike, sr: int = PITCH_SR,
               max_seconds: float | None = None) -> tuple[np.ndarray, int]:
    """Decode the first `max_seconds` (all if None) of `path` to mono float32 at `sr` Hz.

    libsndfile (soundfile) reads wav/flac/ogg/mp3; anything else goes through the ffmpeg binary
    that imageio-ffmpeg ships, so one call covers the formats people actually send. Decoding
    streams, so memory follows `max_seconds`, not the length of the file.
    """
    path = _audio_file(path)
    check_max_seconds(max_seconds)
    try:
        samples, native_sr = _read_soundfile(path, max_seconds)
    except _Undecodable as err:  # libsndfile cannot read it: let ffmpeg try before giving up.
        samples, native_sr = _read_ffmpeg(path, sr, max_seconds, str(err))
    if samples.size == 0:
        raise AudioError(f"audio file holds no samples: {path}")
    if not np.all(np.isfinite(samples)):
        raise AudioError(f"audio file holds non-finite samples: {path}")
    return resample(samples, native_sr, sr), sr


def audio_duration_s(path: str | os.PathLike) -> float:
    """Length of the recording in seconds, from the header where libsndfile reads the format.

    Otherwise ffmpeg's container duration or, where that is missing or only estimated from the
    bit rate, a count of the decoded samples (streamed, so in constant memory).
    """
    path = _audio_file(path)
    try:
        return _soundfile_duration_s(path)
    except _Undecodable as err:
        exe = _ffmpeg_exe(path, str(err))
        header = _ffmpeg_header_duration_s(exe, path)
        return header if header is not None else _ffmpeg_decoded_duration_s(exe, path)


class _Undecodable(Exception):
    """libsndfile cannot read the file; the message is its reason."""


def _audio_file(path: str | os.PathLike) -> Path:
    path = Path(path)
    if not path.is_file():
        raise AudioError(f"audio file not found: {path}")
    if path.stat().st_size == 0:
        raise AudioError(f"audio file is empty: {path}")
    return path


def check_max_seconds(max_seconds: float | None) -> None:
    if max_seconds is not None and not (max_seconds > 0 and math.isfinite(max_seconds)):
        raise ValueError(f"max_seconds must be positive and finite, not {max_seconds!r}")


def _undecodable(path: Path, reason: str) -> AudioError:
    return AudioError(f"cannot decode audio file: {path}: unsupported format or corrupt data "
                      f"({reason})")


def _check_rate(native_sr: float, path: Path) -> None:
    if not SANE_RATES[0] <= native_sr <= SANE_RATES[1]:
        raise _undecodable(path, f"implausible sample rate {native_sr:g} Hz in the header")


def _soundfile_duration_s(path: Path) -> float:
    import soundfile as sf

    try:
        with native_stderr_muted():
            info = sf.info(str(path))
    except Exception as exc:
        raise _Undecodable(_soundfile_reason(exc)) from exc
    _check_rate(info.samplerate, path)
    return info.frames / info.samplerate


def _read_soundfile(path: Path, max_seconds: float | None) -> tuple[np.ndarray, int]:
    """Read block by block, mixing each to mono, so only the mono samples are ever whole."""
    import soundfile as sf

    try:
        with native_stderr_muted(), sf.SoundFile(str(path)) as fh:
            native_sr = int(fh.samplerate)
            limit = None if max_seconds is None else math.ceil(max_seconds * native_sr)
            sane = SANE_RATES[0] <= native_sr <= SANE_RATES[1]
            samples = _read_blocks(fh, limit) if sane else None
    except Exception as exc:
        raise _Undecodable(_soundfile_reason(exc)) from exc
    _check_rate(native_sr, path)
    return samples, native_sr


def _read_blocks(fh, limit: int | None) -> np.ndarray:
    """Mono float32 of the first `limit` frames (all if None) of an open SoundFile."""
    parts = []
    remaining = math.inf if limit is None else limit
    while remaining > 0:
        block = fh.read(int(min(DECODE_BLOCK, remaining)), dtype="float32", always_2d=True)
        if not len(block):
            break
        parts.append(block.mean(axis=1, dtype=np.float32))
        remaining -= len(block)
    return np.concatenate(parts) if parts else np.zeros(0, dtype=np.float32)


def _soundfile_reason(exc: Exception) -> str:
    """libsndfile's reason without its "Error opening '<path>': " preamble."""
    return re.sub(r"^Error opening .*?: ", "", str(exc)).strip() or type(exc).__name__


def _ffmpeg_exe(path: Path, reason: str) -> str:
    try:
        import imageio_ffmpeg

        return imageio_ffmpeg.get_ffmpeg_exe()
    except Exception as exc:
        raise _undecodable(path, f"{reason}; no ffmpeg available to try") from exc


def _ffmpeg_input(path: Path) -> list[str]:
    """`-i` of a local file only: with `file:` and the whitelist a name such as
    "concat:..." or "http://..." is never read as a protocol."""
    return ["-protocol_whitelist", "file", "-i", f"file:{Path(path).resolve()}"]


def _ffmpeg_decode_cmd(exe: str, path: Path, sr: int, codec: str) -> list[str]:
    return [exe, "-nostdin", "-v", "error", *_ffmpeg_input(path), "-vn", "-f", codec[4:],
            "-acodec", codec, "-ac", "1", "-ar", str(sr)]


def _read_ffmpeg(path: Path, sr: int, max_seconds: float | None,
                 reason: str) -> tuple[np.ndarray, int]:
    """Decode with ffmpeg straight to mono float32 at `sr` (ffmpeg mixes and resamples).

    `-t` stops ffmpeg after `max_seconds`, so the pipe never holds more than that.
    """
    cmd = _ffmpeg_decode_cmd(_ffmpeg_exe(path, reason), path, sr, "pcm_f32le")
    if max_seconds is not None:
        cmd += ["-t", f"{max_seconds:.6f}"]
    proc = subprocess.run([*cmd, "-"], capture_output=True, check=False)
    if proc.returncode != 0:
        raise _undecodable(path, _ffmpeg_reason(proc.stderr))
    return np.frombuffer(proc.stdout, dtype="<f4").astype(np.float32), sr


def _ffmpeg_header_duration_s(exe: str, path: Path) -> float | None:
    """The container's `Duration:` line, or None where absent or a bit-rate estimate."""
    proc = subprocess.run([exe, "-hide_banner", "-nostdin", *_ffmpeg_input(path)],
                          capture_output=True, check=False)
    text = proc.stderr.decode("utf-8", "replace")
    found = re.search(r"Duration:\s*(\d+):(\d\d):(\d\d(?:\.\d+)?)", text)
    if found is None or "Estimating duration from bitrate" in text:
        return None
    hours, minutes, seconds = found.groups()
    return 3600 * int(hours) + 60 * int(minutes) + float(seconds)


def _ffmpeg_decoded_duration_s(exe: str, path: Path) -> float:
    """Count decoded samples through a pipe, never holding more than one chunk."""
    cmd = [*_ffmpeg_decode_cmd(exe, path, COUNT_SR, "pcm_s16le"), "-"]
    with tempfile.TemporaryFile() as err, \
            subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=err) as proc:
        count = sum(len(chunk) for chunk in iter(lambda: proc.stdout.read(1 << 20), b""))
        if proc.wait() != 0:
            err.seek(0)
            raise _undecodable(path, _ffmpeg_reason(err.read()))
    return count / 2 / COUNT_SR


def _ffmpeg_reason(stderr: bytes) -> str:
    """ffmpeg's first informative error line, without its `[demuxer @ 0x...]` prefixes."""
    for line in stderr.decode("utf-8", "replace").splitlines():
        line = re.sub(r"^(\[[^\]]*\]\s*)+(Error opening input:\s*)?", "", line).strip()
        if re.search(r"[A-Za-z]{3}", line):
            return line.rstrip(".")[:160]
    return "ffmpeg could not read it"


def resample(samples: np.ndarray, sr_in: float, sr_out: float) -> np.ndarray:
    """Polyphase resampling by the exact rational ratio sr_out / sr_in."""
    samples = np.asarray(samples, dtype=np.float32)
    ratio = Fraction(sr_out).limit_denominator(1001) / Fraction(sr_in).limit_denominator(1001)
    if ratio == 1:
        return samples
    out = resample_poly(samples, ratio.numerator, ratio.denominator)
    return out.astype(np.float32, copy=False)


def audio_sha256(path: str | os.PathLike) -> str:
    """sha256 of the file bytes (identifies the audio in caches and motion files)."""
    path = Path(path)
    if not path.is_file():
        raise AudioError(f"audio file not found: {path}")
    digest = hashlib.sha256()
    try:
        with path.open("rb") as fh:  # in 1 MiB chunks: a long recording is never held whole
            for chunk in iter(lambda: fh.read(1 << 20), b""):
                digest.update(chunk)
    except OSError as err:
        raise AudioError(f"cannot read audio file: {path} ({err.strerror or err})") from err
    return digest.hexdigest()
