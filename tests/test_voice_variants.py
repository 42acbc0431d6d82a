"""Training on many voices of one performance: feature augmentation and voice variants."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest
import torch
from synthetic_dataset import make_dataset

from elgar_phys.audio.features import FeatureSpec
from elgar_phys.errors import UsageError
from elgar_phys.model.augment import NEPER_PER_DB, AugmentConfig, augment_features
from elgar_phys.model.train import TrainConfig, train
from elgar_phys.model.windows import WindowDataset
from elgar_phys.synth.manifest import load_manifest
from elgar_phys.synth.variants import VARIANTS_FILE, VariantConfig, clip_voices, merge_variants

torch.set_num_threads(1)
SPEC = FeatureSpec()


def _features(batch: int = 6, frames: int = 20, seed: int = 0) -> torch.Tensor:
    return torch.from_numpy(np.random.default_rng(seed).normal(0, 1, (batch, frames, SPEC.dim))
                            ).float()


def _gen(seed: int = 3) -> torch.Generator:
    return torch.Generator().manual_seed(seed)


def test_augmentation_off_leaves_the_features_alone():
    x = _features()
    assert augment_features(x, SPEC, torch.zeros(SPEC.dim), AugmentConfig(), _gen()) is x


def test_timbre_dropout_blanks_only_the_timbre_columns():
    x, mean = _features(), torch.arange(SPEC.dim, dtype=torch.float32)
    y = augment_features(x, SPEC, mean, AugmentConfig(timbre_dropout=1.0), _gen())
    cols = SPEC.slices()
    for name in ("mel", "chroma", "polarity"):
        assert torch.equal(y[..., cols[name]], mean[cols[name]].expand_as(y[..., cols[name]]))
    for name in ("onset", "pitch", "contact"):
        assert torch.equal(y[..., cols[name]], x[..., cols[name]])


def test_gain_and_tilt_move_the_log_mel_within_their_ranges():
    x = _features()
    mel = SPEC.slices()["mel"]
    y = augment_features(x, SPEC, torch.zeros(SPEC.dim), AugmentConfig(gain_db=6.0), _gen())
    shift = (y - x)[..., mel]
    per_window = shift[:, 0, 0]
    # One offset per window, the same in every band and frame, within +-6 dB.
    assert torch.allclose(shift, per_window[:, None, None].expand_as(shift), atol=1e-5)
    assert per_window.abs().max() <= 6.0 * NEPER_PER_DB + 1e-6
    assert per_window.std() > 0.1 * NEPER_PER_DB
    others = torch.ones(SPEC.dim, dtype=torch.bool)
    others[mel] = False
    assert torch.equal(y[..., others], x[..., others])
    t = augment_features(x, SPEC, torch.zeros(SPEC.dim), AugmentConfig(tilt_db=10.0), _gen())
    ramp = (t - x)[:, 0, mel]
    span = ramp[:, -1] - ramp[:, 0]
    assert span.abs().max() <= 10.0 * NEPER_PER_DB + 1e-5 and span.abs().max() > 0.5


def test_a_noise_floor_only_raises_the_log_mel():
    x = _features()
    mel = SPEC.slices()["mel"]
    cfg = AugmentConfig(noise_floor_prob=1.0, noise_floor_db=20.0)
    y = augment_features(x, SPEC, torch.zeros(SPEC.dim), cfg, _gen())
    assert (y[..., mel] >= x[..., mel] - 1e-6).all()
    assert (y[..., mel] > x[..., mel] + 1e-3).any()


def test_draws_follow_the_generator_and_the_global_batch():
    x = _features(batch=8)
    cfg = AugmentConfig(timbre_dropout=0.5, gain_db=6, tilt_db=6, eq_db=3,
                        noise_floor_prob=0.5)
    mean = torch.zeros(SPEC.dim)
    a = augment_features(x, SPEC, mean, cfg, _gen(1))
    assert torch.equal(a, augment_features(x, SPEC, mean, cfg, _gen(1)))
    assert not torch.equal(a, augment_features(x, SPEC, mean, cfg, _gen(2)))
    # Rank 1 of 2 draws the global batch's draws and keeps its rows: the same windows get the
    # same augmentation whatever the number of processes.
    half = augment_features(x[1::2], SPEC, mean, cfg, _gen(1), rows=slice(1, None, 2),
                            draw_rows=8)
    assert torch.allclose(half, a[1::2])


def test_a_share_of_the_windows_keeps_its_features():
    x = _features(batch=64)
    mean = torch.zeros(SPEC.dim)
    cfg = AugmentConfig(gain_db=6.0, timbre_dropout=0.5, share=0.25)
    y = augment_features(x, SPEC, mean, cfg, _gen(4))
    untouched = torch.tensor([torch.equal(a, b) for a, b in zip(x, y, strict=True)])
    assert 0.55 < float(untouched.float().mean()) < 0.95  # about three quarters kept
    # The windows it does augment get the draws of the full share (they come first).
    full = augment_features(x, SPEC, mean, replace(cfg, share=1.0), _gen(4))
    assert torch.equal(y[~untouched], full[~untouched])
    assert not AugmentConfig(gain_db=6.0, share=0.0).active


def test_augment_config_refuses_bad_values():
    with pytest.raises(ValueError, match="timbre_dropout"):
        AugmentConfig(timbre_dropout=1.5)
    with pytest.raises(ValueError, match="gain_db"):
        AugmentConfig(gain_db=float("nan"))
    with pytest.raises(ValueError, match="share"):
        AugmentConfig(share=1.2)
    with pytest.raises(UsageError, match="timbre_dropout"):
        TrainConfig(aug_timbre_dropout=-0.1)
    with pytest.raises(UsageError, match="own_voice_repeats"):
        TrainConfig(own_voice_repeats=0)


def _variant_set(tmp_path, voices=("sf:timgm6mb",)):
    data = make_dataset(tmp_path / "data", clips=6, frames=60)
    manifest = load_manifest(data)
    variants = tmp_path / "variants"
    record = {"format": "elgar-phys-voice-variants", "seed": manifest["seed"],
              "clip_seconds": manifest.get("clip_seconds"), "fps": manifest["fps"],
              "feature_spec": manifest["feature_spec"], "voices": list(voices), "clips": {}}
    manifest.setdefault("clip_seconds", None)
    (data / "manifest.json").write_text(json.dumps(manifest))
    rng = np.random.default_rng(5)
    for clip in manifest["clips"]:
        entries = []
        for voice in voices:
            rel = f"voices/{voice.replace(':', '_')}/{clip['name']}.npy"
            (variants / rel).parent.mkdir(parents=True, exist_ok=True)
            np.save(variants / rel, rng.normal(5, 1, (clip["frames"], SPEC.dim)).astype(np.float16))
            entries.append({"voice": voice, "features": rel, "conditions": None,
                            "frames": clip["frames"]})
        record["clips"][clip["name"]] = entries
    (variants / VARIANTS_FILE).write_text(json.dumps(record))
    return data, variants


def test_merged_variants_give_each_window_once_per_voice(tmp_path):
    data, variants = _variant_set(tmp_path)
    merge_variants(data, variants)
    manifest = load_manifest(data)
    assert all(c["voices"] == ["bowed", "sf:timgm6mb"] for c in manifest["clips"])
    plain = WindowDataset(data, "train", window=30, hop=15)
    both = WindowDataset(data, "train", window=30, hop=15, variants=True)
    assert len(both) == 2 * len(plain)
    own = [both[i] for i in range(len(both)) if both.index[i][2] == 0]
    alt = [both[i] for i in range(len(both)) if both.index[i][2] == 1]
    assert len(own) == len(alt) == len(plain)
    for a, b, p in zip(own, alt, (plain[i] for i in range(len(plain))), strict=True):
        assert torch.equal(a["motion"], b["motion"]) and torch.equal(a["features"], p["features"])
        assert not torch.equal(a["features"], b["features"])
        assert abs(float(b["features"].mean()) - 5.0) < 0.5  # the variant's own rows
    twice = WindowDataset(data, "train", window=30, hop=15, variants=True, own_repeats=2)
    voices = [v for _, _, v in twice.index]
    assert voices.count(0) == 2 * len(plain) and voices.count(1) == len(plain)
    # Without variants there is nothing to outweigh: each window once.
    assert len(WindowDataset(data, "train", window=30, hop=15, own_repeats=2)) == len(plain)


def test_merge_refuses_a_variant_of_another_length(tmp_path):
    data, variants = _variant_set(tmp_path)
    record = json.loads((variants / VARIANTS_FILE).read_text())
    record["clips"]["clip000"][0]["frames"] = 59
    (variants / VARIANTS_FILE).write_text(json.dumps(record))
    with pytest.raises(UsageError, match="clip000"):
        merge_variants(data, variants)


def test_training_refuses_a_set_with_an_evaluation_voice(tmp_path):
    data, variants = _variant_set(tmp_path, voices=("sf:fluidr3",))
    merge_variants(data, variants)
    with pytest.raises(UsageError, match="fluidr3"):
        train(TrainConfig(data=str(data), out=str(tmp_path / "run"), config="tiny",
                          batch_size=4, steps=1, window=30, hop=15, num_workers=0,
                          progress=False))


def test_a_run_on_variants_with_augmentation_trains_and_resumes_exactly(tmp_path):
    data, variants = _variant_set(tmp_path)
    merge_variants(data, variants)
    base = TrainConfig(data=str(data), out=str(tmp_path / "a"), config="tiny", batch_size=4,
                       steps=6, warmup_steps=2, checkpoint_every=3, val_every=100,
                       log_every=1, window=30, hop=15, num_workers=0, progress=False,
                       ema_decay=0.9, voice_variants=True, aug_timbre_dropout=0.3,
                       aug_gain_db=6, aug_tilt_db=6, aug_eq_db=3, aug_noise_floor_prob=0.3)
    straight = train(base)
    train(replace(base, out=str(tmp_path / "b"), stop_at=3))
    resumed = train(replace(base, out=str(tmp_path / "b")))
    assert straight.step == resumed.step == 6

    def losses(run):
        rows = [json.loads(x) for x in (tmp_path / run / "log.jsonl").read_text().splitlines()]
        return [r["total"] for r in rows if r.get("split") == "train"]

    assert losses("a") == losses("b") and all(np.isfinite(losses("a")))
    plain = train(replace(base, out=str(tmp_path / "c"), voice_variants=False,
                          aug_timbre_dropout=0.0, aug_gain_db=0, aug_tilt_db=0, aug_eq_db=0,
                          aug_noise_floor_prob=0))
    assert plain.step == 6 and losses("c") != losses("a")


def test_each_clip_takes_its_voices_in_turn():
    cfg = VariantConfig(voices=("a", "b", "c"), per_clip=2)
    assert clip_voices(0, cfg) == ["a", "b"] and clip_voices(2, cfg) == ["c", "a"]
    assert clip_voices(0, replace(cfg, per_clip=5)) == ["a", "b", "c"]
