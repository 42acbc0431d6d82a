"""glTF 2.0 export (`.glb` binary, `.gltf` JSON with the buffer embedded as a data URI).

Units and axes: metres; glTF is +Y up (right-handed, +Z the model's front), the project's world
is +Z up. Every world-space quantity is mapped by (x, y, z) -> (x, z, -y), a -90° turn about x.
Blender's glTF importer applies the inverse turn, so a file imported there lands exactly in the
project's world coordinates.

Skeleton: 55 nodes named as the SMPL-X joints, parented as `skeleton.PARENTS`. Each node's
translation is its rest offset from its parent for the motion's betas, in SMPL-X's canonical
frame (already +Y up, +Z forward), and its rest rotation is the identity: the rest pose is the
SMPL-X T-pose with flat hands, standing at the canonical origin. The animation (one sample per
frame at the motion's rate, LINEAR) rotates every joint by its local SMPL-X rotation; the root
(pelvis) also gets the world translation and orientation, with the axis turn above folded in.
A skin lists the 55 joints (inverse bind matrices of that rest pose), so importers build an
armature; with `ExportOptions.capsules` the physics' capsule body is a mesh bound rigidly to it.

The bow is a node animated to the project's bow frame (x frog→tip along the hair, z toward the
stick, origin at the frog); the cello is static. glTF has no standard audio: given one, the
recording is copied beside the file under the same stem, and `asset.extras.audio` names it.
"""

from __future__ import annotations

import base64
import shutil
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pygltflib
import torch
import trimesh

from elgar_phys.core import atomic
from elgar_phys.export import ExportError, ExportOptions
from elgar_phys.export.posing import Z_UP_TO_Y_UP, PosedMotion, pose_for_export
from elgar_phys.geometry import skeleton
from elgar_phys.geometry.bow import BowGeometry, bow_segments
from elgar_phys.geometry.cello import CelloGeometry, default_cello
from elgar_phys.geometry.rotations import matrix_to_quaternion
from elgar_phys.motion.file import Motion

# sRGB colours of the scene's materials (the MuJoCo scene's palette).
COLOURS: dict[str, tuple[float, float, float]] = {
    "skin": (0.86, 0.70, 0.60), "cloth": (0.18, 0.20, 0.26), "spruce": (0.72, 0.40, 0.16),
    "ebony": (0.07, 0.06, 0.06), "maple": (0.85, 0.72, 0.52), "steel": (0.78, 0.78, 0.74),
    "hair": (0.93, 0.91, 0.84), "stick": (0.32, 0.17, 0.08),
}
CELLO_MATERIALS = {"body": "spruce", "fingerboard": "ebony", "neck": "maple", "bridge": "maple",
                   "tailpiece": "ebony", "endpin": "steel", "scroll": "maple", "strings": "steel"}

_FLOAT = pygltflib.FLOAT
_ARRAY, _ELEMENTS = pygltflib.ARRAY_BUFFER, pygltflib.ELEMENT_ARRAY_BUFFER


@dataclass(frozen=True)
class MeshDetail:
    """Tessellation of the capsule and stick meshes (segments around, rings per cap)."""

    around: int = 12
    cap_rings: int = 4


