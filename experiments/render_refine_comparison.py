"""Render one frame before and after refinement, where refinement removed its deepest penetration.

    python experiments/render_refine_comparison.py [MOTION.npz] [--audio A.wav] [--steps 300]
        [--out docs/refine_before_after.png] [--refined R.npz] [--threads 1]

Without MOTION the shipped model's sample for the shipped demo recording is used
(`generate_detailed()` with its defaults: seed 0, DDIM 50, CFG 2, no refinement). The motion
is checked (with the MuJoCo replay, as `elgar-phys refine` reports it), refined as `elgar-phys
refine` does (the targets of `--audio`, else the motion's own f0 or contacts) and checked
again. Of every frame and pair class that penetrated before and does not after, the deepest is
shown: that frame rendered before and after from a camera close to the contact, the deepest
part red before and green after, the cello part it entered translucent. Printed: per class the
depth at that frame and the clip's max depth and penetrating frames, before and after.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")  # chosen before MuJoCo is first imported

import numpy as np  # noqa: E402
import torch  # noqa: E402

from elgar_phys.errors import UsageError  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
# Cello parts drawn translucent, by the pair class whose contact is shown.
SEE_THROUGH = {
    "hand-cello_body": ("body", "bridge", "tailpiece", "endpin"),
    "hand-fingerboard": ("fingerboard", "neck", "scroll"),
    "bow-cello": ("body", "bridge", "tailpiece", "fingerboard", "neck"),
    "body-cello": ("body", "bridge", "tailpiece", "fingerboard", "neck", "scroll"),
}
SDF_GROUP = {"hand-cello_body": "body", "hand-fingerboard": "neck"}  # else "all"
# Camera per class: direction from the contact (cello frame: side, front, up; +front points
# from the strings into the instrument) and distance, m. The left hand is seen from the C-string
# side, edge-on to the fingerboard and a little from below, so a fingertip under its surface
# shows through it; the bow edge-on to the top plate from a step back, as it is long.
CLASS_VIEWS: dict[str, tuple[tuple[float, float, float], float]] = {
    "hand-fingerboard": ((-1.0, 0.0, -0.25), 0.20),
    "fingers-other_strings": ((-1.0, 0.0, -0.25), 0.20),
    "hand-cello_body": ((-1.0, -0.3, 0.3), 0.25),
    "bow-cello": ((-1.0, -0.1, 0.3), 0.55),
    "bow-body": ((-0.6, -1.0, 0.45), 0.45),
}
FRONT_VIEW = ((0.0, -1.0, 0.35), 0.6)
RED = (0.92, 0.10, 0.08, 1.0)
GREEN = (0.10, 0.80, 0.22, 1.0)


@dataclass(frozen=True)
class ViewConfig:
    width: int = 800
    height: int = 600
    # Camera direction from the contact (cello frame) and distance; None: CLASS_VIEWS'.
    view_from: tuple[float, float, float] | None = None
    distance_m: float | None = None
    see_through_alpha: float = 0.45
    caption_px: int = 20
    max_colors: int = 256  # PNG palette, to keep the file small


@dataclass
class Contact:
    """Where a pair class penetrates most in one frame."""

    cls: str
    part: str  # the check's part name: a primitive, or "primitive/other" for pairs
    depth_mm: float
    point: np.ndarray  # (3,) world, the camera's target


def pretty(cls: str) -> str:
    return cls.replace("-", "–").replace("_", " ")


# --- the motion and its check -------------------------------------------------------------

def load_input(path: Path | None, audio: Path | None):
    """(motion, targets, description). No path: the shipped model on the demo recording."""
    from elgar_phys.audio.targets import targets_for_motion, targets_from_audio
    from elgar_phys.motion.file import load_motion

    if path is None:
        from elgar_phys.pipeline.generate import generate_detailed

        motion = generate_detailed().motion
        what = "the shipped model's sample for the demo recording (seed 0)"
    else:
        if not path.is_file():
            raise UsageError(f"{path}: no such motion file")
        motion = load_motion(path)
        what = str(path)
    if motion.bow_dir is None:
        raise UsageError(f"{what}: has no bow; refinement needs bow_dir")
    if audio is not None:
        if not audio.is_file():
            raise UsageError(f"{audio}: no such audio file")
        return motion, targets_from_audio(audio, motion.num_frames, motion.fps), what
    return motion, targets_for_motion(motion), what


def depth_mm(report, cls: str) -> np.ndarray:
    """(T,) the check's per-frame penetration depth of a class, mm (0 = clear)."""
    return np.asarray(report.series[f"depth_mm/{cls}"], dtype=np.float64)


