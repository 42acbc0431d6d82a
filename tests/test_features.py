"""Audio features: filterbanks, shapes, block invariance, pitch, onsets, contact candidates,
precomputed arrays."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from elgar_phys.audio.features import (
    PITCH_REF_HZ,
    FeatureError,
    FeatureSpec,
    chroma_filterbank,
    compute_features,
    frame_centres,
    frames_at,
    load_feature_array,
    mel_filterbank,
    mel_to_hz,
    polarity_columns,
)
from elgar_phys.geometry.cello import default_cello

torch.set_num_threads(1)
SR = 16000
SPEC = FeatureSpec()
COLS = SPEC.slices()


def _tone(freqs: list[float], seconds: float, sr: int = SR, amp: float = 0.4) -> np.ndarray:
    """Consecutive sine notes of equal length, each with a few harmonics (a string-like tone)."""
    n = int(seconds * sr / len(freqs))
    t = np.arange(n) / sr
    parts = [amp * sum(np.sin(2 * np.pi * f * k * t) / k for k in (1, 2, 3)) for f in freqs]
    return np.concatenate(parts).astype(np.float32)


@pytest.fixture(scope="module")
def two_notes() -> tuple[np.ndarray, np.ndarray]:
    x = _tone([196.0, 329.63], 2.0)
    return x, compute_features(x, SR)


@pytest.mark.parametrize("width", [7, 8, 2048])
def test_frames_are_the_zero_padded_signal_around_each_centre(width: int) -> None:
    x = np.random.default_rng(0).standard_normal(3000).astype(np.float32)
    centres = np.array([0, 1, 1500, 2999, 2999, -5000, 9000, 40])  # unsorted, and outside
    padded = np.concatenate([np.zeros(width + 9000, np.float32), x,
                             np.zeros(width + 9000, np.float32)])
    start = centres - width // 2 + width + 9000
    expected = np.stack([padded[s:s + width] for s in start])
    got = frames_at(x, centres, width)
    assert got.dtype == np.float32 and got.flags.writeable
    np.testing.assert_array_equal(got, expected)
    assert frames_at(x, centres[:0], width).shape == (0, width)


def test_mel_filterbank_sanity() -> None:
    fb = mel_filterbank(SR, 1024, 40, 30.0, 8000.0)
    assert fb.shape == (40, 513) and np.all(fb >= 0)
    bin_hz = SR / 1024
    area = fb.sum(1) * bin_hz
    np.testing.assert_allclose(area[8:], 1.0, rtol=0.05)  # unit area (coarse low bands aside)
    # Each filter peaks at its centre frequency, to within one FFT bin.
    edges = mel_to_hz(np.linspace(2595 * np.log10(1 + 30 / 700), 2595 * np.log10(1 + 8000 / 700),
                                  42))
    np.testing.assert_allclose(fb.argmax(1) * bin_hz, edges[1:-1], atol=bin_hz)
    assert np.all(np.diff(fb.argmax(1)) >= 0)
    with pytest.raises(ValueError):
        mel_filterbank(SR, 1024, 40, 30.0, 9000.0)


def test_chroma_filterbank_assigns_pitch_classes() -> None:
    fb = chroma_filterbank(SR, 4096, 55.0, 4000.0)
    freqs = np.arange(2049) * SR / 4096
    a440 = int(round(440 / (SR / 4096)))
    assert fb[:, a440].argmax() == 9  # A
    assert fb[:, int(round(261.63 / (SR / 4096)))].argmax() == 0  # C
    assert np.all(fb[:, freqs < 55.0] == 0)


def test_shape_finite_and_deterministic(two_notes) -> None:
    x, feats = two_notes
    assert SPEC.dim == sum(s.stop - s.start for s in COLS.values())
    assert feats.shape == (60, SPEC.dim) and feats.dtype == np.float32
    assert np.all(np.isfinite(feats))
    np.testing.assert_array_equal(compute_features(x, SR), feats)
    assert compute_features(x, SR, num_frames=75).shape == (75, SPEC.dim)


def test_blocks_do_not_change_the_result(two_notes) -> None:
    x, feats = two_notes
    blocked = compute_features(x, SR, FeatureSpec(block_frames=17))
    np.testing.assert_allclose(blocked, feats, atol=1e-4)


def test_f0_tracks_the_notes(two_notes) -> None:
    _, feats = two_notes
    octaves, conf, voiced = feats[:, COLS["pitch"]].T
    f0 = PITCH_REF_HZ * 2.0 ** octaves
    for frames, hz in ((slice(5, 25), 196.0), (slice(35, 55), 329.63)):
        assert np.all(voiced[frames] == 1) and np.all(conf[frames] > 0.5)
        cents = 1200 * np.log2(f0[frames] / hz)
        assert np.abs(cents).max() < 25, cents


def test_chroma_and_contact_follow_the_pitch(two_notes) -> None:
    _, feats = two_notes
    chroma = feats[:, COLS["chroma"]]
    assert chroma[15].argmax() == 7 and chroma[45].argmax() == 4  # G3, E4
    contact = feats[:, COLS["contact"]].reshape(-1, 4, 2)
    octaves, _, voiced = feats[:, COLS["pitch"]].T
    f0 = np.where(voiced > 0, PITCH_REF_HZ * 2.0 ** octaves, 0.0)
    _, frac, mask = default_cello().contact_candidates(f0, voiced > 0)
    np.testing.assert_array_equal(contact[..., 0], mask.astype(np.float32))
    np.testing.assert_allclose(contact[..., 1], np.nan_to_num(frac) * mask, atol=1e-6)
    assert mask[15].tolist() == [True, True, True, False]  # G3 is below the open A
    assert contact[15, 1, 1] == pytest.approx(0.5, abs=0.005)  # an octave above open G2


def test_silence_is_unvoiced_and_onsets_mark_the_attack() -> None:
    x = np.concatenate([np.zeros(SR, np.float32), _tone([220.0], 1.0)])
    feats = compute_features(x, SR)
    _, conf, voiced = feats[:, COLS["pitch"]].T
    assert np.all(voiced[:25] == 0) and np.all(feats[:25, COLS["contact"]] == 0)
    onset = feats[:, COLS["onset"]][:, 0]
    assert abs(int(onset.argmax()) - 30) <= 1
    assert onset[40:55].max() < 0.2 * onset.max()


def test_bad_audio_raises() -> None:
    with pytest.raises(FeatureError):
        compute_features(np.zeros((2, 100), np.float32), SR)
    with pytest.raises(FeatureError):
        compute_features(np.array([0.0, np.nan], np.float32), SR)
    with pytest.raises(FeatureError):
        compute_features(np.zeros(100, np.float32), SR, FeatureSpec(kind="precomputed",
                                                                    precomputed_dim=8))


def test_spec_round_trip_and_version() -> None:
    spec = FeatureSpec(n_mels=64, pitch_model="full")
    assert FeatureSpec.from_dict(spec.to_dict()) == spec
    assert spec.dim == 64 + 12 + 1 + 3 + 8 + 2
    assert spec.slices()["polarity"] == slice(88, 90)
    older = FeatureSpec(version=1, n_mels=64)  # the columns before the polarity's
    assert older.dim == 64 + 12 + 1 + 3 + 8 and "polarity" not in older.slices()
    assert FeatureSpec(kind="precomputed", precomputed_dim=4800).dim == 4800
    with pytest.raises(FeatureError):
        FeatureSpec.from_dict({**spec.to_dict(), "version": spec.version + 1})


def _rising_saw(f0: float, seconds: float) -> np.ndarray:
    t = np.arange(int(seconds * SR)) / SR
    return (0.3 * (2 * ((t * f0) % 1.0) - 1)).astype(np.float32)


def test_polarity_flips_with_the_waveform_and_spectra_do_not() -> None:
    saw = _rising_saw(196.0, 1.0)
    spec = FeatureSpec(pitch_model="tiny")
    centres = frame_centres(5, 25, SR, spec.fps)
    up, down = polarity_columns(saw, centres, spec.n_fft), polarity_columns(-saw, centres,
                                                                           spec.n_fft)
    assert np.all(up[:, 0] < -0.5)  # a rising ramp, then a drop: the drop is the outlier
    np.testing.assert_allclose(down, -up, atol=1e-5)
    a, b = compute_features(saw, SR, spec), compute_features(-saw, SR, spec)
    cols = spec.slices()
    np.testing.assert_allclose(a[:, cols["mel"]], b[:, cols["mel"]], atol=1e-4)
    np.testing.assert_allclose(a[:, cols["polarity"]], -b[:, cols["polarity"]], atol=1e-5)
    assert np.all(polarity_columns(np.zeros(SR, np.float32), centres, spec.n_fft) == 0)


def test_version_1_features_are_version_2_without_the_polarity() -> None:
    saw = _rising_saw(130.8, 0.5)
    new, old = FeatureSpec(), FeatureSpec(version=1)
    np.testing.assert_array_equal(compute_features(saw, SR, old),
                                  compute_features(saw, SR, new)[:, :old.dim])


def test_precomputed_arrays(tmp_path) -> None:
    arr = np.arange(20, dtype=np.float32).reshape(10, 2)  # 10 rows at 15 Hz
    np.save(tmp_path / "f.npy", arr)
    out = load_feature_array(tmp_path / "f.npy", rate=15.0, fps=30.0)
    assert out.shape == (20, 2)
    np.testing.assert_allclose(out[::2], arr)
    np.testing.assert_allclose(out[1:18:2], 0.5 * (arr[:-1] + arr[1:]))
    assert load_feature_array(tmp_path / "f.npy", num_frames=13).shape == (13, 2)
    np.save(tmp_path / "obj.npy", np.array([{"a": 1}], dtype=object))
    np.save(tmp_path / "nan.npy", np.array([[np.nan, 1.0]]))
    np.save(tmp_path / "flat.npy", np.zeros(5))
    for name in ("obj.npy", "nan.npy", "flat.npy", "missing.npy"):
        with pytest.raises(FeatureError):
            load_feature_array(tmp_path / name)
    with pytest.raises(FeatureError):
        load_feature_array(tmp_path / "f.npy", dim=3)


def test_an_older_spec_leads_the_newer_one_only_when_nothing_else_differs() -> None:
    assert FeatureSpec(version=1).leads(FeatureSpec())
    assert not FeatureSpec().leads(FeatureSpec(version=1))
    assert not FeatureSpec(version=1, n_mels=64).leads(FeatureSpec())
    assert not FeatureSpec(version=1).leads(FeatureSpec(version=1))
