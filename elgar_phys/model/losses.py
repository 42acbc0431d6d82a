"""Training losses of ELGAR: simple, geometric (MDM) and interactive contact (HICL, BICL).

    L = l_simple L_simple + l_foot L_foot + l_pos L_pos + l_rotvel L_rotvel + l_posvel L_posvel
        + l_hand L_hand + l_bow L_bow

L_simple is the x0 MSE in normalised space. L_pos compares FK positions of the 55 joints and 10
fingertips, L_posvel their frame-to-frame displacements plus the bow's frog and tip (paper Eq.
posvel), each as the mean over points of the squared norm; L_rotvel compares frame-to-frame
changes of the 6D rotations, L_foot is the predicted foot-joint speed where the ground-truth foot
is still (MDM). The others need positions: x0 and x0_hat are
denormalised, their 6D rotations turned into matrices and posed by the torch FK with the root
orientation and translation of the body configuration (the model does not predict them).
Distances are multiplied by `LossWeights.length_scale` (1/m) before squaring, so that the
position terms are of order one for errors of a tenth of that length. Every term averages over
the frames where it applies (`valid`, and for the contact terms voiced frames with a string),
and is 0 where no frame applies.

HICL (paper Eq. hand): over the left fingertips, d_hat = |fingertip_hat - contact point|, with
the contact point on `contact_string` at `contact_fraction` from the bridge; the note-playing
finger (the ground-truth fingertip nearest the point) is pulled onto it (d_hat^2), the others
keep their ground-truth distance ((d_hat - d)^2). Open-string frames have no note-playing finger.
BICL (paper Eq. bow): the squared distance between the predicted bow line frog->tip and the
activating string, plus (d_hat - d)^2 of the frog's and the tip's distances to that string.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from elgar_phys.core.config import ConfigDict
from elgar_phys.geometry import skeleton
from elgar_phys.geometry.distance import (
    point_segment_offset_torch,
    segment_segment_offset_torch,
    segment_segment_params_torch,
)
from elgar_phys.geometry.kinematics import BodyModel, FKResult
from elgar_phys.geometry.rotations import axis_angle_to_matrix, rot6d_to_matrix
from elgar_phys.model.normalizer import Normalizer

N_LEFT_TIPS = 5  # fingertips 0..4 of the FK are the left hand's
FOOT_JOINTS = tuple(skeleton.JOINT_INDEX[n] for n in ("left_ankle", "right_ankle", "left_foot",
                                                      "right_foot"))
ROT_DIMS = len(skeleton.MODEL_JOINTS) * 6  # 306: the rotation part of the model vector
_EPS_SQ = 1e-12  # m^2 under square roots, so gradients stay finite at zero distance


@dataclass(frozen=True)
class LossWeights(ConfigDict):
    simple: float = 1.0
    foot: float = 1.0
    position: float = 1.0
    rot_vel: float = 1.0
    pos_vel: float = 1.0
    hand: float = 1.0  # HICL
    bow: float = 1.0  # BICL
    # Penetration of x̂0 (elgar_phys.model.penetration), per pair class; 0 leaves a class out
    # (and all 0 skips the primitives altogether).
    pen_hand_cello: float = 0.0
    pen_body_cello: float = 0.0
    pen_bow_cello: float = 0.0
    pen_bow_body: float = 0.0
    pen_fingers_strings: float = 0.0
    pen_floor: float = 0.0
    length_scale: float = 10.0  # 1/m applied to distances before squaring (10: decimetres)
    foot_contact_speed: float = 0.2  # m/s: ground-truth feet slower than this are in contact
    open_fraction: float = 0.999  # contact fractions at or above this are open strings
    fps: float = 30.0


TERMS = ("simple", "foot", "position", "rot_vel", "pos_vel", "hand", "bow")
PENETRATION_TERMS = tuple(f"pen_{c}" for c in ("hand_cello", "body_cello", "bow_cello",
                                               "bow_body", "fingers_strings", "floor"))


# ---------------------------------------------------------------------------------------------
# Differentiable geometry (torch)


def _dot(u: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    return (u * v).sum(-1)


def point_segment_sq_distance(p: torch.Tensor, a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """(...,) squared distance from points p to segments a->b (inputs broadcast, (..., 3)),
    of the geometry's `point_segment_offset_torch` (squared: `_distance` adds its own floor)."""
    gap = point_segment_offset_torch(p, a, b)
    return _dot(gap, gap)


def segment_segment_sq_distance(p0: torch.Tensor, p1: torch.Tensor, q0: torch.Tensor,
                                q1: torch.Tensor) -> torch.Tensor:
    """(...,) squared distance between segments p0->p1 and q0->q1 (the geometry's closed form),
    differentiable through the closest points' parameters too."""
    gap = segment_segment_offset_torch(p0, p1, q0, q1,
                                       segment_segment_params_torch(p0, p1, q0, q1))
    return _dot(gap, gap)