def deepest_fixed(before, after, tolerance_mm: float) -> tuple[str, int] | None:
    """(class, frame) of the deepest penetration in `before` that `after` no longer has."""
    best: tuple[float, str, int] | None = None
    for cls in before.classes:
        if f"depth_mm/{cls}" not in after.series:
            continue
        d0, d1 = depth_mm(before, cls), depth_mm(after, cls)
        fixed = (d0 > tolerance_mm) & (d1 <= tolerance_mm)
        if fixed.any():
            f = int(np.argmax(np.where(fixed, d0, -np.inf)))
            if best is None or d0[f] > best[0]:
                best = (float(d0[f]), cls, f)
    return None if best is None else (best[1], best[2])


# --- where the contact is -----------------------------------------------------------------

def frame_contacts(motion, report, frame: int) -> dict[str, Contact]:
    """Deepest part and contact point of every pair class in one frame (the check's queries on
    that frame alone; the chair, measured by MuJoCo, is placed at the pelvis)."""
    from elgar_phys.geometry.cello import default_cello
    from elgar_phys.geometry.kinematics import BodyModel
    from elgar_phys.motion.positions import motion_positions
    from elgar_phys.scene.primitives import pose_primitives, primitive_layout
    from elgar_phys.scene.queries import cello_sdfs, penetration_by_class

    geom = default_cello()
    one = motion.slice(frame, frame + 1)
    _, fk = motion_positions(one)
    layout = primitive_layout(BodyModel.from_betas(one.betas, dtype=torch.float64))
    with torch.no_grad():
        posed = pose_primitives(fk, layout, torch.as_tensor(one.bow_dir), geom.bow_stick_side)
    played = np.asarray(report.series.get("bow_string", [-1] * motion.num_frames))[frame]
    if played < 0 and "target_string" in report.series:
        played = report.series["target_string"][frame]
    depths = penetration_by_class(posed, layout, np.array([played]), geom)
    sdfs = cello_sdfs(geom)
    out = {}
    for cls, d in depths.items():
        part = d.parts[int(d.part[0])]
        point = _contact_point(cls, part, posed, layout, geom, sdfs[SDF_GROUP.get(cls, "all")])
        out[cls] = Contact(cls, part, float(d.depth[0]) * 1e3, point)
    if "body-chair" in report.classes:
        pelvis = layout.capsule_names.index("pelvis")
        mid = (posed.capsule_a[0, pelvis] + posed.capsule_b[0, pelvis]).numpy() / 2
        out["body-chair"] = Contact("body-chair", "pelvis/thighs",
                                    float(depth_mm(report, "body-chair")[frame]), mid)
    return out


def _segment(name: str, posed, layout, geom) -> tuple[np.ndarray, np.ndarray, float] | None:
    """World axis (a, b) and radius of a named primitive in frame 0, None for a palm box."""
    if name in layout.capsule_names:
        i = layout.capsule_names.index(name)
        return (posed.capsule_a[0, i].numpy(), posed.capsule_b[0, i].numpy(),
                float(layout.capsule_radius[i]))
    if name in layout.bow_names:
        i = layout.bow_names.index(name)
        return posed.bow_a[0, i].numpy(), posed.bow_b[0, i].numpy(), float(layout.bow_radius[i])
    if name in "CGDA":
        s = "CGDA".index(name)
        return geom.nut[s], geom.bridge[s], float(geom.string_radius[s])
    return None


