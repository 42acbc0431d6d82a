"""Penetration losses of the denoiser's x̂0: the check's pair classes as training terms.

The check and refinement measure the cello with warp's exact mesh SDF on an active set chosen on
the CPU. Training needs every frame of every batch at every step, on machines where warp may be
absent, so the cello here is its grid SDF (`elgar_phys.physics.grid_sdf`, the one the synthetic
performer solves against): trilinear in torch, differentiable, on any device, and fine-sampled
in the band around the surface where contacts happen. Capsules, palm boxes and the bow come from
the one primitive layout (`elgar_phys.scene.primitives`), segment distances from
`elgar_phys.physics.objective`. Each class is the frame mean of the summed squared violations of
clearance ≥ margin, in the losses' length scale.

The seat is not a training term: its geometry belongs to the MuJoCo scene, and the model does not
move the pelvis (root translation and orientation are fixed).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from elgar_phys.geometry.cello import CelloGeometry, default_cello
from elgar_phys.geometry.kinematics import BodyModel, FKResult
from elgar_phys.physics.objective import segment_distance
from elgar_phys.scene.primitives import pose_primitives, primitive_layout

CLASSES = ("hand_cello", "body_cello", "bow_cello", "bow_body", "fingers_strings", "floor")
RIGHT_HAND_HOLDS = ("right_index", "right_middle", "right_ring", "right_pinky", "right_thumb")


@dataclass(frozen=True)
class PenetrationConfig:
    """Clearances and sampling of the penetration losses (metres)."""

    margin_m: float = 0.0015  # the objective's collision margin
    floor_margin_m: float = 0.0003
    floor_z_m: float = 0.0
    capsule_samples: int = 9  # points along each capsule axis queried in the grid


class PenetrationLoss:
    """Per-class penetration costs of posed motions (B, T) against the cello, strings, floor
    and the performer's own body (for the bow)."""

    def __init__(self, body_model: BodyModel, geom: CelloGeometry | None = None,
                 config: PenetrationConfig = PenetrationConfig(), grid=None):
        from elgar_phys.physics.grid_sdf import GridSDF

        self.config = config
        self.geom = geom or default_cello()
        self.layout = primitive_layout(body_model)
        self.grid = grid if grid is not None else GridSDF.cached()
        lay = self.layout
        self.hand = lay.capsules(groups=("hand",))
        self.rest = lay.capsules(groups=("torso", "arm", "leg", "foot", "head"))
        self.holder = lay.capsules(exclude=RIGHT_HAND_HOLDS)
        self.fingers = lay.capsules(groups=("hand",), side="left")
        self.feet = lay.capsules(groups=("foot",))
        self._consts: dict[tuple, dict[str, torch.Tensor]] = {}

    def _on(self, like: torch.Tensor) -> dict[str, torch.Tensor]:
        key = (like.device, like.dtype)
        if key not in self._consts:
            t = dict(dtype=like.dtype, device=like.device)
            g = self.geom
            self._consts[key] = {
                "radius": torch.as_tensor(self.layout.capsule_radius, **t),
                "bow_radius": torch.as_tensor(self.layout.bow_radius, **t),
                "nut": torch.as_tensor(np.array(g.nut), **t),
                "bridge": torch.as_tensor(np.array(g.bridge), **t),
                "string_radius": torch.as_tensor(np.array(g.string_radius), **t),
                "u": torch.linspace(0.0, 1.0, self.config.capsule_samples, **t),
            }
            self._consts[key]["grid"] = self.grid.to(like.device, torch.float32)
        return self._consts[key]

    def _grid_violation(self, a: torch.Tensor, b: torch.Tensor, radius: torch.Tensor,
                        c: dict) -> torch.Tensor:
        """(…,) summed squared violation of capsules a→b (…, K, 3) against the cello."""
        u = c["u"]
        p = a[..., None, :] + u[:, None] * (b - a)[..., None, :]  # (…, K, S, 3)
        d = c["grid"](p).to(a.dtype) - radius[:, None]
        return (torch.relu(self.config.margin_m - d) ** 2).sum((-1, -2))

    def __call__(self, fk: FKResult, bow_dir: torch.Tensor, string: torch.Tensor
                 ) -> dict[str, torch.Tensor]:
        """Per-frame costs (B, T) in m² of every class; `string` (B, T) the played string
        (-1 none) whose contact the left fingers may make."""
        cfg, lay = self.config, self.layout
        lead = fk.joints.shape[:-2]
        posed = pose_primitives(fk, lay, bow_dir, np.array(self.geom.bow_stick_side))
        a, b = posed.capsule_a, posed.capsule_b
        c = self._on(a)
        r = c["radius"]
        out: dict[str, torch.Tensor] = {}
        palms = posed.palm_points.reshape(*lead, -1, 3)
        out["hand_cello"] = (self._grid_violation(a[..., self.hand, :], b[..., self.hand, :],
                                                  r[self.hand], c)
                             + (torch.relu(cfg.margin_m - c["grid"](palms).to(a.dtype)) ** 2)
                             .sum(-1))
        out["body_cello"] = self._grid_violation(a[..., self.rest, :], b[..., self.rest, :],
                                                 r[self.rest], c)
        br = c["bow_radius"]
        out["bow_cello"] = self._grid_violation(posed.bow_a, posed.bow_b, br, c)
        h = self.holder
        clear = (segment_distance(posed.bow_a[..., :, None, :], posed.bow_b[..., :, None, :],
                                  a[..., None, h, :], b[..., None, h, :])
                 - br[:, None] - r[h])
        out["bow_body"] = (torch.relu(cfg.margin_m - clear) ** 2).sum((-1, -2))
        f = self.fingers
        clear = (segment_distance(a[..., f, None, :], b[..., f, None, :], c["bridge"],
                                  c["nut"]) - r[f, None] - c["string_radius"])  # (…, F, 4)
        other = torch.nn.functional.one_hot(string.clamp_min(0), 4).bool()
        other = ~(other & (string >= 0)[..., None])
        out["fingers_strings"] = ((torch.relu(cfg.margin_m - clear) ** 2)
                                  * other[..., None, :]).sum((-1, -2))
        ft = self.feet
        low = (torch.minimum(a[..., ft, 2], b[..., ft, 2]) - r[ft] - cfg.floor_z_m
               - cfg.floor_margin_m)
        out["floor"] = (torch.relu(-low) ** 2).sum(-1)
        return out
