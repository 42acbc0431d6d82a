"""Watch a motion: the interactive MuJoCo viewer, and offscreen rendering to video or PNG."""

from __future__ import annotations

import functools
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from elgar_phys.core import atomic
from elgar_phys.core.log import bar
from elgar_phys.motion.file import Motion
from elgar_phys.scene.camera import FramingConfig, framing_view

# The camera that is not fixed in the scene: it frames the motion's performer and the cello
# (elgar_phys.scene.camera). The scene's own "front" camera is a fixed guess for the default body.
FRAMED_CAMERA = "front"


@dataclass
class RenderConfig:
    camera: str = FRAMED_CAMERA
    smplx_model_dir: str | None = None
    width: int = 1280
    height: int = 720
    crf: int = 20
    # x264's speed preset: on a CPU the encoder shares the cores with the software rasteriser,
    # and "veryfast" leaves it most of them at this quality factor.
    preset: str = "veryfast"
    # Offscreen frames are rasterised in software where there is no GPU. The floor's faint
    # mirror image draws the scene a second time, and capsules tessellated finer than this
    # look the same at video sizes; the anti-aliasing stays (without it the strings and the
    # bow stick break into dashes).
    reflection: bool = False
    capsule_slices: int = 16
    capsule_stacks: int = 8
    framing: FramingConfig = field(default_factory=FramingConfig)


def _posed_frames(motion: Motion, smplx_model_dir: str | None = None):
    from elgar_phys.scene.pose import motion_qpos, scene_model

    model = scene_model(motion.betas, smplx_model_dir)
    return model, motion_qpos(motion, model, smplx_model_dir=smplx_model_dir)


def render_frames(motion: Motion, config: RenderConfig, frames: list[int] | None = None,
                  progress: bool = True):
    """Yield RGB frames (H, W, 3) uint8 of the motion seen from a named camera ("front":
    one that frames this motion's performer and cello, `camera_for`)."""
    import mujoco

    model, qpos = _posed_frames(motion, config.smplx_model_dir)
    camera = camera_for(motion, model, config)
    data = mujoco.MjData(model)
    model.vis.quality.numslices = config.capsule_slices
    model.vis.quality.numstacks = config.capsule_stacks
    renderer = mujoco.Renderer(model, config.height, config.width)
    renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
    renderer.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = int(config.reflection)
    indices = list(range(motion.num_frames)) if frames is None else frames
    try:
        for i in bar(indices, desc="render", unit="frame") if progress else indices:
            data.qpos[:] = qpos[i]
            mujoco.mj_kinematics(model, data)
            mujoco.mj_camlight(model, data)  # cameras are placed here, not in mj_kinematics
            renderer.update_scene(data, camera=camera)
            yield renderer.render()
    finally:
        renderer.close()


def camera_for(motion: Motion, model, config: RenderConfig):
    """What `Renderer.update_scene` takes for `config.camera`: a scene camera's name, or for
    FRAMED_CAMERA a free `MjvCamera` framing the motion (the scene's free-camera field of
    view, the picture's aspect)."""
    import mujoco

    if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, config.camera) < 0:
        names = [model.camera(i).name for i in range(model.ncam)]
        raise ValueError(f"unknown camera '{config.camera}'; choose from {', '.join(names)}")
    if config.camera != FRAMED_CAMERA:
        return config.camera
    camera = mujoco.MjvCamera()
    framing_view(motion, float(model.vis.global_.fovy), config.width / config.height,
                 config.framing, config.smplx_model_dir).apply(camera)
    return camera


def render_png(motion: Motion, out: Path, frame: int, config: RenderConfig) -> Path:
    import imageio.v3 as iio

    image = next(render_frames(motion, config, [frame], progress=False))
    return atomic.write_with(out, lambda tmp: iio.imwrite(tmp, image, extension=".png"))


def _ffmpeg() -> str:
    import imageio_ffmpeg

    return imageio_ffmpeg.get_ffmpeg_exe()


# Containers that take the H.264 stream render_video writes; a still frame goes to .png.
VIDEO_SUFFIXES = (".mp4", ".m4v", ".mov", ".mkv")


