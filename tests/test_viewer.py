"""Offscreen rendering: a PNG still and an mp4 with the audio muxed in (EGL or OSMesa)."""

import subprocess

import numpy as np
import pytest
import soundfile as sf

from elgar_phys.cli import main
from elgar_phys.geometry.skeleton import BodyConfig
from elgar_phys.motion.file import Motion, save_motion


@pytest.fixture(scope="module")
def backend():
    from elgar_phys.scene.offscreen import RenderingUnavailable, select_offscreen_backend

    try:
        return select_offscreen_backend()
    except RenderingUnavailable as err:
        pytest.skip(str(err))


def _motion(tmp_path, t=6):
    body = BodyConfig()
    poses = np.zeros((t, 165))
    poses[:, :3] = body.root_orient
    m = Motion(poses=poses, trans=np.tile(body.trans, (t, 1)), betas=np.asarray(body.betas),
               bow_dir=np.tile([1.0, 0.0, 0.0], (t, 1)))
    return save_motion(m, tmp_path / "m.npz")


def test_png_still(tmp_path, backend):
    import imageio.v3 as iio

    out = tmp_path / "still.png"
    assert main(["render", str(_motion(tmp_path)), "-o", str(out), "--frame", "2",
                 "--width", "320", "--height", "180", "--camera", "front"]) == 0
    image = iio.imread(out)
    assert image.shape == (180, 320, 3) and image.std() > 5  # not a blank frame


def test_mp4_with_audio(tmp_path, backend):
    import imageio_ffmpeg

    audio = tmp_path / "a.wav"
    sf.write(audio, 0.1 * np.sin(np.arange(8000) * 2 * np.pi * 220 / 16000), 16000)
    out = tmp_path / "clip.mp4"
    assert main(["render", str(_motion(tmp_path)), "-o", str(out), "--audio", str(audio),
                 "--width", "160", "--height", "96"]) == 0
    frames, _ = imageio_ffmpeg.count_frames_and_secs(str(out))
    assert frames == 6
    probe = subprocess.run([imageio_ffmpeg.get_ffmpeg_exe(), "-i", str(out)],
                           capture_output=True, text=True)
    assert "Audio: aac" in probe.stderr


def test_unknown_camera_is_a_usage_error(tmp_path, backend, capsys):
    code = main(["render", str(_motion(tmp_path)), "-o", str(tmp_path / "x.png"),
                 "--camera", "nowhere"])
    assert code == 2 and "unknown camera" in capsys.readouterr().err
    assert not (tmp_path / "x.png").exists()


def test_viewer_keys():
    from elgar_phys.render.viewer import _Playback

    p = _Playback()
    p.key(_Playback.SPACE)
    p.key(_Playback.RIGHT)
    p.key(_Playback.RIGHT)
    p.key(_Playback.LEFT)
    assert p.paused and p.step == 1


def test_missing_sounddevice_is_said_once(monkeypatch, capsys, tmp_path):
    import builtins

    from elgar_phys.render import viewer

    real_import = builtins.__import__

    def no_sounddevice(name, *args, **kwargs):
        if name == "sounddevice":
            raise ImportError("no sounddevice")
        return real_import(name, *args, **kwargs)

    viewer._playback_modules.cache_clear()
    monkeypatch.setattr(builtins, "__import__", no_sounddevice)
    for _ in range(5):  # every loop and resume restarts the audio
        assert viewer._start_audio(tmp_path / "a.wav", 0.0) is None
    viewer._playback_modules.cache_clear()
    err = capsys.readouterr().err
    assert err.count("pip install sounddevice") == 1