@dataclass
class _Builder:
    """One glTF document with a single binary buffer, grown accessor by accessor."""

    doc: pygltflib.GLTF2 = field(default_factory=pygltflib.GLTF2)
    blob: bytearray = field(default_factory=bytearray)
    materials: dict[str, int] = field(default_factory=dict)

    def accessor(self, array: np.ndarray, kind: str, target: int | None = None,
                 bounds: bool = False) -> int:
        array = np.ascontiguousarray(array)
        component = {np.dtype(np.float32): _FLOAT, np.dtype(np.uint16): pygltflib.UNSIGNED_SHORT,
                     np.dtype(np.uint32): pygltflib.UNSIGNED_INT,
                     np.dtype(np.uint8): pygltflib.UNSIGNED_BYTE}[array.dtype]
        self.blob.extend(b"\0" * (-len(self.blob) % 4))  # accessors must be aligned
        self.doc.bufferViews.append(pygltflib.BufferView(
            buffer=0, byteOffset=len(self.blob), byteLength=array.nbytes, target=target))
        self.blob.extend(array.tobytes())
        width = {"SCALAR": 1, "VEC3": 3, "VEC4": 4, "MAT4": 16}[kind]
        flat = array.reshape(len(array), width) if kind != "MAT4" else array.reshape(-1, 16)
        acc = pygltflib.Accessor(bufferView=len(self.doc.bufferViews) - 1, componentType=component,
                                 count=len(flat), type=kind)
        if bounds:
            acc.min = [float(v) for v in flat.min(0)]
            acc.max = [float(v) for v in flat.max(0)]
        self.doc.accessors.append(acc)
        return len(self.doc.accessors) - 1

    def material(self, name: str) -> int:
        if name not in self.materials:
            rgb = np.asarray(COLOURS[name]) ** 2.2  # glTF colour factors are linear
            self.doc.materials.append(pygltflib.Material(
                name=name, doubleSided=False,
                pbrMetallicRoughness=pygltflib.PbrMetallicRoughness(
                    baseColorFactor=[*map(float, rgb), 1.0],
                    metallicFactor=0.3 if name == "steel" else 0.0, roughnessFactor=0.7)))
            self.materials[name] = len(self.doc.materials) - 1
        return self.materials[name]

    def primitive(self, mesh: trimesh.Trimesh, material: str,
                  joints: np.ndarray | None = None) -> pygltflib.Primitive:
        """A triangle primitive; `joints` (V,) binds each vertex rigidly to one skin joint."""
        # glTF requires unit normals; a vertex of only degenerate faces gets an arbitrary one.
        normals = np.asarray(mesh.vertex_normals, dtype=np.float64)
        length = np.linalg.norm(normals, axis=1, keepdims=True)
        normals = np.where(length > 1e-9, normals / np.maximum(length, 1e-12), [0.0, 1.0, 0.0])
        attrs = pygltflib.Attributes(
            POSITION=self.accessor(mesh.vertices.astype(np.float32), "VEC3", _ARRAY, bounds=True),
            NORMAL=self.accessor(normals.astype(np.float32), "VEC3", _ARRAY))
        if joints is not None:
            j4 = np.zeros((len(joints), 4), np.uint8)
            j4[:, 0] = joints
            w4 = np.zeros((len(joints), 4), np.float32)
            w4[:, 0] = 1.0
            attrs.JOINTS_0 = self.accessor(j4, "VEC4", _ARRAY)
            attrs.WEIGHTS_0 = self.accessor(w4, "VEC4", _ARRAY)
        faces = mesh.faces.astype(np.uint16 if len(mesh.vertices) < 65535 else np.uint32)
        return pygltflib.Primitive(attributes=attrs, material=self.material(material),
                                   indices=self.accessor(faces.reshape(-1), "SCALAR", _ELEMENTS))

    def node(self, **kwargs) -> int:
        self.doc.nodes.append(pygltflib.Node(**kwargs))
        return len(self.doc.nodes) - 1

    def mesh(self, name: str, primitives: list[pygltflib.Primitive]) -> int:
        self.doc.meshes.append(pygltflib.Mesh(name=name, primitives=primitives))
        return len(self.doc.meshes) - 1


def _segment_mesh(start: np.ndarray, end: np.ndarray, radius: float, detail: MeshDetail
                  ) -> trimesh.Trimesh:
    """A capsule from `start` to `end` (a sphere when they meet)."""
    start, end = np.asarray(start, float), np.asarray(end, float)
    axis = end - start
    length = float(np.linalg.norm(axis))
    count = [detail.around, detail.cap_rings * 2]
    if length < 1e-9:
        mesh = trimesh.creation.icosphere(subdivisions=1, radius=radius)
        mesh.apply_translation(start)
        return mesh
    mesh = trimesh.creation.capsule(height=length, radius=radius, count=count)
    transform = trimesh.geometry.align_vectors([0.0, 0.0, 1.0], axis / length)
    transform[:3, 3] = (start + end) / 2
    mesh.apply_transform(transform)
    return mesh


def _box_mesh(center: np.ndarray, half: np.ndarray) -> trimesh.Trimesh:
    mesh = trimesh.creation.box(extents=2 * np.asarray(half, float))
    mesh.apply_translation(center)
    return mesh


def _sign_continuous(q: np.ndarray) -> np.ndarray:
    """Flip quaternions (T, ..., 4) along time so neighbours agree in sign: importers that
    interpolate components (not slerp) would otherwise swing the long way between frames."""
    q = q.copy()
    for t in range(1, len(q)):
        flip = (q[t] * q[t - 1]).sum(-1) < 0
        q[t][flip] *= -1
    return q


def _xyzw(rotations: np.ndarray) -> np.ndarray:
    wxyz = matrix_to_quaternion(torch.as_tensor(rotations)).numpy()
    return _sign_continuous(wxyz[..., [1, 2, 3, 0]])


