"""Per-dimension standardisation of motion vectors and audio features (torch)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch

from elgar_phys.core.config import ConfigDict


# eq=False: statistics compare by identity (arrays have no single truth value); repr=False: no
# hundreds of numbers in a LoadedModel's repr.
@dataclass(eq=False, repr=False)
class Normalizer(ConfigDict):
    """x -> (x - mean) / std per last-axis dimension; std floored so constant dims stay finite.

    Works on tensors of any leading shape, on the tensor's own device and dtype. `to_dict` /
    `from_dict` hold mean, std (floored) and min_std as JSON lists and a number.
    """

    mean: np.ndarray
    std: np.ndarray
    min_std: float = 1e-4
    _cache: dict[tuple, tuple[torch.Tensor, torch.Tensor]] = field(
        default_factory=dict, init=False, repr=False)

    def __post_init__(self) -> None:
        mean = np.asarray(self.mean, dtype=np.float64).reshape(-1)
        std = np.asarray(self.std, dtype=np.float64).reshape(-1)
        if mean.shape != std.shape:
            raise ValueError(f"mean {mean.shape} and std {std.shape} differ in shape")
        if not (np.all(np.isfinite(mean)) and np.all(np.isfinite(std))):
            raise ValueError("normalisation statistics hold NaN or Inf")
        self.min_std = float(self.min_std)
        self.mean = mean
        self.std = np.maximum(std, self.min_std)

    @classmethod
    def identity(cls, dim: int) -> Normalizer:
        return cls(np.zeros(dim), np.ones(dim))

    @property
    def dim(self) -> int:
        return int(self.mean.size)

    def _stats(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        if x.shape[-1] != self.dim:
            raise ValueError(f"last dimension {x.shape[-1]} does not match the statistics' "
                             f"{self.dim}")
        key = (x.device, x.dtype)
        if key not in self._cache:
            self._cache[key] = (torch.as_tensor(self.mean, dtype=x.dtype, device=x.device),
                                torch.as_tensor(self.std, dtype=x.dtype, device=x.device))
        return self._cache[key]

    def normalize(self, x: torch.Tensor) -> torch.Tensor:
        x = torch.as_tensor(x)
        mean, std = self._stats(x)
        return (x - mean) / std

    def denormalize(self, x: torch.Tensor) -> torch.Tensor:
        x = torch.as_tensor(x)
        mean, std = self._stats(x)
        return x * std + mean
