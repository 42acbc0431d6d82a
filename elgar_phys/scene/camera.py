"""A camera that frames the whole performer and the instrument, from the motion itself.

The points to keep in view are every joint of the body over the motion (the top of the head
added above the head joint, which sits at the skull's base), the ten fingertips and the cello's
keypoints (scroll to end pin). A free camera looks at their bounding box's centre from a fixed
direction (in front of the player, a little above) and backs off until each point, padded by a
margin for the body's surface, lies inside the picture's `fill` fraction: the distance is
solved per point from the perspective projection, not guessed from a sphere.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from elgar_phys.motion.file import Motion

# The head joint is at the skull's base; the skull's top is about this far above it
# (skeleton.py's head capsule reaches 0.12 m up plus its 0.085 m radius).
HEAD_TOP_M = 0.21


@dataclass(frozen=True)
class FramingConfig:
    # The view's direction as MuJoCo's free camera has it: azimuth 90 looks along +y, from in
    # front of the player (who faces -y) toward them; elevation below 0 looks down.
    azimuth_deg: float = 90.0
    elevation_deg: float = -8.0
    margin_m: float = 0.06  # the body's surface around its joints
    fill: float = 0.95  # the share of the picture's half-width and half-height the points use
    max_frames: int = 600  # frames the box is taken over (evenly spread over longer motions)


@dataclass(frozen=True)
class CameraView:
    """A free camera: look at `lookat` from `distance` metres, at an azimuth and elevation."""

    lookat: np.ndarray
    distance: float
    azimuth_deg: float
    elevation_deg: float

    def axes(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return view_axes(self.azimuth_deg, self.elevation_deg)

    def apply(self, camera) -> None:
        """Set a `mujoco.MjvCamera` to this view."""
        import mujoco

        camera.type = mujoco.mjtCamera.mjCAMERA_FREE
        camera.lookat[:] = self.lookat
        camera.distance = self.distance
        camera.azimuth = self.azimuth_deg
        camera.elevation = self.elevation_deg


def view_axes(azimuth_deg: float, elevation_deg: float
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(forward, right, up) unit vectors of a free camera (MuJoCo's convention: forward
    = (cos el cos az, cos el sin az, sin el), world z up)."""
    az, el = math.radians(azimuth_deg), math.radians(elevation_deg)
    forward = np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    return forward, right, np.cross(right, forward)


def fit_view(points: np.ndarray, fovy_deg: float, aspect: float,
             config: FramingConfig = FramingConfig()) -> CameraView:
    """The nearest view from `config`'s direction that keeps every (N, 3) point, padded by
    `margin_m`, inside `fill` of a picture of vertical field of view `fovy_deg` and
    width / height `aspect`."""
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    lo, hi = points.min(0), points.max(0)
    centre = (lo + hi) / 2
    forward, right, up = view_axes(config.azimuth_deg, config.elevation_deg)
    rel = points - centre
    x, y, z = rel @ right, rel @ up, rel @ forward
    tan_v = math.tan(math.radians(fovy_deg) / 2) * config.fill
    tan_h = tan_v * aspect
    # A point at depth d = D + z shows at x / d (and y / d) of the picture's half-extent
    # times tan: D >= (|x| + margin) / tan - z for each point, and the nearest such D.
    m = config.margin_m
    needed = np.maximum((np.abs(x) + m) / tan_h, (np.abs(y) + m) / tan_v) - z + m
    return CameraView(centre, float(needed.max()), config.azimuth_deg, config.elevation_deg)


def framing_points(motion: Motion, smplx_model_dir: str | None = None,
                   max_frames: int = FramingConfig.max_frames) -> np.ndarray:
    """(N, 3) world points the picture must hold: joints and fingertips over the motion (at
    most `max_frames` frames, evenly spread), the head's top and the cello's keypoints."""
    import torch

    from elgar_phys.geometry.cello import default_cello
    from elgar_phys.geometry.kinematics import BodyModel
    from elgar_phys.geometry.skeleton import JOINT_INDEX
    from elgar_phys.motion.positions import motion_positions

    frames = np.unique(np.linspace(0, motion.num_frames - 1,
                                   min(motion.num_frames, max_frames)).round().astype(int))
    picked = Motion(poses=motion.poses[frames], trans=motion.trans[frames], betas=motion.betas,
                    fps=motion.fps, gender=motion.gender)
    body = BodyModel.from_betas(motion.betas, smplx_model_dir, dtype=torch.float64)
    _, fk = motion_positions(picked, body)  # at most max_frames frames at once
    joints = fk.joints.numpy()  # (F, 55, 3)
    head = joints[:, JOINT_INDEX["head"]] + np.array([0.0, 0.0, HEAD_TOP_M])
    return np.concatenate([joints.reshape(-1, 3), head, fk.fingertips.numpy().reshape(-1, 3),
                           default_cello().keypoints])


def framing_view(motion: Motion, fovy_deg: float, aspect: float,
                 config: FramingConfig = FramingConfig(),
                 smplx_model_dir: str | None = None) -> CameraView:
    """The view that frames `motion`'s performer and the cello over the whole motion (one
    still camera: the picture does not follow the player around)."""
    return fit_view(framing_points(motion, smplx_model_dir, config.max_frames), fovy_deg,
                    aspect, config)