def _body_meshes(rest: np.ndarray, detail: MeshDetail) -> dict[str, tuple[trimesh.Trimesh,
                                                                           np.ndarray]]:
    """The capsule body (capsules and palm boxes) in the rest pose, by material, with each
    vertex's joint."""
    caps, boxes = skeleton.collision_shapes(rest)
    parts: dict[str, list[tuple[trimesh.Trimesh, int]]] = {"skin": [], "cloth": []}
    for c in caps:
        mesh = _segment_mesh(rest[c.body] + c.start, rest[c.body] + c.end, c.radius, detail)
        parts["skin" if c.group in ("hand", "head") else "cloth"].append((mesh, c.body))
    for b in boxes:
        parts["skin"].append((_box_mesh(rest[b.body] + np.asarray(b.center), b.half_size),
                              b.body))
    out = {}
    for material, items in parts.items():
        if items:
            mesh = trimesh.util.concatenate([m for m, _ in items])
            joints = np.concatenate([np.full(len(m.vertices), j) for m, j in items])
            out[material] = (mesh, joints)
    return out


def _bow_meshes(bow: BowGeometry, detail: MeshDetail) -> dict[str, trimesh.Trimesh]:
    """Hair ribbon, stick, frog and head in the bow frame, laid out as in the MuJoCo scene."""
    L = bow.length
    stick = next(s for s in bow_segments(bow) if s.name == "stick")
    head_half = np.array([0.008, 0.005, bow.stick_offset_tip / 2 + 0.003])
    return {
        "hair": _box_mesh([L / 2, 0, 0], [L / 2, bow.hair_width / 2, bow.hair_thickness / 2]),
        "stick": trimesh.util.concatenate([
            _segment_mesh(np.array(stick.start), np.array(stick.end), stick.radius, detail),
            _box_mesh([L + 0.006, 0, bow.stick_offset_tip / 2], head_half)]),
        "ebony": _box_mesh([0.0, 0, bow.stick_offset_frog / 2], bow.frog_size),
    }


def _cello_meshes(cello: CelloGeometry, detail: MeshDetail) -> dict[str, trimesh.Trimesh]:
    from elgar_phys.geometry.cello_mesh import cello_meshes

    meshes = dict(cello_meshes(cello))
    meshes["strings"] = trimesh.util.concatenate([
        _segment_mesh(cello.nut[s], cello.bridge[s], float(cello.string_diameter_m[s]) / 2,
                      MeshDetail(around=6, cap_rings=1))
        for s in range(len(cello.nut))])
    out = {}
    for name, mesh in meshes.items():
        mesh = mesh.copy()
        mesh.vertices = mesh.vertices @ Z_UP_TO_Y_UP.T
        out[name] = mesh
    return out


