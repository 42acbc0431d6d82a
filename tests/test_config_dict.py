"""elgar_phys.core.config.ConfigDict: the one to_dict / from_dict of the JSON configs."""

from __future__ import annotations

import json
from dataclasses import dataclass, field

import numpy as np
import pytest

from elgar_phys.core.config import ConfigDict


@dataclass(frozen=True)
class Inner(ConfigDict):
    size: int = 2
    span: tuple[float, float] = (0.0, 1.0)


@dataclass(frozen=True)
class Outer(ConfigDict):
    name: str
    inner: Inner = field(default_factory=Inner)
    maybe: Inner | None = None
    pair: tuple[int, int] | None = None
    rate: float = 0.5


def test_round_trip_through_json_restores_tuples_and_nested_configs():
    config = Outer("a", Inner(3, (0.25, 0.75)), Inner(4), (1, 2), 0.1)
    data = json.loads(json.dumps(config.to_dict()))
    assert data == {"name": "a", "inner": {"size": 3, "span": [0.25, 0.75]},
                    "maybe": {"size": 4, "span": [0.0, 1.0]}, "pair": [1, 2], "rate": 0.1}
    back = Outer.from_dict(data)
    assert back == config and isinstance(back.inner.span, tuple) and back.pair == (1, 2)


def test_missing_keys_keep_their_defaults_and_required_ones_are_named():
    assert Outer.from_dict({"name": "b"}) == Outer("b")
    with pytest.raises(ValueError, match=r"Outer: missing keys \['name'\]"):
        Outer.from_dict({"rate": 1.0})


def test_unknown_keys_and_non_objects_are_refused_naming_the_class():
    with pytest.raises(ValueError, match=r"Outer: unknown keys \['colour', 'extra'\]"):
        Outer.from_dict({"name": "c", "extra": 1, "colour": 2})
    with pytest.raises(ValueError, match=r"Inner: unknown keys \['depth'\]"):
        Outer.from_dict({"name": "c", "inner": {"depth": 1}})
    with pytest.raises(ValueError, match="Outer is read from an object, not list"):
        Outer.from_dict([1, 2])


def test_the_projects_configs_round_trip():
    from elgar_phys.audio.features import FeatureSpec
    from elgar_phys.model.augment import AugmentConfig
    from elgar_phys.model.denoiser import DenoiserConfig
    from elgar_phys.model.diffusion import DiffusionConfig, SamplingConfig
    from elgar_phys.model.losses import LossWeights
    from elgar_phys.model.normalizer import Normalizer
    from elgar_phys.model.train import TrainConfig
    from elgar_phys.synth.conditions import RecordingConditions

    for config in (FeatureSpec(), AugmentConfig(gain_db=3.0), DenoiserConfig.named("tiny"),
                   DiffusionConfig(steps=100), SamplingConfig(2.0, 20), LossWeights(hand=8.0),
                   TrainConfig(betas=(0.8, 0.9), w_hand=2.0), RecordingConditions(rt60_s=1.0)):
        data = json.loads(json.dumps(config.to_dict()))
        assert type(config).from_dict(data) == config, type(config).__name__
    assert TrainConfig().to_dict()["betas"] == [0.9, 0.99]
    norm = Normalizer(np.arange(3.0), np.array([1.0, 0.0, 2.0]))
    data = json.loads(json.dumps(norm.to_dict()))
    assert data == {"mean": [0.0, 1.0, 2.0], "std": [1.0, 1e-4, 2.0], "min_std": 1e-4}
    back = Normalizer.from_dict({k: v for k, v in data.items() if k != "min_std"})
    assert np.array_equal(back.mean, norm.mean) and np.array_equal(back.std, norm.std)
    with pytest.raises(ValueError, match="TrainConfig: unknown keys"):
        TrainConfig.from_dict({"batch": 4})