def render_video(motion: Motion, out: Path, config: RenderConfig, audio: Path | None = None
                 ) -> Path:
    """Encode H.264 at the motion's frame rate; mux `audio` in (trimmed to the video) if given."""
    import imageio.v2 as imageio

    with tempfile.TemporaryDirectory(dir=out.parent) as tmp, atomic.atomic_path(out) as final:
        silent = Path(tmp) / "video.mp4"
        writer = imageio.get_writer(silent, fps=motion.fps, codec="libx264", quality=None,
                                    ffmpeg_params=["-crf", str(config.crf),
                                                   "-preset", config.preset],
                                    macro_block_size=8, ffmpeg_log_level="error")
        try:
            for image in render_frames(motion, config):
                writer.append_data(image)
        finally:
            writer.close()
        if audio is not None:
            # `file:` and the whitelist: a name such as "concat:..." or "http://..." stays a
            # file name, never a protocol ffmpeg would follow.
            cmd = [_ffmpeg(), "-loglevel", "error", "-y", "-protocol_whitelist", "file",
                   "-i", f"file:{silent.resolve()}", "-protocol_whitelist", "file",
                   "-i", f"file:{Path(audio).resolve()}",
                   "-map", "0:v:0", "-map", "1:a:0", "-c:v", "copy", "-c:a", "aac",
                   "-b:a", "192k", "-shortest", str(final)]
            proc = subprocess.run(cmd, capture_output=True, check=False)
            if proc.returncode != 0:
                reason = proc.stderr.decode("utf-8", "replace").strip().splitlines()
                raise ValueError(f"{audio}: cannot mux the audio into the video "
                                 f"({reason[-1][:160] if reason else 'ffmpeg failed'})")
        else:
            shutil.move(silent, final)
    return out


class _Playback:
    """Key handling of the viewer: space pauses, right/left arrows step while paused."""

    SPACE, RIGHT, LEFT = 32, 262, 263

    def __init__(self) -> None:
        self.paused = False
        self.step = 0

    def key(self, keycode: int) -> None:
        if keycode == self.SPACE:
            self.paused = not self.paused
        elif keycode == self.RIGHT:
            self.step += 1
        elif keycode == self.LEFT:
            self.step -= 1


@functools.lru_cache(maxsize=1)
def _playback_modules():
    """(sounddevice, soundfile), or None after one warning: the viewer restarts the audio on
    every loop and resume, and the warning is said once."""
    try:
        import sounddevice as sd
        import soundfile as sf
    except ImportError:
        print("warning: audio playback needs `pip install sounddevice`; playing silently",
              file=sys.stderr)
        return None
    return sd, sf


def _start_audio(audio: Path | None, offset_s: float):
    if audio is None:
        return None
    modules = _playback_modules()
    if modules is None:
        return None
    sd, sf = modules
    samples, sr = sf.read(str(audio), dtype="float32", always_2d=True)
    sd.play(samples[int(offset_s * sr):], sr)
    return sd


def view(motion: Motion, audio: Path | None = None, loop: bool = True,
         smplx_model_dir: str | None = None) -> None:
    """Play the motion in real time in MuJoCo's passive viewer (space: pause; arrows: step)."""
    import mujoco
    import mujoco.viewer

    model, qpos = _posed_frames(motion, smplx_model_dir)
    data = mujoco.MjData(model)
    playback = _Playback()
    frame = 0
    # The window's first picture frames the performer and the cello; the mouse moves on
    # from there. The window's shape is not known before it opens: a 16:9 guess.
    view_at_start = framing_view(motion, float(model.vis.global_.fovy), 16 / 9,
                                 smplx_model_dir=smplx_model_dir)
    with mujoco.viewer.launch_passive(model, data, key_callback=playback.key) as handle:
        with handle.lock():
            view_at_start.apply(handle.cam)
        player = _start_audio(audio, 0.0)
        start = time.perf_counter()
        while handle.is_running():
            if playback.paused:
                if player is not None:
                    player.stop()
                    player = None
                frame = int(np.clip(frame + playback.step, 0, motion.num_frames - 1))
                playback.step = 0
                start = time.perf_counter() - frame / motion.fps
            else:
                if player is None and audio is not None:
                    player = _start_audio(audio, frame / motion.fps)
                frame = int((time.perf_counter() - start) * motion.fps)
                if frame >= motion.num_frames:
                    if not loop:
                        break
                    frame, start = 0, time.perf_counter()
                    player = _start_audio(audio, 0.0)
            data.qpos[:] = qpos[frame]
            mujoco.mj_kinematics(model, data)
            mujoco.mj_camlight(model, data)
            handle.sync()
            time.sleep(max(0.0, 1.0 / (2 * motion.fps)))