def _contact_point(cls: str, part: str, posed, layout, geom, sdf) -> np.ndarray:
    from elgar_phys.scene.kernels import segment_distance

    names = part.split("/")
    if len(names) == 2:  # capsule against capsule or string: midway between the closest points
        (a0, a1, _), (b0, b1, _) = (_segment(n, posed, layout, geom) for n in names)
        res = segment_distance(a0[None], a1[None], b0[None], b1[None])
        s, t = float(np.asarray(res.s)[0]), float(np.asarray(res.t)[0])
        return (a0 + s * (a1 - a0) + b0 + t * (b1 - b0)) / 2
    seg = _segment(part, posed, layout, geom)
    if seg is None:  # a palm: its deepest surface sample
        pts = posed.palm_points[0, ("left_palm", "right_palm").index(part)].numpy()
        return pts[int(np.argmin(sdf.signed_distance(pts).sdf))]
    a, b, r = seg
    if cls == "feet-floor":
        return a if a[2] < b[2] else b
    res = sdf.capsule_signed_distance(a[None], b[None], np.array([r]), samples=33)
    t = float(np.asarray(res.t)[0])
    return a + t * (b - a)


# --- rendering ----------------------------------------------------------------------------

def camera_placement(cls: str, geom, view: ViewConfig) -> tuple[np.ndarray, float]:
    """(unit world vector from the contact towards the camera, distance m) for a pair class."""
    direction, distance = CLASS_VIEWS.get(cls, FRONT_VIEW)
    if view.view_from is not None:
        direction = view.view_from
    v = geom.rotation @ np.asarray(direction, dtype=np.float64)
    return v / np.linalg.norm(v), view.distance_m or distance


def render_panel(motion, frame: int, target: np.ndarray, toward_camera: np.ndarray,
                 distance: float, paint: dict[str, tuple[float, ...]], see_through: tuple[str, ...],
                 view: ViewConfig) -> np.ndarray:
    """One RGB frame of the scene from a free camera at `target + distance · toward_camera`,
    geoms in `paint` (name → rgba) recoloured, the cello parts `see_through` translucent."""
    import mujoco

    from elgar_phys.scene.mjcf import CELLO_PREFIX
    from elgar_phys.scene.pose import motion_qpos, scene_model

    model = scene_model(motion.betas)
    rgba, matid = model.geom_rgba.copy(), model.geom_matid.copy()  # the model is shared (cached)
    try:
        for name in see_through:
            g = model.geom(CELLO_PREFIX + name).id
            colour = model.mat_rgba[matid[g]].copy() if matid[g] >= 0 else rgba[g].copy()
            colour[3] = view.see_through_alpha
            model.geom_matid[g], model.geom_rgba[g] = -1, colour
        for name, colour in paint.items():
            g = model.geom(name).id
            model.geom_matid[g], model.geom_rgba[g] = -1, colour
        data = mujoco.MjData(model)
        data.qpos[:] = motion_qpos(motion.slice(frame, frame + 1), model)[0]
        mujoco.mj_kinematics(model, data)
        mujoco.mj_camlight(model, data)
        cam = mujoco.MjvCamera()
        cam.type = mujoco.mjtCamera.mjCAMERA_FREE
        cam.lookat[:] = target
        cam.distance = distance
        forward = -toward_camera
        cam.azimuth = float(np.degrees(np.arctan2(forward[1], forward[0])))
        cam.elevation = float(np.degrees(np.arcsin(np.clip(forward[2], -1.0, 1.0))))
        renderer = mujoco.Renderer(model, view.height, view.width)
        try:
            renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
            renderer.update_scene(data, camera=cam)
            return renderer.render().copy()
        finally:
            renderer.close()
    finally:
        model.geom_rgba[:], model.geom_matid[:] = rgba, matid


