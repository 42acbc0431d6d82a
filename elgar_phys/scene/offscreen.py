"""Choose MuJoCo's offscreen GL backend before mujoco is imported: EGL, else OSMesa."""

from __future__ import annotations

import os
import subprocess
import sys

_PROBE = (
    "import mujoco; m = mujoco.MjModel.from_xml_string('<mujoco/>'); "
    "r = mujoco.Renderer(m, 8, 8); r.render()"
)


class RenderingUnavailable(RuntimeError):
    pass


def select_offscreen_backend() -> str:
    """Set MUJOCO_GL to a backend that works here (probed in a subprocess) and return it."""
    if "mujoco" in sys.modules and os.environ.get("MUJOCO_GL"):
        return os.environ["MUJOCO_GL"]
    candidates = [os.environ["MUJOCO_GL"]] if os.environ.get("MUJOCO_GL") else ["egl", "osmesa"]
    for backend in candidates:
        env = dict(os.environ, MUJOCO_GL=backend)
        if backend == "osmesa":
            env.setdefault("PYOPENGL_PLATFORM", "osmesa")
        probe = subprocess.run([sys.executable, "-c", _PROBE], env=env, capture_output=True,
                               timeout=60)
        if probe.returncode == 0:
            os.environ["MUJOCO_GL"] = backend
            if backend == "osmesa":
                os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")
            return backend
    raise RenderingUnavailable(
        "no offscreen OpenGL: install EGL (Debian: libegl1 and a GPU driver or libegl-mesa0) "
        "or OSMesa (Debian: libosmesa6), or set MUJOCO_GL"
    )
