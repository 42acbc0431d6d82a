"""Audio decoding and f0 tracking on synthetic signals with known pitch."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
import soundfile as sf

from elgar_phys import audio
from elgar_phys.audio import AudioError, PitchConfig, cents, estimate_f0, load_audio, pitch_track

SR = 16000
CREPE_TINY = PitchConfig(method="crepe", model="tiny")
CREPE_FULL = PitchConfig(method="crepe", model="full")
PYIN = PitchConfig(method="pyin")

needs_crepe = pytest.mark.skipif(
    audio.resolve_method(PitchConfig(method="auto")) != "crepe", reason="torchcrepe not installed"
)


def harmonic(f0: np.ndarray | float, seconds: float, sr: int = SR) -> np.ndarray:
    """Bowed-string-like tone: five harmonics with 1/k amplitudes, f0 may vary per sample."""
    n = int(round(seconds * sr))
    f = np.broadcast_to(np.asarray(f0, dtype=np.float64), (n,))
    phase = 2 * np.pi * np.cumsum(f) / sr
    y = sum(np.sin(k * phase) / k for k in range(1, 6))
    return (0.3 * y).astype(np.float32)


def write(path, samples, sr=SR) -> str:
    sf.write(str(path), samples, sr)
    return str(path)


# Decoding ------------------------------------------------------------------------------------


def test_stereo_44k_wav_mixes_and_resamples(tmp_path):
    left = harmonic(220.0, 1.5, 44100)
    stereo = np.stack([left, 0.5 * left], axis=1)
    samples, sr = load_audio(write(tmp_path / "s.wav", stereo, 44100))
    assert sr == SR and samples.dtype == np.float32 and samples.ndim == 1
    assert len(samples) == 24000
    # Mono mix is the channel mean: peak 0.75 of the left channel's.
    mid = slice(2000, -2000)
    assert np.abs(samples[mid]).max() == pytest.approx(0.75 * np.abs(left).max(), rel=0.02)


def test_flac_22k_resamples_to_16k(tmp_path):
    samples, sr = load_audio(write(tmp_path / "s.flac", harmonic(330.0, 2.0, 22050), 22050))
    assert (sr, len(samples)) == (SR, 32000)


@pytest.mark.parametrize("ext", ["ogg", "mp3"])
def test_lossy_formats_decode(tmp_path, ext):
    path = tmp_path / f"s.{ext}"
    try:
        write(path, harmonic(220.0, 1.0, 22050), 22050)
    except Exception:  # libsndfile built without this encoder
        pytest.skip(f"soundfile cannot write {ext}")
    samples, _ = load_audio(path)
    assert abs(len(samples) - SR) < 0.05 * SR


def test_ffmpeg_fallback_for_formats_libsndfile_lacks(tmp_path):
    imageio_ffmpeg = pytest.importorskip("imageio_ffmpeg")
    src = write(tmp_path / "s.wav", harmonic(220.0, 1.0))
    dst = tmp_path / "s.m4a"
    cmd = [imageio_ffmpeg.get_ffmpeg_exe(), "-y", "-v", "error", "-i", src, "-c:a", "aac", str(dst)]
    subprocess.run(cmd, check=True)
    samples, _ = load_audio(dst)
    assert abs(len(samples) - SR) < 0.05 * SR


def test_bad_inputs_raise_audio_error(tmp_path):
    corrupt = tmp_path / "corrupt.wav"
    corrupt.write_bytes(b"RIFF" + bytes(range(256)) * 8)
    empty = tmp_path / "empty.wav"
    empty.write_bytes(b"")
    no_frames = write(tmp_path / "no_frames.wav", np.zeros(0, dtype=np.float32))
    for path, words in [(tmp_path / "missing.wav", "not found"), (corrupt, "cannot decode"),
                        (empty, "empty"), (no_frames, "no samples")]:
        with pytest.raises(AudioError, match=words):
            load_audio(path)
    assert issubclass(AudioError, ValueError)


def test_audio_sha256_is_of_file_bytes(tmp_path):
    import hashlib

    path = write(tmp_path / "s.wav", harmonic(220.0, 0.2))
    with open(path, "rb") as fh:
        assert audio.audio_sha256(path) == hashlib.sha256(fh.read()).hexdigest()


def test_cents():
    assert cents(440.0, 220.0) == pytest.approx(1200.0)
    np.testing.assert_allclose(cents(np.array([220.0, 233.08]), 220.0), [0.0, 100.0], atol=0.05)
    assert np.isnan(cents(0.0, 220.0)) and np.isnan(cents(220.0, 0.0))


# f0 ------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "config",
    [
        pytest.param(CREPE_TINY, marks=needs_crepe),
        pytest.param(CREPE_FULL, marks=needs_crepe),
        PYIN,
    ],
    ids=["crepe-tiny", "crepe-full", "pyin"],
)
def test_harmonic_tone_within_10_cents(config):
    seconds = 0.7 if config.model == "full" else 1.0
    track = estimate_f0(harmonic(220.0, seconds), SR, config)
    assert len(track) == int(np.ceil(seconds * 30)) and track.fps == 30
    assert track.voiced.mean() > 0.8
    assert np.all(np.abs(cents(track.f0_hz[track.voiced], 220.0)) < 10.0)
    assert np.all(track.f0_hz[~track.voiced] == 0)
    assert track.method == ("pyin" if config.method == "pyin" else f"crepe-{config.model}")


@pytest.mark.parametrize("config", [pytest.param(CREPE_TINY, marks=needs_crepe), PYIN],
                         ids=["crepe-tiny", "pyin"])
def test_silence_has_no_voiced_frames(tmp_path, config):
    samples, sr = load_audio(write(tmp_path / "silence.wav", np.zeros(SR, dtype=np.float32)))
    track = estimate_f0(samples, sr, config)
    assert len(track) == 30 and not track.voiced.any() and np.all(track.f0_hz == 0)


@pytest.mark.parametrize("config", [pytest.param(CREPE_TINY, marks=needs_crepe), PYIN],
                         ids=["crepe-tiny", "pyin"])
def test_glide_is_followed(config):
    seconds = 2.0
    t = np.arange(int(seconds * SR)) / SR
    truth = 150.0 * 4.0 ** (t / seconds)  # two octaves up, exponential glide
    track = estimate_f0(harmonic(truth, seconds), SR, config)
    expected = 150.0 * 4.0 ** (track.times / seconds)
    inner = (track.times > 0.1) & (track.times < seconds - 0.1)
    assert track.voiced[inner].mean() > 0.9
    ok = inner & track.voiced
    assert np.median(np.abs(cents(track.f0_hz[ok], expected[ok]))) < 15.0
    assert np.all(np.abs(cents(track.f0_hz[ok], expected[ok])) < 50.0)


@pytest.mark.parametrize("config", [pytest.param(CREPE_TINY, marks=needs_crepe), PYIN],
                         ids=["crepe-tiny", "pyin"])
def test_frames_are_centred_at_t_over_fps(config):
    # 220 Hz then 330 Hz, switching at exactly 1 s; 1.01 s of the second note -> T = ceil(60.3).
    samples = np.concatenate([harmonic(220.0, 1.0), harmonic(330.0, 1.01)])
    track = estimate_f0(samples, SR, config)
    assert len(track) == 61
    early = track.times < 0.9
    late = (track.times > 1.1) & (track.times < 1.9)
    assert np.all(np.abs(cents(track.f0_hz[early & track.voiced], 220.0)) < 20.0)
    assert np.all(np.abs(cents(track.f0_hz[late & track.voiced], 330.0)) < 20.0)
    assert track.voiced[early].mean() > 0.8 and track.voiced[late].mean() > 0.8


def test_auto_falls_back_to_pyin_without_torchcrepe(monkeypatch):
    def missing():
        raise ImportError("no torchcrepe")

    monkeypatch.setattr(audio, "_import_torchcrepe", missing)
    with pytest.warns(UserWarning, match="pyin"):
        assert audio.resolve_method(PitchConfig(method="auto")) == "pyin"


@needs_crepe
def test_torchcrepe_import_leaves_no_stub_modules():
    audio._import_torchcrepe()
    for name in ("torchaudio", "resampy"):
        module = sys.modules.get(name)
        assert module is None or getattr(module, "__file__", None) is not None


def test_config_rejects_unknown_choices():
    with pytest.raises(ValueError, match="method"):
        PitchConfig(method="yin")
    with pytest.raises(ValueError, match="model"):
        PitchConfig(model="large")


# Cache ---------------------------------------------------------------------------------------


def test_cache_returns_identical_track_without_recomputing(tmp_path, monkeypatch):
    path = write(tmp_path / "tone.wav", harmonic(220.0, 0.5))
    first = pitch_track(path, PYIN, cache_dir=tmp_path / "cache")
    assert len(list((tmp_path / "cache").glob("*.npz"))) == 1

    def no_recompute(*args, **kwargs):
        raise AssertionError("estimate_f0 called despite a cached track")

    monkeypatch.setattr(audio, "estimate_f0", no_recompute)
    second = pitch_track(path, PYIN, cache_dir=tmp_path / "cache")
    for name in ("f0_hz", "confidence", "voiced"):
        np.testing.assert_array_equal(getattr(first, name), getattr(second, name))
        assert getattr(first, name).dtype == getattr(second, name).dtype
    assert (second.fps, second.method) == (first.fps, first.method)

    # Another config or other file contents miss the cache.
    with pytest.raises(AssertionError, match="cached"):
        pitch_track(path, PitchConfig(method="pyin", voicing_threshold=0.3),
                    cache_dir=tmp_path / "cache")
    write(path, harmonic(330.0, 0.5))
    with pytest.raises(AssertionError, match="cached"):
        pitch_track(path, PYIN, cache_dir=tmp_path / "cache")


def test_cache_dir_follows_environment(tmp_path, monkeypatch):
    monkeypatch.setenv("ELGAR_PHYS_CACHE", str(tmp_path / "root"))
    path = write(tmp_path / "tone.wav", harmonic(220.0, 0.3))
    pitch_track(path, PYIN)
    assert len(list((tmp_path / "root" / "f0").glob("*.npz"))) == 1


def test_unreadable_cache_entry_is_recomputed(tmp_path):
    path = write(tmp_path / "tone.wav", harmonic(220.0, 0.3))
    first = pitch_track(path, PYIN, cache_dir=tmp_path)
    (entry,) = tmp_path.glob("*.npz")
    entry.write_bytes(b"not an npz")
    again = pitch_track(path, PYIN, cache_dir=tmp_path)
    np.testing.assert_array_equal(first.f0_hz, again.f0_hz)
