"""A self-contained web page that plays the motion (and the recording) in a browser.

The page holds everything it needs: three.js (its ES modules as data URLs in an import map),
the motion as a GLB (`export.gltf`, with the capsule body so the performer is visible) and the
audio, both base64. It opens from disk with no network. three.js is fetched at build time by
`scripts/fetch_web_assets.sh` into `elgar_phys/data/web/` (MIT, its licence beside it).

The motion's clock is the audio's when it plays, else the page's; it loops. URL fragments:
`#play` starts playing on load (motion only where the browser refuses to start sound
unasked), `#t=SECONDS` shows that instant paused. The page publishes the shown frame as
`window.__elgarFrame` and `<body data-frame>`, `data-ready="1"` once the motion is loaded, and
the initial camera as `window.__elgarView`.
"""

from __future__ import annotations

import base64
import json
import re
from dataclasses import replace
from html import escape
from importlib import resources
from pathlib import Path

import numpy as np
from scipy.spatial import ConvexHull, QhullError

from elgar_phys.core import atomic
from elgar_phys.export import ExportError, ExportOptions
from elgar_phys.export.gltf import build_gltf, glb_bytes
from elgar_phys.export.posing import Z_UP_TO_Y_UP
from elgar_phys.motion.file import Motion
from elgar_phys.scene.camera import FramingConfig, framing_points, view_axes

THREE_VERSION = "0.160.1"
# import-map specifier -> file in elgar_phys/data/web
MODULES = {
    "three": "three.module.min.js",
    "three/addons/loaders/GLTFLoader.js": "GLTFLoader.js",
    "three/addons/utils/BufferGeometryUtils.js": "BufferGeometryUtils.js",
    "three/addons/controls/OrbitControls.js": "OrbitControls.js",
}
# A data-URL module has no base to resolve relative imports against: such imports are
# rewritten to the import map's names.
RELATIVE_IMPORTS = {
    "'../utils/BufferGeometryUtils.js'": "'three/addons/utils/BufferGeometryUtils.js'",
}
AUDIO_TYPES = {".wav": "audio/wav", ".mp3": "audio/mpeg", ".flac": "audio/flac",
               ".ogg": "audio/ogg", ".oga": "audio/ogg", ".m4a": "audio/mp4", ".aac": "audio/aac"}
FOV_DEG = 40.0  # the page camera's vertical field of view


def _web_dir():
    return resources.files("elgar_phys.data").joinpath("web")


def web_assets_present() -> bool:
    web = _web_dir()
    stamp = web.joinpath("three-VERSION")
    return (stamp.is_file() and stamp.read_text().strip() == THREE_VERSION
            and all(web.joinpath(f).is_file() for f in MODULES.values()))


def _import_map() -> dict[str, str]:
    if not web_assets_present():
        raise ExportError(f"the web view needs three.js {THREE_VERSION}, which is not installed "
                          "(scripts/fetch_web_assets.sh fetches it)")
    web = _web_dir()
    imports = {}
    for name, file in MODULES.items():
        src = web.joinpath(file).read_text(encoding="utf-8")
        for old, new in RELATIVE_IMPORTS.items():
            src = src.replace(old, new)
        if re.search(r"""from\s*['"]\.""", src):
            raise ExportError(f"{file}: a relative import the web view cannot resolve")
        imports[name] = ("data:text/javascript;base64,"
                         + base64.b64encode(src.encode("utf-8")).decode("ascii"))
    return imports


def _audio_source(audio: Path | None) -> str | None:
    if audio is None:
        return None
    audio = Path(audio)
    if not audio.is_file():
        raise ExportError(f"{audio}: no such audio file")
    mime = AUDIO_TYPES.get(audio.suffix.lower())
    if mime is None:
        raise ExportError(f"{audio.name}: the page embeds {', '.join(sorted(AUDIO_TYPES))} audio")
    return f"data:{mime};base64," + base64.b64encode(audio.read_bytes()).decode("ascii")


