"""The one definition of each distance between points, segments and capsules.

numpy throughout, and the point–segment distance also in torch (`*_torch`), differentiable, for
the costs of the IK solves, the physics objective and the training losses.
"""

from __future__ import annotations

import numpy as np
import torch

_EPS = 1e-12


def _dot(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    return np.sum(u * v, axis=-1)


def _safe_div(num: np.ndarray, den: np.ndarray) -> np.ndarray:
    """num / den, and 0 where den is (numerically) zero."""
    ok = np.abs(den) > _EPS
    return np.where(ok, num / np.where(ok, den, 1.0), 0.0)


def point_segment_param(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(...,) parameter u in [0, 1] of the point of segment a→b closest to p (0 if a == b)."""
    p, a, b = (np.asarray(x, dtype=np.float64) for x in (p, a, b))
    ab = b - a
    return np.clip(_safe_div(_dot(p - a, ab), _dot(ab, ab)), 0.0, 1.0)


def point_segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(...,) Euclidean distance from points p to segments a→b; inputs broadcast, (..., 3)."""
    p, a, b = (np.asarray(x, dtype=np.float64) for x in (p, a, b))
    u = point_segment_param(p, a, b)
    return np.linalg.norm(p - (a + u[..., None] * (b - a)), axis=-1)


def segment_segment_params(p0: np.ndarray, p1: np.ndarray, q0: np.ndarray,
                           q1: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Parameters (s, t) in [0, 1] of the closest points p0 + s(p1−p0) and q0 + t(q1−q0).

    Closed form (Ericson, Real-Time Collision Detection, 5.1.9), vectorised; parallel segments
    and segments of zero length are handled (any minimising pair is returned).
    """
    p0, p1, q0, q1 = (np.asarray(x, dtype=np.float64) for x in (p0, p1, q0, q1))
    d1, d2, r = p1 - p0, q1 - q0, p0 - q0
    a, e = _dot(d1, d1), _dot(d2, d2)
    b, c, f = _dot(d1, d2), _dot(d1, r), _dot(d2, r)
    p_point, q_point = a <= _EPS, e <= _EPS
    denom = a * e - b * b
    parallel = denom <= 1e-12 * np.maximum(a * e, _EPS)
    # General case: closest points of the infinite lines, s clamped, then t from s.
    s = np.where(parallel, 0.0, np.clip(_safe_div(b * f - c * e, denom), 0.0, 1.0))
    t = _safe_div(b * s + f, e)
    # t outside [0, 1]: clamp it and recompute s for the clamped t.
    s = np.where(t < 0.0, np.clip(_safe_div(-c, a), 0.0, 1.0), s)
    s = np.where(t > 1.0, np.clip(_safe_div(b - c, a), 0.0, 1.0), s)
    t = np.clip(t, 0.0, 1.0)
    # Degenerate segments (points).
    s = np.where(p_point, 0.0, np.where(q_point, np.clip(_safe_div(-c, a), 0.0, 1.0), s))
    t = np.where(q_point, 0.0, np.where(p_point, np.clip(_safe_div(f, e), 0.0, 1.0), t))
    return s, t


def segment_segment_distance(p0: np.ndarray, p1: np.ndarray, q0: np.ndarray,
                             q1: np.ndarray) -> np.ndarray:
    """(...,) shortest Euclidean distance between segments p0→p1 and q0→q1, (..., 3) each."""
    p0, p1, q0, q1 = (np.asarray(x, dtype=np.float64) for x in (p0, p1, q0, q1))
    s, t = segment_segment_params(p0, p1, q0, q1)
    cp = p0 + s[..., None] * (p1 - p0)
    cq = q0 + t[..., None] * (q1 - q0)
    return np.linalg.norm(cp - cq, axis=-1)


# ---- torch -----------------------------------------------------------------------------------


def point_segment_param_torch(p: torch.Tensor, a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """(...,) `point_segment_param` in torch: u in [0, 1] of the point of segment a→b nearest
    p, inputs (..., 3) broadcast; 0 where a == b."""
    d = b - a
    return (((p - a) * d).sum(-1) / (d * d).sum(-1).clamp_min(_EPS)).clamp(0.0, 1.0)


def point_segment_offset_torch(p: torch.Tensor, a: torch.Tensor, b: torch.Tensor
                               ) -> torch.Tensor:
    """(..., 3) p minus its nearest point on segment a→b (broadcast): callers that need a
    gradient-safe norm or the squared distance take it from here."""
    return p - a - point_segment_param_torch(p, a, b)[..., None] * (b - a)


def point_segment_distance_torch(p: torch.Tensor, a: torch.Tensor, b: torch.Tensor
                                 ) -> torch.Tensor:
    """(...,) `point_segment_distance` in torch: distance of points p to segments a→b, inputs
    (..., 3) broadcast; differentiable (torch's norm has a zero gradient at zero distance)."""
    return point_segment_offset_torch(p, a, b).norm(dim=-1)


def segment_segment_params_torch(p0: torch.Tensor, p1: torch.Tensor, q0: torch.Tensor,
                                 q1: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(s, t) in [0, 1] of the closest points p0 + s (p1 − p0) and q0 + t (q1 − q0): the closed
    form of `segment_segment_params` (Ericson, Real-Time Collision Detection, 5.1.9) in torch,
    inputs (..., 3) broadcast. Callers choose whether gradients flow through (s, t)."""
    p0, p1, q0, q1 = torch.broadcast_tensors(p0, p1, q0, q1)
    d1, d2, r = p1 - p0, q1 - q0, p0 - q0
    a, e = (d1 * d1).sum(-1).clamp_min(_EPS), (d2 * d2).sum(-1).clamp_min(_EPS)
    b, c, f = (d1 * d2).sum(-1), (d1 * r).sum(-1), (d2 * r).sum(-1)
    denom = a * e - b * b
    s = torch.where(denom > 1e-12 * a * e, (b * f - c * e) / denom.clamp_min(_EPS),
                    torch.zeros_like(a)).clamp(0.0, 1.0)
    t = (b * s + f) / e
    s = torch.where(t < 0.0, (-c / a).clamp(0.0, 1.0),
                    torch.where(t > 1.0, ((b - c) / a).clamp(0.0, 1.0), s))
    return s, t.clamp(0.0, 1.0)


def segment_segment_offset_torch(p0: torch.Tensor, p1: torch.Tensor, q0: torch.Tensor,
                                 q1: torch.Tensor, params: tuple[torch.Tensor, torch.Tensor]
                                 ) -> torch.Tensor:
    """(..., 3) from the closest point on q0→q1 to that on p0→p1, at `params` (s, t) from
    `segment_segment_params_torch`."""
    s, t = params
    return p0 + s[..., None] * (p1 - p0) - q0 - t[..., None] * (q1 - q0)
