"""Recording conditions: seeded, recorded per clip, and harmless to the timing of the sound."""

from __future__ import annotations

import json

import numpy as np
import pytest

from elgar_phys.synth.conditions import (
    ConditionsConfig,
    RecordingConditions,
    apply_conditions,
    draw_conditions,
    room_impulse_response,
)

SR = 16000


def tone(seconds: float = 2.0, f0: float = 220.0) -> np.ndarray:
    t = np.arange(int(seconds * SR)) / SR
    return (0.5 * sum(np.sin(2 * np.pi * k * f0 * t) / k for k in range(1, 8))).astype(np.float32)


def test_draws_are_seeded_and_round_trip_through_json():
    a = [draw_conditions(np.random.default_rng(5)) for _ in range(2)]
    assert a[0] == a[1]
    assert draw_conditions(np.random.default_rng(6)) != a[0]
    back = RecordingConditions.from_dict(json.loads(json.dumps(a[0].to_dict())))
    assert back == a[0]


def test_draws_cover_the_ranges_the_config_names():
    rng = np.random.default_rng(0)
    draws = [draw_conditions(rng) for _ in range(400)]
    floors = np.array([d.noise_floor_dbfs for d in draws])
    assert floors.min() >= -80 and floors.max() <= -30 and np.ptp(floors) > 40
    assert all(d.noise_floor_dbfs <= d.peak_dbfs - 30 for d in draws)
    assert 0.05 < np.mean([d.rt60_s == 0 for d in draws]) < 0.3  # some dry rooms
    assert 0.2 < np.mean([d.compressor_ratio > 1 for d in draws]) < 0.6
    assert 0.15 < np.mean([d.codec_cutoff_hz > 0 for d in draws]) < 0.45
    assert {d.capture_rate_hz for d in draws} > {0, 8000, 11025}


def test_a_generator_is_left_in_the_same_state_whatever_the_coin_flips():
    config_on = ConditionsConfig(p_dry=0.0, p_compressor=1.0, p_codec=1.0, p_hum=1.0)
    config_off = ConditionsConfig(p_dry=1.0, p_compressor=0.0, p_codec=0.0, p_hum=0.0)
    r1, r2 = np.random.default_rng(3), np.random.default_rng(3)
    draw_conditions(r1, config_on)
    draw_conditions(r2, config_off)
    assert r1.random() == r2.random()


def test_from_dict_refuses_unknown_fields_and_bad_numbers():
    for bad in ({"room": 1.0}, {"rt60_s": float("nan")}, {"rt60_s": "big"}, {"seed": True}):
        with pytest.raises(ValueError):
            RecordingConditions.from_dict(bad)


@pytest.mark.parametrize("seed", range(6))
def test_same_length_no_latency_in_range_and_deterministic(seed):
    # Noise under a slow envelope: aperiodic, so the correlation has one peak.
    rng = np.random.default_rng(100 + seed)
    envelope = np.repeat(rng.uniform(0.1, 1.0, 20), SR // 10)
    x = (0.3 * envelope * rng.standard_normal(envelope.size)).astype(np.float32)
    cond = draw_conditions(np.random.default_rng(seed))
    y = apply_conditions(x, SR, cond)
    assert y.shape == x.shape and y.dtype == np.float32
    assert np.all(np.abs(y) <= 1.0)
    np.testing.assert_array_equal(y, apply_conditions(x, SR, cond))
    # The direct sound stays where it was: the cross-correlation peaks at lag 0.
    lags = np.arange(-400, 401)
    xc = [np.dot(x[1000:-1000], np.roll(y, -lag)[1000:-1000]) for lag in lags]
    assert abs(lags[int(np.argmax(np.abs(xc)))]) <= 2


def test_the_room_adds_a_decaying_tail_after_the_sound_stops():
    x = np.zeros(3 * SR, dtype=np.float32)
    x[: SR] = tone(1.0)
    room = RecordingConditions(seed=1, rt60_s=1.5, direct_to_reverb_db=0.0,
                               noise_floor_dbfs=-120.0)
    dry = RecordingConditions(noise_floor_dbfs=-120.0)
    wet, clean = apply_conditions(x, SR, room), apply_conditions(x, SR, dry)

    def rms(y, a, b):
        return float(np.sqrt(np.mean(y[int(a * SR): int(b * SR)] ** 2)))

    assert rms(clean, 1.2, 1.5) < 1e-4
    assert rms(wet, 1.1, 1.3) > 0.02 * rms(wet, 0.2, 0.9)
    assert rms(wet, 2.5, 3.0) < 0.1 * rms(wet, 1.1, 1.3)  # it decays
    ir = room_impulse_response(room, SR)
    assert np.all(ir[: int(room.predelay_s * SR)] == 0.0)
    assert np.isclose(np.sum(ir**2), 1.0)


def test_noise_floor_and_level_are_where_the_conditions_say():
    silence = np.zeros(2 * SR, dtype=np.float32)
    for floor in (-80.0, -50.0, -30.0):
        y = apply_conditions(silence, SR, RecordingConditions(noise_floor_dbfs=floor))
        assert abs(20 * np.log10(np.sqrt(np.mean(y.astype(np.float64) ** 2))) - floor) < 0.5
    y = apply_conditions(tone(), SR, RecordingConditions(peak_dbfs=-20.0))
    assert abs(20 * np.log10(np.max(np.abs(y))) + 20.0) < 0.5


def test_codec_and_capture_rate_remove_the_top_of_the_band():
    rng = np.random.default_rng(0)
    noise = (0.1 * rng.standard_normal(2 * SR)).astype(np.float32)

    def share_above(y, hz):
        spectrum = np.abs(np.fft.rfft(y)) ** 2
        freqs = np.fft.rfftfreq(y.size, 1 / SR)
        return spectrum[freqs > hz].sum() / spectrum.sum()

    flat = share_above(apply_conditions(noise, SR, RecordingConditions()), 5000)
    codec = share_above(apply_conditions(noise, SR, RecordingConditions(codec_cutoff_hz=4000)),
                        5000)
    phone = share_above(apply_conditions(noise, SR, RecordingConditions(capture_rate_hz=8000)),
                        4200)
    assert flat > 0.3 and codec < 0.01 and phone < 0.01


def test_compression_narrows_the_dynamic_range():
    x = np.concatenate([0.05 * tone(1.0), 0.8 * tone(1.0)]).astype(np.float32)
    plain = apply_conditions(x, SR, RecordingConditions())
    squeezed = apply_conditions(x, SR, RecordingConditions(compressor_threshold_db=-20.0,
                                                           compressor_ratio=6.0))

    def ratio(y):
        return np.sqrt(np.mean(y[SR + 2000:] ** 2) / np.mean(y[2000:SR] ** 2))

    assert ratio(squeezed) < 0.5 * ratio(plain)


def test_empty_audio_stays_empty():
    assert apply_conditions(np.zeros(0), SR, RecordingConditions()).shape == (0,)