def framing(motion: Motion, config: FramingConfig | None = None) -> dict:
    """What the page needs to fit the project's framing (`elgar_phys.scene.camera`) to the window's
    aspect, in glTF axes: the extreme points of what must stay in view, the view's axes and
    margins. The distance `framing.fit_view` solves is convex in each point, so the points'
    convex hull vertices give the same answer as all of them."""
    config = config or FramingConfig()
    points = framing_points(motion, max_frames=config.max_frames)
    try:
        points = points[ConvexHull(points).vertices]
    except QhullError:  # flat or degenerate: keep them all
        pass
    forward, right, up = view_axes(config.azimuth_deg, config.elevation_deg)
    C = Z_UP_TO_Y_UP
    return {"points": np.round(points @ C.T, 4).tolist(),
            "forward": (C @ forward).tolist(), "right": (C @ right).tolist(),
            "up": (C @ up).tolist(), "margin": config.margin_m, "fill": config.fill,
            "fov": FOV_DEG}


def page(motion: Motion, options: ExportOptions | None = None) -> str:
    """The page's HTML text."""
    options = options or ExportOptions()
    audio = _audio_source(options.audio)
    imports = _import_map()
    doc = build_gltf(motion, replace(options, capsules=True, audio=None))
    config = {"fps": float(motion.fps), "frames": motion.num_frames,
              "duration": motion.num_frames / motion.fps, "view": framing(motion)}
    html = PAGE
    for token, value in (
        ("@@TITLE@@", escape(options.name)),
        ("@@IMPORTMAP@@", json.dumps({"imports": imports})),
        ("@@CONFIG@@", json.dumps(config)),
        ("@@GLB@@", base64.b64encode(glb_bytes(doc)).decode("ascii")),
        ("@@AUDIO@@", f'<audio id="audio" preload="auto" src="{audio}"></audio>' if audio else ""),
    ):
        html = html.replace(token, value)
    return html


def write(motion: Motion, path: Path, options: ExportOptions | None = None) -> Path:
    """Write the page to `path` (`.html`)."""
    path = Path(path)
    if path.suffix.lower() != ".html":
        raise ExportError(f"{path.name}: the web view is written as .html")
    return atomic.write_text(path, page(motion, options))


