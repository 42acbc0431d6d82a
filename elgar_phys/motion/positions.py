"""Where a motion puts its performer: forward kinematics of a motion file, block by block."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from elgar_phys.geometry.kinematics import BodyModel
from elgar_phys.motion.file import Motion

# Frames per FK block: bounds the rotations held at once on long motions.
CHUNK_FRAMES = 1800


@dataclass
class PerformancePositions:
    """What the musical metrics need: positions per frame, metres, instrument frame."""

    left_fingertips: np.ndarray  # (T, F, 3)
    frog: np.ndarray | None  # (T, 3)
    tip: np.ndarray | None  # (T, 3)
    joints: np.ndarray | None = None  # (T, J, 3), for jerk
    fps: float = 30.0

    @property
    def num_frames(self) -> int:
        return len(self.left_fingertips)

    def slice(self, n: int) -> PerformancePositions:
        cut = lambda a: None if a is None else a[:n]  # noqa: E731
        return PerformancePositions(self.left_fingertips[:n], cut(self.frog), cut(self.tip),
                                    cut(self.joints), self.fps)


def motion_positions(motion: Motion, body: BodyModel | None = None):
    """FK of a motion: (PerformancePositions, FKResult) in float64."""
    body = body or BodyModel.from_betas(motion.betas, dtype=torch.float64)
    bow = None if motion.bow_dir is None else torch.as_tensor(motion.bow_dir)
    with torch.no_grad():
        fk = body(motion.rotation_matrices(), torch.as_tensor(motion.trans), bow)
    tips = fk.fingertips.numpy()
    pos = PerformancePositions(
        left_fingertips=tips[:, :5], frog=None if bow is None else fk.frog.numpy(),
        tip=None if fk.tip is None else fk.tip.numpy(), joints=fk.joints.numpy(), fps=motion.fps)
    return pos, fk


def frame_chunks(num_frames: int, chunk_frames: int) -> list[tuple[int, int]]:
    """[start, stop) blocks of at most `chunk_frames` frames covering `num_frames`."""
    n = max(1, int(chunk_frames))
    return [(s, min(s + n, num_frames)) for s in range(0, num_frames, n)]


def chunked_positions(motion: Motion, body: BodyModel | None = None,
                      chunk_frames: int = CHUNK_FRAMES) -> PerformancePositions:
    """`motion_positions` block by block: the rotations of the whole motion are never held."""
    body = body or BodyModel.from_betas(motion.betas, dtype=torch.float64)
    parts = [motion_positions(motion.slice(a, b), body)[0]
             for a, b in frame_chunks(motion.num_frames, chunk_frames)]

    def cat(name: str) -> np.ndarray | None:
        arrays = [getattr(p, name) for p in parts]
        return None if arrays[0] is None else np.concatenate(arrays)

    return PerformancePositions(cat("left_fingertips"), cat("frog"), cat("tip"), cat("joints"),
                                motion.fps)
