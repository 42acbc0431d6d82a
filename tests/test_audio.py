"""Audio decoding and f0 tracking on synthetic signals with known pitch."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
import soundfile as sf

from elgar_phys.audio import decode
from elgar_phys.audio import f0 as audio
from elgar_phys.audio.decode import AudioError, load_audio
from elgar_phys.audio.f0 import PitchConfig, cents, estimate_f0, pitch_track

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
        assert decode.audio_sha256(path) == hashlib.sha256(fh.read()).hexdigest()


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


# Bounded decoding ----------------------------------------------------------------------------


def test_max_seconds_decodes_only_the_start(tmp_path):
    full = harmonic(220.0, 3.0)
    path = write(tmp_path / "s.wav", full)
    head, sr = load_audio(path, max_seconds=1.25)
    assert sr == SR and len(head) == 20000
    np.testing.assert_array_equal(head, load_audio(path)[0][:20000])
    assert len(load_audio(path, max_seconds=60.0)[0]) == len(full)  # longer than the file: all


def test_stereo_is_mixed_block_by_block(tmp_path, monkeypatch):
    monkeypatch.setattr(decode, "DECODE_BLOCK", 1000)  # many blocks, one partial at the end
    left = harmonic(220.0, 1.0)
    stereo = np.stack([left, -0.5 * left], axis=1)
    path = write(tmp_path / "s.wav", stereo, SR)
    expected = sf.read(path, dtype="float32")[0].mean(axis=1)
    np.testing.assert_allclose(load_audio(path)[0], expected, atol=1e-7)
    np.testing.assert_allclose(load_audio(path, max_seconds=0.3)[0], expected[:4800], atol=1e-7)


def test_ffmpeg_fallback_honours_max_seconds(tmp_path):
    imageio_ffmpeg = pytest.importorskip("imageio_ffmpeg")
    src = write(tmp_path / "s.wav", harmonic(220.0, 3.0))
    dst = tmp_path / "s.m4a"
    cmd = [imageio_ffmpeg.get_ffmpeg_exe(), "-y", "-v", "error", "-i", src, "-c:a", "aac", str(dst)]
    subprocess.run(cmd, check=True)
    samples, _ = load_audio(dst, max_seconds=1.0)
    assert len(samples) == SR
    assert decode.audio_duration_s(dst) == pytest.approx(3.0, abs=0.05)  # container header


def test_max_seconds_must_be_positive(tmp_path):
    path = write(tmp_path / "s.wav", harmonic(220.0, 0.2))
    for bad in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="max_seconds"):
            load_audio(path, max_seconds=bad)


def test_audio_duration_from_header(tmp_path):
    stereo = np.stack([harmonic(220.0, 1.5, 44100)] * 2, axis=1)
    assert decode.audio_duration_s(write(tmp_path / "a.wav", stereo, 44100)) == 1.5
    assert decode.audio_duration_s(write(tmp_path / "one.wav", np.zeros(1), 8000)) == 1 / 8000
    assert decode.audio_duration_s(write(tmp_path / "f.flac", harmonic(220.0, 2.0))) == 2.0
    with pytest.raises(AudioError, match="cannot decode"):
        bad = tmp_path / "bad.wav"
        bad.write_bytes(b"RIFF" + bytes(range(256)) * 8)
        decode.audio_duration_s(bad)
    with pytest.raises(AudioError, match="not found"):
        decode.audio_duration_s(tmp_path / "missing.wav")


def test_audio_duration_counts_samples_without_a_header_duration(tmp_path, monkeypatch):
    imageio_ffmpeg = pytest.importorskip("imageio_ffmpeg")
    src = write(tmp_path / "s.wav", harmonic(220.0, 1.0))
    dst = tmp_path / "s.m4a"
    cmd = [imageio_ffmpeg.get_ffmpeg_exe(), "-y", "-v", "error", "-i", src, "-c:a", "aac", str(dst)]
    subprocess.run(cmd, check=True)
    monkeypatch.setattr(decode, "_ffmpeg_header_duration_s", lambda exe, path: None)
    assert decode.audio_duration_s(dst) == pytest.approx(1.0, abs=0.05)


def test_undecodable_mp3_prints_nothing_itself(tmp_path, capfd):
    fake = tmp_path / "text.mp3"
    fake.write_text("not audio at all\n" * 40)
    with pytest.raises(AudioError, match="cannot decode"):
        load_audio(fake)
    with pytest.raises(AudioError, match="cannot decode"):
        decode.audio_duration_s(fake)
    assert capfd.readouterr().err == ""  # libmpg123's "Note: ..." lines are muted


def test_audio_sha256_streams_in_chunks(tmp_path, monkeypatch):
    import hashlib
    import io

    data = np.random.default_rng(1).bytes(3 * (1 << 20) + 5)
    path = tmp_path / "big.bin"
    path.write_bytes(data)
    sizes = []

    class Spy(io.FileIO):
        def read(self, size=-1):
            sizes.append(size)
            return super().read(size)

    monkeypatch.setattr(decode.Path, "open", lambda self, mode="r": Spy(self, mode.strip("b")))
    assert decode.audio_sha256(path) == hashlib.sha256(data).hexdigest()
    assert sizes and all(0 < s <= 1 << 20 for s in sizes)


def test_cache_key_includes_max_seconds(tmp_path, monkeypatch):
    path = write(tmp_path / "tone.wav", harmonic(220.0, 2.0))
    cache = tmp_path / "cache"
    short = pitch_track(path, PYIN, cache_dir=cache, max_seconds=1.0)
    full = pitch_track(path, PYIN, cache_dir=cache)
    assert (len(short), len(full)) == (30, 60)
    assert len(list(cache.glob("*.npz"))) == 2
    assert short.audio_sha256 == full.audio_sha256 == decode.audio_sha256(path)

    monkeypatch.setattr(audio, "estimate_f0", lambda *a, **k: pytest.fail("not cached"))
    again = pitch_track(path, PYIN, cache_dir=cache, max_seconds=1.0)
    np.testing.assert_array_equal(again.f0_hz, short.f0_hz)
    assert again.audio_sha256 == short.audio_sha256


# Targets on the motion's frames --------------------------------------------------------------


def test_targets_cover_exactly_the_motion_frames(tmp_path, monkeypatch):
    from elgar_phys.audio import targets as targets_mod

    monkeypatch.setenv("ELGAR_PHYS_CACHE", str(tmp_path / "cache"))
    path = write(tmp_path / "tone.wav", harmonic(220.0, 1.0))
    spans = []
    real = decode.load_audio
    monkeypatch.setattr(audio, "load_audio",
                        lambda p, sr=SR, max_seconds=None: spans.append(max_seconds)
                        or real(p, sr, max_seconds))
    short = targets_mod.targets_from_audio(path, 15, 30.0, pitch_config=PYIN)  # 0.5 s motion
    assert spans == [0.5 + targets_mod.AUDIO_MARGIN_S]
    assert short.num_frames == 15 and short.voiced.all() and short.audio_duration_s == 1.0

    long = targets_mod.targets_from_audio(path, 100, 50.0, pitch_config=PYIN)  # 2.0 s at 50 fps
    assert long.num_frames == 100 and long.candidates.shape == (100, 4, 3)
    assert not long.voiced[50:].any() and np.all(long.f0_hz[50:] == 0)
    assert long.voiced[2:48].mean() > 0.9
    assert long.audio_sha256 == decode.audio_sha256(path)


def test_overlap_warning_only_beyond_one_frame():
    from elgar_phys.audio.targets import overlap_warning, targets_from_f0

    targets = targets_from_f0(np.zeros(60))
    assert overlap_warning("a.wav", "m.npz", targets, 30.0) is None  # no recording
    targets.audio_duration_s = 2.0 + 0.99 / 30
    assert overlap_warning("a.wav", "m.npz", targets, 30.0) is None
    targets.audio_duration_s = 125.04
    assert overlap_warning("a.wav", "m.npz", targets, 30.0) == (
        "warning: a.wav lasts 125.0 s, m.npz 2.0 s: audio metrics use the 2.0 s overlap")


def _dense_viterbi(acts: np.ndarray, fps: float) -> np.ndarray:
    """Textbook Viterbi over the full 360 x 360 transition, the banded decoder's reference."""
    log_trans = np.log(audio._transition(fps))
    em = acts.astype(np.float64) + 1e-6
    log_em = np.log(em / em.sum(axis=1, keepdims=True))
    score, back = log_em[0] - np.log(acts.shape[1]), []
    for t in range(1, len(acts)):
        cand = score[:, None] + log_trans
        back.append(cand.argmax(axis=0))
        score = cand.max(axis=0) + log_em[t]
    path = [int(score.argmax())]
    for b in reversed(back):
        path.append(int(b[path[-1]]))
    return np.array(path[::-1])


@pytest.mark.parametrize("fps", [30.0, 100.0])
def test_banded_viterbi_finds_the_dense_path(fps) -> None:
    rng = np.random.default_rng(3)
    # Peaked activations wandering with jumps (leaps far outside the band), plus silence.
    centre = np.clip(np.cumsum(rng.normal(0, 3, 400)).astype(int) + 180, 0, 359)
    centre[150:170] = 20
    centre[300:] = 340
    bins = np.arange(360)
    acts = np.exp(-0.5 * ((bins[None] - centre[:, None]) / 4.0) ** 2)
    acts *= rng.uniform(0.2, 1, (400, 1))
    acts += 0.05 * rng.random(acts.shape) ** 4
    acts[200:220] = 0.0
    assert np.array_equal(audio._viterbi_bins(acts, fps), _dense_viterbi(acts, fps))