PAGE = """<!doctype html>
<html lang="en">
<head>
<meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>@@TITLE@@</title>
<style>
html, body { margin: 0; height: 100%; overflow: hidden; background: #2b3038;
  font: 14px system-ui, sans-serif; color: #e8e8e8; }
canvas { display: block; }
#bar { position: fixed; left: 0; right: 0; bottom: 0; display: flex; gap: 10px;
  align-items: center; padding: 8px 12px; background: rgba(0, 0, 0, 0.45); }
#bar button { min-width: 5em; padding: 4px 10px; font: inherit; }
#bar input { flex: 1; }
#msg { position: fixed; top: 8px; left: 12px; }
</style>
<script type="importmap">@@IMPORTMAP@@</script>
</head>
<body data-frame="-1" data-ready="0">
@@AUDIO@@
<div id="msg"></div>
<div id="bar"><button id="play" type="button">Play</button>
<input id="seek" type="range" min="0" step="any" value="0"><span id="time">0.00 s</span></div>
<script id="config" type="application/json">@@CONFIG@@</script>
<script id="motion" type="text/plain">@@GLB@@</script>
<script type="module">
import * as THREE from 'three';
import { GLTFLoader } from 'three/addons/loaders/GLTFLoader.js';
import { OrbitControls } from 'three/addons/controls/OrbitControls.js';

const cfg = JSON.parse(document.getElementById('config').textContent);
const audio = document.getElementById('audio');
const button = document.getElementById('play');
const seek = document.getElementById('seek');
const label = document.getElementById('time');
seek.max = cfg.duration;
window.__elgarFrame = -1;

// The picture is the window above the control bar, so the bar hides nothing.
const bar = document.getElementById('bar');
const viewSize = () => [window.innerWidth, Math.max(1, window.innerHeight - bar.offsetHeight)];
const renderer = new THREE.WebGLRenderer({ antialias: true, preserveDrawingBuffer: true });
renderer.setPixelRatio(window.devicePixelRatio);
renderer.setSize(...viewSize());
document.body.prepend(renderer.domElement);
const scene = new THREE.Scene();
scene.background = new THREE.Color(0x2b3038);
scene.add(new THREE.HemisphereLight(0xffffff, 0x3a3530, 2.2));
const key = new THREE.DirectionalLight(0xffffff, 2.0);
key.position.set(-1.2, 2.8, 1.6);
scene.add(key);
scene.add(new THREE.GridHelper(6, 24, 0x59606b, 0x3b414a));

const view = cfg.view;
const camera = new THREE.PerspectiveCamera(view.fov, viewSize()[0] / viewSize()[1], 0.02, 50);
const [forward, right, up] = [view.forward, view.right, view.up]
  .map((v) => new THREE.Vector3(...v));
const box = new THREE.Box3().setFromPoints(view.points.map((p) => new THREE.Vector3(...p)));
const target = box.getCenter(new THREE.Vector3());
function frameView() {
  // elgar_phys.scene.camera.fit_view for this window's aspect: the nearest distance along the
  // view's direction at which every point, padded by the margin, lies inside `fill`.
  const tanV = Math.tan(THREE.MathUtils.degToRad(view.fov) / 2) * view.fill;
  const tanH = tanV * camera.aspect;
  let dist = 0;
  for (const p of view.points) {
    const rel = new THREE.Vector3(...p).sub(target);
    const need = Math.max((Math.abs(rel.dot(right)) + view.margin) / tanH,
                          (Math.abs(rel.dot(up)) + view.margin) / tanV)
                 - rel.dot(forward) + view.margin;
    dist = Math.max(dist, need);
  }
  camera.position.copy(target).addScaledVector(forward, -dist);
  camera.up.copy(up);
  camera.lookAt(target);
  window.__elgarView = { position: camera.position.toArray(), target: target.toArray(),
                         aspect: camera.aspect };
}
frameView();
const controls = new OrbitControls(camera, renderer.domElement);
controls.target.copy(target);
controls.update();
window.addEventListener('resize', () => {
  const [w, h] = viewSize();
  camera.aspect = w / h;
  camera.updateProjectionMatrix();
  renderer.setSize(w, h);
});

let mixer = null, playing = false, start = 0, wall = 0;
function audioClock() { return audio && !audio.paused && !audio.ended; }
function now() {
  if (!playing) return start;
  if (audioClock()) return audio.currentTime;
  return start + (performance.now() - wall) / 1000;
}
function play() {
  if (start >= cfg.duration) start = 0;
  playing = true; wall = performance.now(); button.textContent = 'Pause';
  if (audio) { audio.currentTime = start; audio.play().catch(() => {}); }
}
function pause() {
  start = now(); playing = false; button.textContent = 'Play';
  if (audio) audio.pause();
}
button.addEventListener('click', () => (playing ? pause() : play()));
window.addEventListener('keydown', (e) => {
  if (e.code === 'Space') { e.preventDefault(); playing ? pause() : play(); }
});
seek.addEventListener('input', () => {
  start = Number(seek.value); wall = performance.now();
  if (audio) audio.currentTime = start;
});

function show(t) {
  mixer.setTime(t);
  const frame = Math.min(cfg.frames - 1, Math.floor(t * cfg.fps + 1e-6));
  window.__elgarFrame = frame;
  document.body.dataset.frame = String(frame);
  seek.value = t;
  label.textContent = t.toFixed(2) + ' s';
}
function tick() {
  requestAnimationFrame(tick);
  if (mixer) {
    let t = now();
    if (t >= cfg.duration) {  // loop, with the audio
      start = 0; wall = performance.now(); t = 0;
      if (audio) { audio.currentTime = 0; if (playing) audio.play().catch(() => {}); }
    }
    show(t);
  }
  controls.update();
  renderer.render(scene, camera);
}

const b64 = document.getElementById('motion').textContent.trim();
const bytes = Uint8Array.from(atob(b64), (c) => c.charCodeAt(0));
new GLTFLoader().parse(bytes.buffer, '', (gltf) => {
  gltf.scene.traverse((o) => { if (o.isMesh) o.frustumCulled = false; });
  scene.add(gltf.scene);
  mixer = new THREE.AnimationMixer(gltf.scene);
  mixer.clipAction(gltf.animations[0]).play();
  const hash = new URLSearchParams(window.location.hash.slice(1));
  if (hash.has('t')) start = Math.max(0, Number(hash.get('t')) || 0);
  show(start);
  document.body.dataset.ready = '1';
  if (hash.has('play')) play();
}, (err) => {
  document.getElementById('msg').textContent = 'cannot load the motion: ' + err;
});
tick();
</script>
</body>
</html>
"""
