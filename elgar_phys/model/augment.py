"""Training-time augmentation of the audio features, so the denoiser leans on what transfers.

A new cello, room or microphone changes the spectral envelope (the log-mel columns), the
balance of the partials (chroma) and the waveform's shape (polarity); it does not change f0,
voicing, onsets or which string can stop a pitch where. Each training window therefore gets,
drawn from the step's generator (so a resumed run draws the same):

- a level offset and a spectral tilt across the mel bands, and a few broad EQ bumps: another
  microphone, distance and instrument body;
- a raised noise floor (the mel power floored at a random level): a noisier room;
- all of it on a `share` of the windows only, the rest heard as they are;
- with probability `timbre_dropout`, the timbre-bound columns (mel, chroma, polarity) replaced
  by their training mean, i.e. zero after normalisation: the window must be played from the
  pitch, onset and string columns alone.

Everything acts on raw feature rows (log-mel in natural-log power) before normalisation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from elgar_phys.audio.features import FeatureSpec
from elgar_phys.core.config import ConfigDict

NEPER_PER_DB = math.log(10.0) / 10.0  # log-mel is ln(power): 1 dB of power is this many nepers
TIMBRE_GROUPS = ("mel", "chroma", "polarity")


@dataclass(frozen=True)
class AugmentConfig(ConfigDict):
    """Ranges of the per-window draws; all zero (the default) leaves the features untouched."""

    timbre_dropout: float = 0.0  # probability of blanking the timbre-bound columns of a window
    gain_db: float = 0.0  # level offset drawn from U(-gain_db, gain_db)
    tilt_db: float = 0.0  # spectral tilt, lowest to highest mel band, from U(-tilt_db, tilt_db)
    eq_db: float = 0.0  # peak of each of `eq_bands` Gaussian bumps across the bands, U(-eq, eq)
    eq_bands: int = 3
    noise_floor_prob: float = 0.0  # probability of a raised noise floor
    noise_floor_db: float = 30.0  # floor up to this far below the window's loudest band
    # Share of windows augmented at all; the rest keep their features, so a voice the model
    # plays well is still heard as it is.
    share: float = 1.0

    def __post_init__(self) -> None:
        for name in ("timbre_dropout", "noise_floor_prob", "share"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"AugmentConfig.{name} must lie in [0, 1]")
        for name in ("gain_db", "tilt_db", "eq_db", "noise_floor_db"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"AugmentConfig.{name} must be finite and >= 0")
        if self.eq_bands < 0:
            raise ValueError("AugmentConfig.eq_bands must be >= 0")

    @property
    def active(self) -> bool:
        return self.share > 0.0 and any((self.timbre_dropout, self.gain_db, self.tilt_db,
                                         self.eq_db, self.noise_floor_prob))


def _uniform(n: int, half_width: float, g: torch.Generator, device) -> torch.Tensor:
    return (torch.rand(n, generator=g, device=device) * 2.0 - 1.0) * half_width


def augment_features(features: torch.Tensor, spec: FeatureSpec, mean: torch.Tensor,
                     config: AugmentConfig, g: torch.Generator,
                     rows: slice | None = None, draw_rows: int | None = None) -> torch.Tensor:
    """(B, T, F) raw features -> augmented copy. `mean` (F,) is the training mean, the value a
    blanked column takes. The draws are made for `draw_rows` rows (default B) of which `rows`
    are this batch's (a process's share of a global batch, so that the draws do not depend
    on the number of processes); every draw is made whatever is active, so the generator's
    stream does not depend on the configuration's zeros."""
    if not config.active or spec.kind != "audio":
        return features
    x = features.clone()
    batch, dev = draw_rows or x.shape[0], x.device
    cols = spec.slices()
    mel = cols["mel"]
    n_mels = mel.stop - mel.start
    band = torch.linspace(-0.5, 0.5, n_mels, device=dev)

    gain = _uniform(batch, config.gain_db, g, dev)
    tilt = _uniform(batch, config.tilt_db, g, dev)
    eq_centre = torch.rand(batch, config.eq_bands, generator=g, device=dev) - 0.5
    eq_gain = (torch.rand(batch, config.eq_bands, generator=g, device=dev) * 2 - 1) * config.eq_db
    eq_width = 0.05 + 0.15 * torch.rand(batch, config.eq_bands, generator=g, device=dev)
    floor_on = torch.rand(batch, generator=g, device=dev) < config.noise_floor_prob
    floor_below = torch.rand(batch, generator=g, device=dev) * config.noise_floor_db
    drop = torch.rand(batch, generator=g, device=dev) < config.timbre_dropout
    # The full share draws nothing, so runs made before the share existed keep their stream.
    kept = (torch.rand(batch, generator=g, device=dev) >= config.share if config.share < 1.0
            else torch.zeros(batch, dtype=torch.bool, device=dev))
    if rows is not None:
        gain, tilt, eq_centre, eq_gain, eq_width, floor_on, floor_below, drop, kept = (
            a[rows] for a in (gain, tilt, eq_centre, eq_gain, eq_width, floor_on, floor_below,
                              drop, kept))

    shape_db = gain[:, None] + tilt[:, None] * band[None]
    if config.eq_bands:
        bumps = torch.exp(-0.5 * ((band[None, None] - eq_centre[..., None])
                                  / eq_width[..., None]) ** 2)
        shape_db = shape_db + (eq_gain[..., None] * bumps).sum(1)
    log_mel = x[..., mel] + (shape_db * NEPER_PER_DB)[:, None, :]
    # A noise floor as a power sum: ln(exp(a) + exp(b)), b below the window's loudest band.
    top = log_mel.amax(dim=(1, 2), keepdim=True)
    floor = top - (floor_below * NEPER_PER_DB)[:, None, None]
    floored = torch.logaddexp(log_mel, floor.expand_as(log_mel))
    x[..., mel] = torch.where(floor_on[:, None, None], floored, log_mel)

    for name in TIMBRE_GROUPS:
        if name in cols:
            sl = cols[name]
            x[..., sl] = torch.where(drop[:, None, None], mean[sl].to(x.dtype), x[..., sl])
    return torch.where(kept[:, None, None], features, x)
