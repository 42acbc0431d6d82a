"""MJCF of the performer, the cello, the bow and the room, composed from the Python definitions.

Nothing here holds geometry of its own: joints and capsules come from `skeleton`, strings and
meshes from `cello`, the bow from `bow`. `scripts/build_mjcf.py` writes the result to `mjcf/`,
and a test proves the committed files equal a fresh build.

Collision bits: body 1, cello 2, bow 4, room 8. Body parts do not collide with each other in
MuJoCo's broad phase (neighbouring capsules always overlap); self-contact is measured by the
check layer on chosen pairs instead.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from elgar_phys.geometry import skeleton
from elgar_phys.geometry.bow import BowGeometry, bow_segments
from elgar_phys.geometry.cello import STRING_NAMES, CelloGeometry
from elgar_phys.scene.convex import PieceConfig

if TYPE_CHECKING:  # meshes need trimesh; the configs here must import without it
    import trimesh

BODY_BIT, CELLO_BIT, BOW_BIT, ROOM_BIT = 1, 2, 4, 8
BODY_PREFIX, CELLO_PREFIX, BOW_PREFIX = "body/", "cello/", "bow/"


@dataclass(frozen=True)
class ChairConfig:
    # Under SPD-GEN's average body in its seated root placement the pelvis capsule's lowest
    # point is ~0.51 m above the floor and the thighs slope down ~38° to the knees. The seat top
    # sits just below the pelvis, and its front edge stops behind the point where a sloping
    # thigh would ride over it.
    seat_center: tuple[float, float] = (-0.09, 0.70)
    seat_height: float = 0.505
    seat_half: tuple[float, float] = (0.22, 0.14)
    seat_thickness: float = 0.04


@dataclass(frozen=True)
class CameraConfig:
    name: str
    pos: tuple[float, float, float]
    target: tuple[float, float, float]
    fovy: float = 45.0


DEFAULT_CAMERAS: tuple[CameraConfig, ...] = (
    CameraConfig("front", (0.05, -1.95, 1.05), (0.0, 0.30, 0.78), 45.0),
    CameraConfig("left_hand", (0.42, -0.28, 1.08), (0.06, 0.33, 1.08), 40.0),
    CameraConfig("bow", (-0.32, -0.40, 0.92), (0.01, 0.11, 0.71), 40.0),
)


@dataclass(frozen=True)
class HeadCameraConfig:
    """The performer's view: a camera on the head, just before the eyes, looking down the strings.

    Offsets are in the head joint's rest frame (SMPL-X canonical: +Y up, +Z forward).
    """

    name: str = "performer"
    offset: tuple[float, float, float] = (0.0, 0.07, 0.125)
    pitch_down_deg: float = 50.0
    fovy: float = 70.0

    def xyaxes(self) -> str:
        a = np.radians(self.pitch_down_deg)
        view = np.array([0.0, -np.sin(a), np.cos(a)])
        right = np.array([-1.0, 0.0, 0.0])  # the subject's right is canonical −X
        return _f(*right, *np.cross(right, view))


@dataclass(frozen=True)
class SceneConfig:
    betas: tuple[float, ...] = field(default_factory=lambda: skeleton.BodyConfig().betas)
    bow: BowGeometry = field(default_factory=BowGeometry)
    chair: ChairConfig = field(default_factory=ChairConfig)
    cameras: tuple[CameraConfig, ...] = DEFAULT_CAMERAS
    head_camera: HeadCameraConfig = field(default_factory=HeadCameraConfig)
    body_pieces: PieceConfig = field(default_factory=PieceConfig)
    smplx_model_dir: str | None = None  # exact joints from the user's SMPL-X files


def _f(*values: float) -> str:
    return " ".join(_fmt(v) for v in values)


def _fmt(v: float) -> str:
    s = f"{float(v):.8f}".rstrip("0").rstrip(".")
    return "0" if s in ("-0", "") else s


def _sub(parent: ET.Element, tag: str, **attrs: str | float) -> ET.Element:
    return ET.SubElement(parent, tag, {k: str(v) for k, v in attrs.items()})


def look_at_xyaxes(pos: np.ndarray, target: np.ndarray) -> str:
    """MuJoCo camera `xyaxes` for a camera at `pos` looking at `target` with world z up."""
    f = np.asarray(target, float) - np.asarray(pos, float)
    f /= np.linalg.norm(f)
    right = np.cross(f, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, f)
    return _f(*right, *up)


def _defaults(root: ET.Element) -> None:
    default = _sub(root, "default")
    _sub(default, "geom", condim=1, solref="0.005 1", margin=0)
    for name, bits, affinity, group in (
        ("body", BODY_BIT, CELLO_BIT | BOW_BIT | ROOM_BIT, 0),
        ("cello", CELLO_BIT, BODY_BIT | BOW_BIT, 0),
        ("cello_collision", CELLO_BIT, BODY_BIT | BOW_BIT, 3),
        ("bow", BOW_BIT, BODY_BIT | CELLO_BIT, 0),
        ("room", ROOM_BIT, BODY_BIT, 0),
        ("visual", 0, 0, 0),
    ):
        cls = _sub(default, "default", **{"class": name})
        _sub(cls, "geom", contype=bits, conaffinity=affinity, group=group)


def _assets(root: ET.Element) -> ET.Element:
    asset = _sub(root, "asset")
    _sub(asset, "texture", name="sky", type="skybox", builtin="gradient", rgb1="0.42 0.48 0.55",
         rgb2="0.08 0.09 0.11", width=256, height=256)
    _sub(asset, "texture", name="floor", type="2d", builtin="checker", rgb1="0.33 0.30 0.27",
         rgb2="0.29 0.26 0.24", width=512, height=512)
    _sub(asset, "material", name="floor", texture="floor", texrepeat="6 6", reflectance=0.05)
    for name, rgba in (("skin", "0.86 0.70 0.60 1"), ("cloth", "0.18 0.20 0.26 1"),
                       ("spruce", "0.72 0.40 0.16 1"), ("ebony", "0.07 0.06 0.06 1"),
                       ("maple", "0.85 0.72 0.52 1"), ("steel", "0.78 0.78 0.74 1"),
                       ("hair", "0.93 0.91 0.84 1"), ("stick", "0.32 0.17 0.08 1"),
                       ("chair", "0.25 0.17 0.12 1"), ("collision", "0.2 0.6 0.9 0.3")):
        _sub(asset, "material", name=name, rgba=rgba, specular=0.3)
    return asset


def build_body(worldbody: ET.Element, joints: np.ndarray,
               head_camera: HeadCameraConfig | None = None) -> None:
    """Kinematic tree of the 55 SMPL-X joints (ball joints, free root), capsules and sites."""
    caps, boxes = skeleton.collision_shapes(joints)
    caps_by_joint: dict[int, list[skeleton.Capsule]] = {}
    for c in caps:
        caps_by_joint.setdefault(c.body, []).append(c)
    boxes_by_joint: dict[int, list[skeleton.Box]] = {}
    for b in boxes:
        boxes_by_joint.setdefault(b.body, []).append(b)
    tip_offsets = skeleton.fingertip_offsets(joints)
    elements: dict[int, ET.Element] = {}
    for j, name in enumerate(skeleton.JOINT_NAMES):
        parent = skeleton.PARENTS[j]
        if parent < 0:
            el = _sub(worldbody, "body", name=BODY_PREFIX + name, pos=_f(*joints[j]))
            _sub(el, "freejoint", name=BODY_PREFIX + name)
        else:
            el = _sub(elements[parent], "body", name=BODY_PREFIX + name,
                      pos=_f(*(joints[j] - joints[parent])))
            _sub(el, "joint", name=BODY_PREFIX + name, type="ball")
        elements[j] = el
        for c in caps_by_joint.get(j, []):
            material = "skin" if c.group in ("hand", "head") else "cloth"
            _sub(el, "geom", name=BODY_PREFIX + c.name, type="capsule",
                 fromto=_f(*c.start, *c.end), size=_fmt(c.radius), material=material,
                 **{"class": "body"})
        for b in boxes_by_joint.get(j, []):
            _sub(el, "geom", name=BODY_PREFIX + b.name, type="box", pos=_f(*b.center),
                 size=_f(*b.half_size), material="skin", **{"class": "body"})
    for name, parent, off in zip(skeleton.FINGERTIP_NAMES, skeleton.FINGERTIP_PARENTS,
                                 tip_offsets, strict=True):
        _sub(elements[parent], "site", name=BODY_PREFIX + name, pos=_f(*off), size="0.003",
             rgba="1 0.2 0.2 1", group=4)
    if head_camera is not None:
        _sub(elements[skeleton.JOINT_INDEX["head"]], "camera", name=head_camera.name,
             pos=_f(*head_camera.offset), xyaxes=head_camera.xyaxes(),
             fovy=_fmt(head_camera.fovy))


def _mesh_file(name: str) -> str:
    return f"assets/{name}.obj"


def build_cello(worldbody: ET.Element, asset: ET.Element, geom: CelloGeometry,
                meshes: dict[str, trimesh.Trimesh], parts: list[trimesh.Trimesh]) -> None:
    """The static cello: visual meshes, convex collision parts, strings as capsules."""
    materials = {"body": "spruce", "fingerboard": "ebony", "neck": "maple", "bridge": "maple",
                 "tailpiece": "ebony", "endpin": "steel", "scroll": "maple"}
    cello = _sub(worldbody, "body", name=CELLO_PREFIX + "cello")
    for name in sorted(meshes):
        _sub(asset, "mesh", name=f"cello_{name}", file=_mesh_file(f"cello_{name}"))
        # The body shell is concave: it is shown as is and collides through its convex parts.
        cls = "visual" if name == "body" else "cello"
        _sub(cello, "geom", name=CELLO_PREFIX + name, type="mesh", mesh=f"cello_{name}",
             material=materials.get(name, "maple"), **{"class": cls})
    for i in range(len(parts)):
        _sub(asset, "mesh", name=f"cello_body_part{i:02d}",
             file=_mesh_file(f"cello_body_part{i:02d}"))
        _sub(cello, "geom", name=f"{CELLO_PREFIX}body_part{i:02d}", type="mesh",
             mesh=f"cello_body_part{i:02d}", material="collision",
             **{"class": "cello_collision"})
    for s, name in enumerate(STRING_NAMES):
        _sub(cello, "geom", name=f"{CELLO_PREFIX}string_{name}", type="capsule",
             fromto=_f(*geom.nut[s], *geom.bridge[s]), size=_fmt(geom.string_diameter_m[s] / 2),
             material="steel", **{"class": "cello"})
        _sub(cello, "site", name=f"{CELLO_PREFIX}nut_{name}", pos=_f(*geom.nut[s]), size="0.002",
             group=4)
        _sub(cello, "site", name=f"{CELLO_PREFIX}bridge_{name}", pos=_f(*geom.bridge[s]),
             size="0.002", group=4)


def build_bow(worldbody: ET.Element, bow: BowGeometry) -> None:
    """The bow in its own frame: x frog→tip along the hair, z toward the stick.

    It collides as the check's segments (hair and stick capsules); the hair ribbon's width, the
    frog and the head are shown only, so that both engines measure the same bow.
    """
    el = _sub(worldbody, "body", name=BOW_PREFIX + "bow")
    _sub(el, "freejoint", name=BOW_PREFIX + "bow")
    L = bow.length
    materials = {"hair": "hair", "stick": "stick"}
    for seg in bow_segments(bow):
        _sub(el, "geom", name=BOW_PREFIX + seg.name, type="capsule",
             fromto=_f(*seg.start, *seg.end), size=_fmt(seg.radius),
             material=materials.get(seg.name, "stick"), **{"class": "bow"})
    _sub(el, "geom", name=BOW_PREFIX + "hair_ribbon", type="box", pos=_f(L / 2, 0, 0),
         size=_f(L / 2, bow.hair_width / 2, bow.hair_thickness / 2), material="hair",
         **{"class": "visual"})
    hx, hy, hz = bow.frog_size
    _sub(el, "geom", name=BOW_PREFIX + "frog", type="box",
         pos=_f(0.0, 0, bow.stick_offset_frog / 2), size=_f(hx, hy, hz), material="ebony",
         **{"class": "visual"})
    _sub(el, "geom", name=BOW_PREFIX + "head", type="box",
         pos=_f(L + 0.006, 0, bow.stick_offset_tip / 2),
         size=_f(0.008, 0.005, bow.stick_offset_tip / 2 + 0.003), material="stick",
         **{"class": "visual"})
    _sub(el, "site", name=BOW_PREFIX + "frog", pos="0 0 0", size="0.004", group=4)
    _sub(el, "site", name=BOW_PREFIX + "tip", pos=_f(L, 0, 0), size="0.004", group=4)


def build_room(worldbody: ET.Element, chair: ChairConfig, cameras: tuple[CameraConfig, ...]
               ) -> None:
    _sub(worldbody, "light", name="key", pos="-1.2 -1.6 2.8", dir="0.4 0.55 -0.73",
         diffuse="0.8 0.78 0.74", castshadow="false")
    _sub(worldbody, "light", name="fill", pos="1.5 -1.0 2.2", dir="-0.55 0.4 -0.73",
         diffuse="0.35 0.37 0.42", castshadow="false")
    _sub(worldbody, "geom", name="room/floor", type="plane", size="4 4 0.05", material="floor",
         **{"class": "room"})
    cx, cy = chair.seat_center
    hx, hy = chair.seat_half
    top, t = chair.seat_height, chair.seat_thickness
    _sub(worldbody, "geom", name="room/seat", type="box", pos=_f(cx, cy, top - t / 2),
         size=_f(hx, hy, t / 2), material="chair", **{"class": "room"})
    for i, (sx, sy) in enumerate(((-1, -1), (-1, 1), (1, -1), (1, 1))):
        _sub(worldbody, "geom", name=f"room/chair_leg{i}", type="cylinder",
             fromto=_f(cx + sx * (hx - 0.03), cy + sy * (hy - 0.03), 0.0,
                       cx + sx * (hx - 0.03), cy + sy * (hy - 0.03), top - t),
             size="0.018", material="chair", **{"class": "visual"})
    for cam in cameras:
        _sub(worldbody, "camera", name=cam.name, pos=_f(*cam.pos),
             xyaxes=look_at_xyaxes(np.asarray(cam.pos), np.asarray(cam.target)),
             fovy=_fmt(cam.fovy))


def mesh_obj(mesh: trimesh.Trimesh) -> str:
    """Wavefront OBJ text with fixed precision, so builds are byte-for-byte reproducible."""
    lines = [f"v {_f(*v)}" for v in np.asarray(mesh.vertices)]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in np.asarray(mesh.faces)]
    return "\n".join(lines) + "\n"


def _document(parts: list[ET.Element] | None = None, model: str | None = None) -> ET.Element:
    root = ET.Element("mujoco", model=model) if model else ET.Element("mujoco")
    for p in parts or []:
        root.append(p)
    return root


def _text(root: ET.Element) -> str:
    ET.indent(root, space="  ")
    return ET.tostring(root, encoding="unicode") + "\n"


def build_scene(config: SceneConfig | None = None, geom: CelloGeometry | None = None
                ) -> dict[str, str]:
    """All files of the scene: {relative path: text}. `scene.xml` includes the others."""
    from elgar_phys.geometry.cello import default_cello
    from elgar_phys.geometry.cello_mesh import cello_meshes
    from elgar_phys.scene.convex import body_pieces

    config = config or SceneConfig()
    geom = geom or default_cello()
    joints = skeleton.rest_joints(np.asarray(config.betas), config.smplx_model_dir)
    meshes = cello_meshes(geom)
    parts = body_pieces(geom, config.body_pieces)

    common = _document()
    _sub(common, "compiler", angle="radian", meshdir=".", autolimits="true", boundmass="1e-4",
         boundinertia="1e-9")
    _sub(common, "option", timestep="0.002", gravity="0 0 -9.81")
    visual = _sub(common, "visual")
    _sub(visual, "global", offwidth=1920, offheight=1080)
    _sub(visual, "quality", shadowsize=0)
    _sub(visual, "headlight", ambient="0.35 0.35 0.35", diffuse="0.4 0.4 0.4")
    _defaults(common)
    _assets(common)

    body = _document()
    build_body(_sub(body, "worldbody"), joints, config.head_camera)
    cello = _document()
    build_cello(_sub(cello, "worldbody"), _sub(cello, "asset"), geom, meshes, parts)
    bow = _document()
    build_bow(_sub(bow, "worldbody"), config.bow)

    scene = _document(model="elgar_cellist")
    for name in ("common", "body", "cello", "bow"):
        _sub(scene, "include", file=f"{name}.xml")
    build_room(_sub(scene, "worldbody"), config.chair, config.cameras)

    files = {f"{n}.xml": _text(r) for n, r in
             (("common", common), ("body", body), ("cello", cello), ("bow", bow),
              ("scene", scene))}
    for name, mesh in meshes.items():
        files[_mesh_file(f"cello_{name}")] = mesh_obj(mesh)
    for i, part in enumerate(parts):
        files[_mesh_file(f"cello_body_part{i:02d}")] = mesh_obj(part)
    return files