def _distance(sq: torch.Tensor) -> torch.Tensor:
    return (sq + _EPS_SQ).sqrt()


def _masked_mean(values: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Mean of (B, T) values over mask; 0 (still on the graph) where the mask is empty."""
    m = mask.to(values.dtype)
    return (values * m).sum() / m.sum().clamp_min(1.0)


# ---------------------------------------------------------------------------------------------
# The contact losses on positions


def hand_contact_loss(tips_hat: torch.Tensor, tips: torch.Tensor, contact_point: torch.Tensor,
                      active: torch.Tensor, open_string: torch.Tensor) -> torch.Tensor:
    """HICL. tips_hat, tips (B, T, F, 3) predicted / ground-truth left fingertips;
    contact_point (B, T, 3); active (B, T) the indicator I_f0 (and valid); open_string (B, T):
    no note-playing finger. Distances in the caller's units; sums over fingers, mean over
    active frames."""
    p = contact_point[..., None, :]
    d_hat_sq = _dot(tips_hat - p, tips_hat - p)  # (B, T, F)
    d_gt_sq = _dot(tips - p, tips - p)
    note = torch.nn.functional.one_hot(d_gt_sq.argmin(-1), tips.shape[-2]).bool()
    note = note & ~open_string[..., None]
    relation = (_distance(d_hat_sq) - _distance(d_gt_sq)) ** 2
    per_frame = torch.where(note, d_hat_sq, relation).sum(-1)
    return _masked_mean(per_frame, active)


def bow_contact_loss(frog_hat: torch.Tensor, tip_hat: torch.Tensor, frog: torch.Tensor,
                     tip: torch.Tensor, string_nut: torch.Tensor, string_bridge: torch.Tensor,
                     active: torch.Tensor) -> torch.Tensor:
    """BICL. frog/tip (B, T, 3) predicted (_hat) and ground truth; string_nut/bridge (B, T, 3)
    the activating string's ends; active (B, T). Mean over active frames of
    d(bow_hat, string)^2 + sum over frog, tip of (d_hat(p, string) - d(p, string))^2."""
    line_sq = segment_segment_sq_distance(frog_hat, tip_hat, string_nut, string_bridge)
    ends = 0.0
    for p_hat, p in ((frog_hat, frog), (tip_hat, tip)):
        d_hat = _distance(point_segment_sq_distance(p_hat, string_nut, string_bridge))
        d_gt = _distance(point_segment_sq_distance(p, string_nut, string_bridge))
        ends = ends + (d_hat - d_gt) ** 2
    return _masked_mean(line_sq + ends, active)


# ---------------------------------------------------------------------------------------------
# The whole loss


@dataclass
class Posed:
    """FK of a batch of model vectors."""

    rot6d: torch.Tensor  # (B, T, 306) raw 6D rotations
    keypoints: torch.Tensor  # (B, T, 65, 3) 55 joints + 10 fingertips
    frog: torch.Tensor  # (B, T, 3)
    tip: torch.Tensor  # (B, T, 3)
    fk: FKResult | None = None
    bow_dir: torch.Tensor | None = None  # (B, T, 3) as predicted (not unit)

    @property
    def left_tips(self) -> torch.Tensor:
        return self.keypoints[..., skeleton.NUM_JOINTS:skeleton.NUM_JOINTS + N_LEFT_TIPS, :]

    @property
    def feet(self) -> torch.Tensor:
        return self.keypoints[..., list(FOOT_JOINTS), :]

    @property
    def with_bow(self) -> torch.Tensor:
        return torch.cat([self.keypoints, self.frog[..., None, :], self.tip[..., None, :]], -2)


class MotionLosses:
    """All loss terms for (x0_hat, x0) normalised (B, T, 309) and a WindowDataset batch."""

    def __init__(self, normalizer: Normalizer, weights: LossWeights = LossWeights(),
                 body_model: BodyModel | None = None, geom=None,
                 body: skeleton.BodyConfig | None = None):
        from elgar_phys.geometry.cello import default_cello

        self.normalizer = normalizer
        self.weights = weights
        body = body or skeleton.BodyConfig()
        self.body_model = body_model or BodyModel.from_betas(np.asarray(body.betas))
        self.root = axis_angle_to_matrix(torch.as_tensor(body.root_orient, dtype=torch.float64))
        self.trans = torch.as_tensor(body.trans, dtype=torch.float64)
        geom = geom or default_cello()
        self.nut = torch.tensor(np.array(geom.nut), dtype=torch.float64)
        self.bridge = torch.tensor(np.array(geom.bridge), dtype=torch.float64)
        self._fk_cache: dict[tuple, BodyModel] = {}
        self.penetration = None
        if any(getattr(weights, name) > 0 for name in PENETRATION_TERMS):
            from elgar_phys.model.penetration import PenetrationLoss

            self.penetration = PenetrationLoss(self.body_model, geom)

    def _fk_model(self, like: torch.Tensor) -> BodyModel:
        key = (like.device, like.dtype)
        if key not in self._fk_cache:
            self._fk_cache[key] = self.body_model.to(like.dtype, like.device)
        return self._fk_cache[key]

    def pose(self, x_norm: torch.Tensor) -> Posed:
        """Denormalise and pose (B, T, 309) normalised model vectors."""
        x = self.normalizer.denormalize(x_norm)
        lead = x.shape[:-1]
        rot = rot6d_to_matrix(x[..., :ROT_DIMS].reshape(*lead, len(skeleton.MODEL_JOINTS), 6))
        full = torch.eye(3, dtype=x.dtype, device=x.device).expand(*lead, skeleton.NUM_JOINTS, 3,
                                                                   3).clone()
        full[..., 0, :, :] = self.root.to(x)
        full[..., list(skeleton.MODEL_JOINTS), :, :] = rot
        trans = self.trans.to(x).expand(*lead, 3)
        fk = self._fk_model(x)(full, trans, x[..., ROT_DIMS:])
        return Posed(x[..., :ROT_DIMS], torch.cat([fk.joints, fk.fingertips], -2), fk.frog,
                     fk.tip, fk, x[..., ROT_DIMS:])

    def __call__(self, x0_hat: torch.Tensor, x0: torch.Tensor, batch: dict
                 ) -> dict[str, torch.Tensor]:
        w = self.weights
        valid = batch["valid"].to(x0.device).bool()
        pair = valid[:, 1:] & valid[:, :-1]
        scale_sq = w.length_scale ** 2
        out: dict[str, torch.Tensor] = {}
        out["simple"] = _masked_mean(((x0_hat - x0) ** 2).mean(-1), valid)

        pred, gt = self.pose(x0_hat), self.pose(x0.detach())
        out["position"] = scale_sq * _masked_mean(
            _dot(pred.keypoints - gt.keypoints, pred.keypoints - gt.keypoints).mean(-1), valid)
        # MDM: predicted foot velocity where the ground-truth foot is (nearly) still.
        v_feet_gt = gt.feet[:, 1:] - gt.feet[:, :-1]
        v_feet = pred.feet[:, 1:] - pred.feet[:, :-1]
        still = v_feet_gt.norm(dim=-1) < w.foot_contact_speed / w.fps  # (B, T-1, 4)
        foot_sq = (_dot(v_feet, v_feet) * still).sum(-1) / still.sum(-1).clamp_min(1)
        out["foot"] = scale_sq * _masked_mean(foot_sq, pair & still.any(-1))
        d_rot = (pred.rot6d[:, 1:] - pred.rot6d[:, :-1]) - (gt.rot6d[:, 1:] - gt.rot6d[:, :-1])
        out["rot_vel"] = _masked_mean((d_rot ** 2).mean(-1), pair)
        kp_hat, kp = pred.with_bow, gt.with_bow
        d_pos = (kp_hat[:, 1:] - kp_hat[:, :-1]) - (kp[:, 1:] - kp[:, :-1])
        out["pos_vel"] = scale_sq * _masked_mean(_dot(d_pos, d_pos).mean(-1), pair)

        string = batch["contact_string"].to(x0.device).long()
        fraction = batch["contact_fraction"].to(x0.device, x0.dtype)
        active = valid & batch["voiced"].to(x0.device).bool() & (string >= 0)
        s = string.clamp_min(0)
        nut, bridge = self.nut.to(x0)[s], self.bridge.to(x0)[s]
        # CelloGeometry.stop_point's rule, in torch: bridge + fraction (nut - bridge).
        point = bridge + fraction.clamp(0.0, 1.0)[..., None] * (nut - bridge)
        out["hand"] = scale_sq * hand_contact_loss(pred.left_tips, gt.left_tips, point, active,
                                                   fraction >= w.open_fraction)
        out["bow"] = scale_sq * bow_contact_loss(pred.frog, pred.tip, gt.frog, gt.tip, nut,
                                                 bridge, active)
        terms = TERMS
        if self.penetration is not None:
            out.update(self.penetration_terms(pred, string, valid))
            terms = TERMS + PENETRATION_TERMS
        out["total"] = sum(getattr(w, name) * out[name] for name in terms)
        return out

    def penetration_terms(self, pred: Posed, string: torch.Tensor, valid: torch.Tensor
                          ) -> dict[str, torch.Tensor]:
        """The penetration classes of x̂0 over valid frames, in the position terms' units."""
        costs = self.penetration(pred.fk, pred.bow_dir, string)
        scale_sq = self.weights.length_scale ** 2
        return {f"pen_{name}": scale_sq * _masked_mean(cost, valid)
                for name, cost in costs.items()}