def geom_names(part: str) -> list[str]:
    """MuJoCo geoms of a check part name ("left_index3", "stick/right_elbow", "left_index3/A")."""
    from elgar_phys.scene.mjcf import BODY_PREFIX, BOW_PREFIX, CELLO_PREFIX

    out = []
    for name in part.split("/"):
        if name in ("hair", "stick"):
            out.append(BOW_PREFIX + name)
        elif name in "CGDA" and len(name) == 1:
            out.append(f"{CELLO_PREFIX}string_{name}")
        elif name != "thighs":
            out.append(BODY_PREFIX + name)
    return out


def compose(left: np.ndarray, right: np.ndarray, labels: tuple[str, str], caption: list[str],
            view: ViewConfig):
    """The two panels side by side, each labelled, with the caption lines below."""
    from PIL import Image, ImageDraw

    font = _font(view.caption_px)
    pad = view.caption_px // 2
    line = view.caption_px + pad
    h, w = left.shape[:2]
    canvas = Image.new("RGB", (2 * w + pad, h + pad + line * len(caption) + pad), "white")
    draw = ImageDraw.Draw(canvas)
    for k, (img, label) in enumerate(zip((left, right), labels, strict=True)):
        x = k * (w + pad)
        canvas.paste(Image.fromarray(img), (x, 0))
        draw.rectangle((x, 0, x + int(font.getlength(label)) + 2 * pad, line + pad // 2),
                       fill=(255, 255, 255))
        draw.text((x + pad, pad // 2), label, fill=(0, 0, 0), font=font)
    for i, text in enumerate(caption):
        draw.text((pad, h + pad + i * line), text, fill=(0, 0, 0), font=font)
    return canvas


def _font(size: int):
    from PIL import ImageFont

    try:
        from matplotlib import font_manager

        return ImageFont.truetype(font_manager.findfont("DejaVu Sans"), size)
    except (ImportError, OSError):
        return ImageFont.load_default(size)


def write_png(image, out: Path, view: ViewConfig) -> Path:
    """Atomic write, palette-quantised (the renders are smooth shading: 256 colours suffice)."""
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".tmp-{out.name}")
    image.quantize(view.max_colors, dither=0).save(tmp, format="PNG", optimize=True)
    os.replace(tmp, out)
    return out


# --- the script ---------------------------------------------------------------------------

def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("motion", type=Path, nargs="?", default=None,
                    help="motion .npz (default: the shipped model on the demo recording)")
    ap.add_argument("--audio", type=Path, default=None, help="the recording for the targets")
    ap.add_argument("--steps", type=int, default=300, help="refinement step budget")
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "refine_before_after.png")
    ap.add_argument("--refined", type=Path, default=None, help="also write the refined motion")
    ap.add_argument("--threads", type=int, default=1, help="torch and check threads")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    try:
        return run(args)
    except UsageError as err:
        print(f"render_refine_comparison: {err}", file=sys.stderr)
        return 2


def run(args: argparse.Namespace) -> int:
    from elgar_phys.scene.offscreen import RenderingUnavailable, select_offscreen_backend

    if args.steps < 1:
        raise UsageError("--steps must be at least 1")
    if args.out.suffix != ".png":
        raise UsageError(f"{args.out}: the comparison is written as .png")
    if args.refined is not None and args.motion is not None and args.refined.exists() \
            and args.refined.resolve() == args.motion.resolve():
        raise UsageError(f"{args.refined}: refusing to overwrite the input motion")
    try:
        select_offscreen_backend()
    except RenderingUnavailable as err:
        raise UsageError(str(err)) from None
    from elgar_phys.check.measure import CheckConfig, check_motion
    from elgar_phys.motion.file import MotionError, save_motion
    from elgar_phys.physics.refine import RefineConfig, refine_motion

    try:
        motion, targets, what = load_input(args.motion, args.audio)
    except MotionError as err:
        raise UsageError(str(err)) from None
    config = CheckConfig(threads=args.threads)
    before = check_motion(motion, targets, config=config, name="before")
    start = time.perf_counter()
    refined, info = refine_motion(motion, targets, RefineConfig(steps=args.steps))
    seconds = time.perf_counter() - start
    after = check_motion(refined, targets, config=config, name="after")
    if args.refined is not None:
        save_motion(refined, args.refined)

    print(f"motion: {what}, {motion.num_frames} frames")
    print(f"refined in {info.steps} steps, {seconds:.1f} s; check failures "
          f"{len(before.failures)} -> {len(after.failures)}")
    tol = config.penetration_tolerance_m * 1e3
    picked = deepest_fixed(before, after, tol)
    if picked is None:
        print("no penetration that refinement removed: nothing to show", file=sys.stderr)
        return 1
    out = render_comparison(motion, refined, before, after, picked, info.steps, tol, args.out)
    print(f"wrote {out} ({out.stat().st_size / 1024:.0f} KB)")
    return 0


def render_comparison(motion, refined, before, after, picked: tuple[str, int], steps: int,
                      tol: float, out: Path, view: ViewConfig | None = None) -> Path:
    """Print the figures of the picked (class, frame) and write the side-by-side PNG."""
    from elgar_phys.geometry.cello import default_cello

    view = view or ViewConfig()
    cls, frame = picked
    c0 = frame_contacts(motion, before, frame)
    c1 = frame_contacts(refined, after, frame)
    print(f"frame {frame} ({frame / motion.fps:.2f} s), deepest fixed: {cls} "
          f"({c0[cls].part}); depths <= {tol:g} mm count as touching")
    print(f"{'class':<22} {'frame before':>12} {'after':>7} {'clip max before':>16} {'after':>7}"
          f" {'frames % before':>16} {'after':>7}")
    for k in before.classes:
        f0, f1 = depth_mm(before, k)[frame], depth_mm(after, k)[frame]
        b, a = before.classes[k], after.classes[k]
        print(f"{k:<22} {f0:9.1f} mm {f1:4.1f} mm {b['max_mm']:13.1f} mm {a['max_mm']:4.1f} mm"
              f" {100 * b['frame_ratio']:15.1f}% {100 * a['frame_ratio']:6.1f}%")

    geom = default_cello()
    toward, distance = camera_placement(cls, geom, view)
    target = c0[cls].point
    see = SEE_THROUGH.get(cls, ())
    others = [k for k in before.classes if k != cls and depth_mm(before, k)[frame] > tol]
    paint0 = {g: RED for k in others for g in geom_names(c0[k].part)}
    paint0.update({g: RED for g in geom_names(c0[cls].part)})
    still = [k for k in after.classes if depth_mm(after, k)[frame] > tol]
    paint1 = {g: GREEN for g in geom_names(c0[cls].part)}
    paint1.update({g: RED for k in still for g in geom_names(c1[k].part)})  # red wins
    img0 = render_panel(motion, frame, target, toward, distance, paint0, see, view)
    img1 = render_panel(refined, frame, target, toward, distance, paint1, see, view)
    d0, d1 = depth_mm(before, cls)[frame], depth_mm(after, cls)[frame]
    b, a = before.classes[cls], after.classes[cls]
    caption = [
        f"{pretty(cls)} ({c0[cls].part}): {d0:.1f} mm → {d1:.1f} mm at frame {frame} "
        f"({frame / motion.fps:.2f} s); whole clip: max {b['max_mm']:.1f} → {a['max_mm']:.1f} mm, "
        f"{100 * b['frame_ratio']:.1f} % → {100 * a['frame_ratio']:.1f} % of frames; "
        f"{steps} refinement steps",
        f"red: penetrating part; green: the same part after refinement; "
        f"{', '.join(see) or 'nothing'} drawn translucent",
    ]
    labels = (f"before refinement: {d0:.1f} mm deep", f"after: {d1:.1f} mm")
    image = compose(img0, img1, labels, caption, view)
    return write_png(image, out, view)


if __name__ == "__main__":
    sys.exit(main())
