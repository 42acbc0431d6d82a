"""The default camera frames the whole performer and the cello, computed from the motion."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from test_viewer import backend  # noqa: F401 (the offscreen GL fixture)

from elgar_phys.geometry.cello import KP_END_PIN, KP_SCROLL_TOP, default_cello
from elgar_phys.geometry.skeleton import JOINT_INDEX
from elgar_phys.motion.file import load_motion
from elgar_phys.pipeline.generate import package_data
from elgar_phys.scene.camera import FramingConfig, fit_view, framing_points, view_axes

W, H = 320, 180


def _demo():
    return load_motion(package_data("demo_scale.npz"))


def _moved(motion, shift=(0.3, 0.3, 0.45)):
    """The performer lifted and moved beside the cello: the scene's fixed camera loses the
    head."""
    return replace(motion, trans=motion.trans + np.asarray(shift))


def test_the_fitted_view_holds_every_point_with_its_margin():
    rng = np.random.default_rng(0)
    points = rng.uniform([-0.5, -0.3, 0.0], [0.6, 1.2, 1.6], (200, 3))
    cfg = FramingConfig(fill=0.8, margin_m=0.05)
    view = fit_view(points, fovy_deg=45.0, aspect=16 / 9, config=cfg)
    forward, right, up = view_axes(view.azimuth_deg, view.elevation_deg)
    eye = view.lookat - view.distance * forward
    rel = points - eye
    depth = rel @ forward
    tan_v = np.tan(np.radians(22.5))
    sx = np.abs(rel @ right) / depth / (tan_v * 16 / 9)
    sy = np.abs(rel @ up) / depth / tan_v
    assert np.all(depth > 0)
    assert max(sx.max(), sy.max()) <= cfg.fill + 1e-9
    # The nearest such view: some point touches the picture's edge (up to the margin).
    closer = fit_view(points, 45.0, 16 / 9, replace(cfg, margin_m=0.0))
    assert closer.distance < view.distance


def _project(gl_camera, points: np.ndarray) -> np.ndarray:
    """(N, 2) pixel coordinates (x right, y down) through MuJoCo's own OpenGL camera."""
    pos, forward, up = (np.asarray(gl_camera.pos), np.asarray(gl_camera.forward),
                        np.asarray(gl_camera.up))
    right = np.cross(forward, up)
    rel = points - pos
    depth = rel @ forward
    half_h = gl_camera.frustum_top / gl_camera.frustum_near
    half_w = gl_camera.frustum_width / gl_camera.frustum_near or half_h * W / H
    u = (rel @ right) / depth / half_w  # -1..1 across the picture
    v = (rel @ up) / depth / half_h
    assert np.all(depth > 0)
    return np.stack([(u + 1) / 2 * W, (1 - v) / 2 * H], axis=1)


def _landmarks(motion, frame: int) -> dict[str, np.ndarray]:
    from elgar_phys.motion.positions import motion_positions

    joints = motion_positions(motion.slice(frame, frame + 1))[1].joints.numpy()[0]
    keypoints = default_cello().keypoints
    return {"head": joints[JOINT_INDEX["head"]] + [0.0, 0.0, 0.15],
            "left_wrist": joints[JOINT_INDEX["left_wrist"]],
            "right_wrist": joints[JOINT_INDEX["right_wrist"]],
            "scroll": keypoints[KP_SCROLL_TOP], "end_pin": keypoints[KP_END_PIN]}


@pytest.mark.usefixtures("backend")
@pytest.mark.parametrize("moved", [False, True])
def test_front_render_shows_head_both_wrists_scroll_and_end_pin(moved):
    import mujoco

    from elgar_phys.render.viewer import RenderConfig, _posed_frames, camera_for

    motion = _moved(_demo()) if moved else _demo()
    frame = motion.num_frames // 2
    config = RenderConfig(camera="front", width=W, height=H)
    model, qpos = _posed_frames(motion)
    camera = camera_for(motion, model, config)
    assert isinstance(camera, mujoco.MjvCamera)
    data = mujoco.MjData(model)
    data.qpos[:] = qpos[frame]
    mujoco.mj_kinematics(model, data)
    mujoco.mj_camlight(model, data)
    landmarks = np.stack(list(_landmarks(motion, frame).values()))
    with mujoco.Renderer(model, H, W) as renderer:
        renderer.update_scene(data, camera=camera)
        image = renderer.render()
        pixels = _project(renderer.scene.camera[0], landmarks)
        renderer.update_scene(data, camera="front")  # the scene's fixed camera of that name
        fixed = _project(renderer.scene.camera[0], landmarks)
    assert image.shape == (H, W, 3) and image.std() > 5
    inside = (pixels[:, 0] >= 0) & (pixels[:, 0] < W) & (pixels[:, 1] >= 0) & (pixels[:, 1] < H)
    assert inside.all(), dict(zip(_landmarks(motion, frame), pixels.round(), strict=True))
    # Framed, not lost in the distance: the landmarks span a good part of the picture.
    assert np.ptp(pixels[:, 1]) > 0.5 * H
    if moved:  # what a fixed guess gives: the head above the picture
        assert fixed[0, 1] < 0


def test_the_framing_follows_the_motion():
    still = framing_points(_demo())
    moved = framing_points(_moved(_demo()))
    assert np.allclose(moved[-11:], default_cello().keypoints)  # the cello stays put
    assert moved[:, 0].max() > still[:, 0].max() + 0.3


def test_the_viewer_opens_on_the_framing_view(monkeypatch):
    """The interactive viewer's first picture is the fitted one (the window itself is not
    opened here: the launcher is replaced by a stand-in that stops at once)."""
    import contextlib

    import mujoco
    import mujoco.viewer

    from elgar_phys.render import viewer
    from elgar_phys.scene.camera import framing_view

    seen = {}

    class Window:
        cam = mujoco.MjvCamera()

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            return False

        def lock(self):
            return contextlib.nullcontext()

        def is_running(self):
            seen.update(type=self.cam.type, lookat=self.cam.lookat.copy(),
                        distance=self.cam.distance)
            return False

    monkeypatch.setattr(mujoco.viewer, "launch_passive", lambda *a, **k: Window())
    motion = _moved(_demo())
    viewer.view(motion, loop=False)
    model, _ = viewer._posed_frames(motion)
    expected = framing_view(motion, float(model.vis.global_.fovy), 16 / 9)
    assert seen["type"] == mujoco.mjtCamera.mjCAMERA_FREE
    assert np.allclose(seen["lookat"], expected.lookat) and seen["distance"] == expected.distance
