"""Warm start of the projection: the playing fingertip onto its contact point, frame by frame.

The joint solve (`elgar_phys.refine`) couples every frame through its smoothness terms, so a
fingertip that must travel a few centimetres to its stop takes it many quasi-Newton steps. The
reach is a handful of damped least-squares (Levenberg–Marquardt) IK steps per frame on the left
arm and fingers, which are independent across frames: the Jacobian of the T playing tips comes
from three backward passes through the FK, and each frame solves a 3×3 system.

The wanted tip displacement is known only on stopped frames. Left at zero elsewhere, the
correction would switch on and off at every open string or rest, a jolt the jerk metric sees;
so short gaps are bridged by interpolating the displacement between the stopped frames around
them, and the ends of long ones fade it out.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from elgar_phys import skeleton
from elgar_phys.motion import MODEL_DIM
from elgar_phys.objective import LEFT_TIPS, FrameTargets, PhysicsObjective

# Joints the reach may turn: the left arm from the shoulder down, and the left fingers.
REACH_JOINTS: tuple[str, ...] = ("left_shoulder", "left_elbow", "left_wrist") + tuple(
    f"left_{finger}{k}" for finger in ("index", "middle", "ring", "pinky") for k in (1, 2, 3))


@dataclass(frozen=True)
class ReachConfig:
    iterations: int = 4  # Levenberg–Marquardt steps (the residual is ~0.1 µm after four)
    damping: float = 1e-4  # added to J Jᵀ (m²): keeps near-singular arms from jumping
    max_gap_frames: int = 15  # unstopped runs at most this long are bridged (0.5 s at 30 fps)
    fade_frames: int = 6  # ... longer ones fade the displacement out over this many frames


def reach_columns(device: torch.device | str = "cpu") -> torch.Tensor:
    """(309,) bool: the components of the model vector that belong to REACH_JOINTS."""
    names = [skeleton.JOINT_NAMES[j] for j in skeleton.MODEL_JOINTS]
    cols = torch.zeros(MODEL_DIM, dtype=torch.bool, device=device)
    for name in REACH_JOINTS:
        i = names.index(name)
        cols[6 * i:6 * i + 6] = True
    return cols


def bridge_gaps(values: np.ndarray, known: np.ndarray, max_gap: int, fade: int) -> np.ndarray:
    """(T, D) `values` on the `known` frames, continued over the others: runs of at most
    `max_gap` unknown frames between two known ones are interpolated linearly, other runs fade
    from their known neighbours to zero over `fade` frames."""
    values = np.asarray(values, dtype=np.float64)
    known = np.asarray(known, dtype=bool)
    out = np.where(known[:, None], values, 0.0)
    t = len(known)
    i = 0
    while i < t:
        if known[i]:
            i += 1
            continue
        j = i
        while j < t and not known[j]:
            j += 1
        left = i - 1 if i > 0 else None
        right = j if j < t else None
        n = j - i
        if left is not None and right is not None and n <= max_gap:
            w = np.arange(1, n + 1)[:, None] / (n + 1)
            out[i:j] = (1 - w) * values[left] + w * values[right]
        else:
            k = np.arange(1, n + 1)[:, None]
            if left is not None:
                out[i:j] += values[left] * np.clip(1 - k / (fade + 1), 0.0, 1.0)
            if right is not None:
                out[i:j] += values[right] * np.clip(1 - k[::-1] / (fade + 1), 0.0, 1.0)
        i = j
    return out


def reach_contacts(objective: PhysicsObjective, x: torch.Tensor, targets: FrameTargets,
                   config: ReachConfig | None = None) -> torch.Tensor:
    """(T, 309) model vectors with each stopped frame's playing fingertip on its contact point
    and the displacement carried over the gaps (`bridge_gaps`); other frames keep their pose."""
    config = config or ReachConfig()
    x = x.detach().clone()
    t = x.shape[0]
    stopped = targets.stopped.cpu().numpy()
    if t == 0 or not stopped.any() or config.iterations <= 0:
        return x
    rows = torch.arange(t, device=x.device)
    # Over a gap, the tip of the nearest stopped frame carries the displacement.
    known = np.flatnonzero(stopped)
    frames = np.arange(t)
    after = np.searchsorted(known, frames).clip(0, len(known) - 1)
    before = (after - 1).clip(0)
    nearest = np.where(np.abs(frames - known[before]) <= np.abs(known[after] - frames),
                       known[before], known[after])
    play = targets.playing.cpu().numpy()[nearest]
    tip_row = torch.as_tensor(np.asarray(LEFT_TIPS)[play], device=x.device)
    cols = reach_columns(x.device).to(x.dtype)
    eye = torch.eye(3, dtype=x.dtype, device=x.device)
    goal = moving = None
    for _ in range(config.iterations):
        xr = x.detach().requires_grad_(True)
        fk, _ = objective.fk(xr)
        tip = fk.fingertips[rows, tip_row]
        if goal is None:  # from the unmoved tips
            start = tip.detach()
            shift = bridge_gaps((targets.contact - start).cpu().double().numpy(), stopped,
                                config.max_gap_frames, config.fade_frames)
            goal = start + torch.as_tensor(shift, dtype=start.dtype, device=start.device)
            moving = torch.as_tensor(np.abs(shift).sum(1) > 0, device=x.device)
        residual = (goal - tip).detach() * moving[:, None]
        jac = torch.stack([torch.autograd.grad(tip[:, k].sum(), xr, retain_graph=k < 2)[0]
                           for k in range(3)], 1) * cols  # (T, 3, 309)
        lhs = jac @ jac.transpose(1, 2) + config.damping * eye
        x = x + (jac.transpose(1, 2) @ torch.linalg.solve(lhs, residual[..., None]))[..., 0]
    return x.detach()