def build_gltf(motion: Motion, options: ExportOptions | None = None,
               detail: MeshDetail = MeshDetail(), audio_uri: str | None = None,
               posed: PosedMotion | None = None) -> pygltflib.GLTF2:
    """The glTF document of `motion` (its binary buffer set as the document's blob);
    `posed` is `pose_for_export(motion)` where the caller has it already."""
    options = options or ExportOptions()
    cello = default_cello()
    bow_geom = BowGeometry()
    posed = posed or pose_for_export(motion, cello, bow_geom)
    b = _Builder()
    doc = b.doc
    extras = {"frames": motion.num_frames, "fps": float(motion.fps),
              "source_axes": "+Z up, converted (x, y, z) -> (x, z, -y)"}
    if audio_uri:
        extras["audio"] = audio_uri
    doc.asset = pygltflib.Asset(generator="elgar-phys", version="2.0", extras=extras)

    rest = posed.rest
    parents = skeleton.PARENTS
    offsets = rest - np.where(np.asarray(parents)[:, None] >= 0, rest[np.maximum(parents, 0)],
                              0.0)
    joint_nodes = [b.node(name=name, translation=[float(v) for v in offsets[j]],
                          rotation=[0.0, 0.0, 0.0, 1.0])
                   for j, name in enumerate(skeleton.JOINT_NAMES)]
    for j, p in enumerate(parents):
        if p >= 0:
            doc.nodes[joint_nodes[p]].children.append(joint_nodes[j])
    root = joint_nodes[0]
    ibm = np.tile(np.eye(4, dtype=np.float32), (skeleton.NUM_JOINTS, 1, 1))
    ibm[:, :3, 3] = -rest
    # glTF matrices are column-major: each matrix is written transposed.
    ibm_acc = b.accessor(np.ascontiguousarray(ibm.transpose(0, 2, 1)).astype(np.float32), "MAT4")
    doc.skins.append(pygltflib.Skin(name=options.name, joints=joint_nodes, skeleton=root,
                                    inverseBindMatrices=ibm_acc))
    scene_nodes = [root]

    if options.capsules:
        prims = [b.primitive(mesh, material, joints)
                 for material, (mesh, joints) in _body_meshes(rest, detail).items()]
        scene_nodes.append(b.node(name=f"{options.name}_capsules", mesh=b.mesh("capsules", prims),
                                  skin=0))

    bow_node = None
    if options.bow and posed.bow is not None:
        prims = [b.primitive(m, material) for material, m in _bow_meshes(bow_geom, detail).items()]
        bow_node = b.node(name="bow", mesh=b.mesh("bow", prims))
        scene_nodes.append(bow_node)

    if options.cello:
        prims = [b.primitive(m, CELLO_MATERIALS[name])
                 for name, m in _cello_meshes(cello, detail).items()]
        scene_nodes.append(b.node(name="cello", mesh=b.mesh("cello", prims)))

    times = b.accessor((np.arange(motion.num_frames) / motion.fps).astype(np.float32), "SCALAR",
                       bounds=True)
    anim = pygltflib.Animation(name="performance")

    def channel(node: int, path: str, values: np.ndarray, kind: str) -> None:
        out = b.accessor(values.astype(np.float32), kind)
        anim.samplers.append(pygltflib.AnimationSampler(input=times, output=out,
                                                        interpolation="LINEAR"))
        anim.channels.append(pygltflib.AnimationChannel(
            sampler=len(anim.samplers) - 1,
            target=pygltflib.AnimationChannelTarget(node=node, path=path)))

    quats = _xyzw(posed.local)
    channel(root, "translation", posed.root, "VEC3")
    for j, node in enumerate(joint_nodes):
        channel(node, "rotation", quats[:, j], "VEC4")
    if bow_node is not None:
        channel(bow_node, "translation", posed.frog, "VEC3")
        bow_q = _xyzw(posed.bow)
        channel(bow_node, "rotation", bow_q, "VEC4")
        doc.nodes[bow_node].translation = [float(v) for v in posed.frog[0]]
        doc.nodes[bow_node].rotation = [float(v) for v in bow_q[0]]
    doc.animations.append(anim)

    doc.scenes.append(pygltflib.Scene(name=options.name, nodes=scene_nodes))
    doc.scene = 0
    doc.buffers.append(pygltflib.Buffer(byteLength=len(b.blob)))
    doc.set_binary_blob(bytes(b.blob))
    return doc


def glb_bytes(doc: pygltflib.GLTF2) -> bytes:
    return b"".join(doc.save_to_bytes())


def gltf_text(doc: pygltflib.GLTF2) -> str:
    """The JSON form with the buffer embedded as a base64 data URI (one self-contained file)."""
    blob = doc.binary_blob()
    doc.buffers[0].uri = ("data:application/octet-stream;base64,"
                          + base64.b64encode(blob).decode("ascii"))
    doc.set_binary_blob(None)
    try:
        return doc.gltf_to_json(separators=(",", ":"), indent=None)
    finally:
        doc.buffers[0].uri = None
        doc.set_binary_blob(blob)


def _audio_beside(path: Path, audio: Path | None) -> Path | None:
    """Where the recording goes beside the export (None: no audio)."""
    if audio is None:
        return None
    audio = Path(audio)
    if not audio.is_file():
        raise ExportError(f"{audio}: no such audio file")
    return path.with_name(path.stem + audio.suffix.lower())


def write(motion: Motion, path: Path, options: ExportOptions | None = None) -> Path:
    """Write `.glb` or `.gltf`; the audio, if any, is copied beside it."""
    options = options or ExportOptions()
    path = Path(path)
    beside = _audio_beside(path, options.audio)
    doc = build_gltf(motion, options, audio_uri=beside.name if beside else None)
    if path.suffix.lower() == ".glb":
        atomic.write_bytes(path, glb_bytes(doc))
    elif path.suffix.lower() == ".gltf":
        atomic.write_text(path, gltf_text(doc))
    else:
        raise ExportError(f"{path.name}: glTF files end in .glb or .gltf")
    if beside is not None and (not beside.exists()
                               or beside.resolve() != Path(options.audio).resolve()):
        atomic.write_with(beside, lambda tmp: shutil.copyfile(options.audio, tmp))
    return path
