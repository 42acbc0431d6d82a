"""The web view in headless Chromium: it loads offline from disk, plays (the frame counter
moves, with the audio's clock), pauses, and a still shows the performer and the cello.

`ELGAR_SCREENSHOT=docs/export_web.png` also writes the still there (the one in the docs)."""

from __future__ import annotations

import os
import shutil
import time
from pathlib import Path

import numpy as np
import pytest
from headless_chromium import Chromium, chromium_path

from elgar_phys.export import ExportError, ExportOptions, write_export
from elgar_phys.motion.file import Motion, demo_motion_path, load_motion

pytest.importorskip("pygltflib")
html = pytest.importorskip("elgar_phys.export.html")

DEMO_AUDIO = Path(__file__).resolve().parents[1] / "elgar_phys" / "data" / "demo_scale.wav"
BACKGROUND = np.array([0x2B, 0x30, 0x38])

needs_browser = pytest.mark.skipif(
    chromium_path() is None or not html.web_assets_present(),
    reason="needs chromium and three.js (scripts/fetch_web_assets.sh)")


def long_demo(seconds: float = 8.0) -> Motion:
    """The demo performance played back and forth, long enough not to loop during the test."""
    demo = load_motion(demo_motion_path())
    idx = np.arange(int(seconds * demo.fps))
    idx = np.abs((idx + demo.num_frames - 1) % (2 * demo.num_frames - 2) - demo.num_frames + 1)
    return Motion(poses=demo.poses[idx], trans=demo.trans[idx], betas=demo.betas, fps=demo.fps,
                  bow_dir=demo.bow_dir[idx])


@pytest.fixture(scope="module")
def page(tmp_path_factory) -> Path:
    """The demo played back and forth for 8 s, with the demo recording."""
    return write_export(long_demo(), tmp_path_factory.mktemp("web") / "view.html",
                        ExportOptions(audio=DEMO_AUDIO))


@pytest.fixture(scope="module")
def browser():
    with Chromium(800, 540) as b:
        yield b


@needs_browser
def test_page_plays_and_pauses(page, browser):
    module = page.read_text().split('<script type="module">')[1].split("</script>")[0]
    assert "https://" not in module and "http://" not in module
    browser.open(page.as_uri() + "#play")
    browser.wait_for("document.body.dataset.ready === '1'")
    first = browser.evaluate("window.__elgarFrame")
    time.sleep(1.0)
    second = browser.evaluate("window.__elgarFrame")
    assert second > first, (first, second)
    assert browser.evaluate("!document.getElementById('audio').paused")
    browser.evaluate("document.getElementById('play').click()")  # pause
    time.sleep(0.2)
    held = browser.evaluate("window.__elgarFrame")
    time.sleep(0.6)
    assert browser.evaluate("window.__elgarFrame") == held
    assert browser.evaluate("document.getElementById('play').textContent") == "Play"


@needs_browser
def test_still_shows_performer_and_cello(page, browser, tmp_path):
    from PIL import Image

    browser.open(page.as_uri() + "#t=0.6")
    browser.wait_for("document.body.dataset.ready === '1'")
    browser.wait_for("window.__elgarFrame === 18")
    time.sleep(0.3)
    shot = browser.screenshot(tmp_path / "still.png")
    img = np.asarray(Image.open(shot).convert("RGB")).astype(int)
    h, w, _ = img.shape
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    orange = (r > 140) & (r - g > 40) & (g - b > 20)  # the spruce body
    skin = (r > 170) & (g > 120) & (b > 95) & (r - b > 35) & (r - b < 110)  # head, hands
    cloth = (np.abs(img - BACKGROUND).sum(-1) > 12) & (b > r) & (r < 90)  # the body's cloth
    centre = (slice(h // 4, 7 * h // 8), slice(w // 3, 2 * w // 3))
    upper = (slice(0, h // 2), slice(w // 4, 3 * w // 4))
    assert orange[centre].mean() > 0.08  # the cello fills the middle
    assert skin[upper].mean() > 0.008  # head and hands above it
    assert cloth[upper].mean() > 0.03  # the torso and arms
    # Framed: the top rows and the sides above the floor grid are background (nothing cut).
    edge = np.concatenate([img[:8].reshape(-1, 3), img[: h // 2, :8].reshape(-1, 3),
                           img[: h // 2, -8:].reshape(-1, 3)])
    assert (np.abs(edge - BACKGROUND).sum(-1) < 30).mean() > 0.99
    if target := os.environ.get("ELGAR_SCREENSHOT"):
        shutil.copyfile(shot, target)


def test_page_is_self_contained_without_network(tmp_path):
    if not html.web_assets_present():
        with pytest.raises(ExportError, match="three.js"):
            write_export(load_motion(demo_motion_path()), tmp_path / "x.html")
        assert not (tmp_path / "x.html").exists()
        return
    page = write_export(load_motion(demo_motion_path()), tmp_path / "x.html",
                        ExportOptions(audio=DEMO_AUDIO))
    text = page.read_text()
    assert text.count("data:text/javascript;base64,") == len(html.MODULES)
    assert "data:audio/wav;base64," in text
    assert "src=\"http" not in text and "import(" not in text


def test_bad_audio_writes_nothing(tmp_path):
    (tmp_path / "a.xyz").write_bytes(b"x")
    for audio in (tmp_path / "missing.wav", tmp_path / "a.xyz"):
        with pytest.raises(ExportError):
            write_export(load_motion(demo_motion_path()), tmp_path / "x.html",
                         ExportOptions(audio=audio))
    assert not (tmp_path / "x.html").exists()


@needs_browser
def test_page_camera_is_the_projects_framing(page, browser):
    """The page's own fit (over the hull of the points) puts the camera where
    `framing.fit_view` does for the page's aspect, over every point."""
    from elgar_phys.export.posing import Z_UP_TO_Y_UP
    from elgar_phys.scene.camera import FramingConfig, fit_view, framing_points, view_axes

    browser.open(page.as_uri())
    browser.wait_for("document.body.dataset.ready === '1'")
    seen = browser.evaluate("window.__elgarView")
    config = FramingConfig()
    view = fit_view(framing_points(long_demo(), max_frames=config.max_frames), html.FOV_DEG,
                    seen["aspect"], config)
    forward = view_axes(config.azimuth_deg, config.elevation_deg)[0]
    expected = Z_UP_TO_Y_UP @ (view.lookat - view.distance * forward)
    assert np.abs(np.array(seen["target"]) - Z_UP_TO_Y_UP @ view.lookat).max() < 1e-3
    assert np.abs(np.array(seen["position"]) - expected).max() < 1e-3
