"""USD export (`.usda` text, `.usdc` or `.usd` binary crate) with `usd-core`.

Stage: metres (`metersPerUnit` 1) and +Z up, the project's own world, so nothing is turned;
`timeCodesPerSecond` and `framesPerSecond` are the motion's rate, time code t is frame t.

Under the default prim (`ExportOptions.name`):
- `Performer` (SkelRoot) with `Skeleton`: the 55 SMPL-X joints, their joint paths built from
  `skeleton.PARENTS` and `jointNames` the SMPL-X names. Rest and bind pose: the SMPL-X T-pose with
  flat hands for the motion's betas, in SMPL-X's canonical frame (+Y up, +Z forward) at its
  origin, every joint's rest rotation the identity. `Animation` (SkelAnimation) holds, per
  frame, each joint's local rotation and its rest offset as translation; the root (pelvis) has
  the world orientation and position, so the skeleton's joints land on the project's FK.
- `Bow` (Xform, animated by one matrix per frame): origin at the frog, x frog→tip along the
  hair, z toward the stick; its hair and stick as capsules. Absent without a bow.
- `Cello`: the instrument's meshes (`cello.cello_meshes`) and its four strings as curves, static.
- `Audio` (SpatialAudio, non-spatial, from time code 0) naming the recording, by a path relative
  to the file, when `ExportOptions.audio` is given.
- `Capsules` (with `ExportOptions.capsules`): the physics' capsule body, one Xform per joint
  animated to that joint's world frame, holding its capsules and palm boxes as native gprims.
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from pathlib import Path

import numpy as np
import torch

from elgar_phys.core import atomic
from elgar_phys.export import ExportError, ExportOptions
from elgar_phys.export.posing import Z_UP, PosedMotion, pose_for_export
from elgar_phys.geometry import skeleton
from elgar_phys.geometry.bow import BowGeometry, bow_segments
from elgar_phys.geometry.cello import CelloGeometry, default_cello
from elgar_phys.geometry.rotations import matrix_to_quaternion
from elgar_phys.motion.file import Motion

try:
    from pxr import Gf, Sdf, Tf, Usd, UsdGeom, UsdMedia, UsdSkel, Vt
except ImportError:  # reported when a USD file is asked for
    Usd = None


def joint_paths() -> list[str]:
    """UsdSkel joint tokens: each SMPL-X joint's path of names from the pelvis."""
    paths: list[str] = []
    for j, parent in enumerate(skeleton.PARENTS):
        name = skeleton.JOINT_NAMES[j]
        paths.append(name if parent < 0 else f"{paths[parent]}/{name}")
    return paths


def _matrices(rotations: np.ndarray, translations: np.ndarray) -> Vt.Matrix4dArray:
    """USD's row-vector matrices of x -> R x + t, for (N, 3, 3) R and (N, 3) t."""
    m = np.zeros((len(rotations), 4, 4))
    m[:, :3, :3] = np.swapaxes(rotations, -1, -2)
    m[:, 3, :3] = translations
    m[:, 3, 3] = 1.0
    return Vt.Matrix4dArray.FromNumpy(m)


def _matrix(rotation: np.ndarray, translation: np.ndarray) -> Gf.Matrix4d:
    return _matrices(rotation[None], np.asarray(translation)[None])[0]


def _xyzw(rotations: np.ndarray) -> np.ndarray:
    wxyz = matrix_to_quaternion(torch.as_tensor(rotations)).numpy()
    return np.ascontiguousarray(wxyz[..., [1, 2, 3, 0]], dtype=np.float32)


def _animate(attribute: Usd.Attribute, values: Iterable[object]) -> None:
    """One time sample per frame (time code = frame), authored in one change block: setting
    values there is safe, and it spares a change notice per sample."""
    with Sdf.ChangeBlock():
        for t, value in enumerate(values):
            attribute.Set(value, Usd.TimeCode(t))


def _skeleton(stage: Usd.Stage, root: Sdf.Path, posed: PosedMotion) -> None:
    skel_root = UsdSkel.Root.Define(stage, root.AppendChild("Performer"))
    skel = UsdSkel.Skeleton.Define(stage, skel_root.GetPath().AppendChild("Skeleton"))
    joints = Vt.TokenArray(joint_paths())
    rest = posed.rest
    parents = np.asarray(skeleton.PARENTS)
    offsets = rest - np.where(parents[:, None] >= 0, rest[np.maximum(parents, 0)], 0.0)
    eye = np.broadcast_to(np.eye(3), (skeleton.NUM_JOINTS, 3, 3))
    skel.CreateJointsAttr(joints)
    skel.CreateJointNamesAttr(Vt.TokenArray(list(skeleton.JOINT_NAMES)))
    skel.CreateRestTransformsAttr(_matrices(eye, offsets))
    skel.CreateBindTransformsAttr(_matrices(eye, rest))

    anim = UsdSkel.Animation.Define(stage, skel.GetPath().AppendChild("Animation"))
    anim.CreateJointsAttr(joints)
    anim.CreateScalesAttr(Vt.Vec3hArray([Gf.Vec3h(1.0, 1.0, 1.0)] * skeleton.NUM_JOINTS))
    rotations = anim.CreateRotationsAttr()
    translations = anim.CreateTranslationsAttr()
    quats = _xyzw(posed.local)
    trans = np.broadcast_to(offsets, (len(quats), *offsets.shape)).astype(np.float32)
    trans[:, 0] = posed.root
    _animate(rotations, (Vt.QuatfArray.FromNumpy(q) for q in quats))
    _animate(translations, (Vt.Vec3fArray.FromNumpy(v) for v in trans))
    UsdSkel.BindingAPI.Apply(skel.GetPrim()).CreateAnimationSourceRel().SetTargets(
        [anim.GetPath()])
    UsdSkel.BindingAPI.Apply(skel_root.GetPrim()).CreateSkeletonRel().SetTargets(
        [skel.GetPath()])


def _capsule_along(stage: Usd.Stage, path: Sdf.Path, start: np.ndarray, end: np.ndarray,
                   radius: float) -> None:
    """A capsule from `start` to `end` in its parent's frame (USD capsules lie on one axis)."""
    axis = end - start
    length = float(np.linalg.norm(axis))
    x = axis / length if length > 1e-9 else np.array([1.0, 0.0, 0.0])  # a sphere
    hint = np.array([0.0, 0.0, 1.0]) if abs(x[2]) < 0.9 else np.array([0.0, 1.0, 0.0])
    z = hint - (hint @ x) * x
    z /= np.linalg.norm(z)
    frame = np.stack([x, np.cross(z, x), z], -1)
    capsule = UsdGeom.Capsule.Define(stage, path)
    capsule.CreateAxisAttr(UsdGeom.Tokens.x)
    capsule.CreateHeightAttr(length)
    capsule.CreateRadiusAttr(radius)
    capsule.AddTransformOp().Set(_matrix(frame, (start + end) / 2))


def _bow(stage: Usd.Stage, root: Sdf.Path, posed: PosedMotion, bow: BowGeometry) -> None:
    xform = UsdGeom.Xform.Define(stage, root.AppendChild("Bow"))
    _animate(xform.AddTransformOp().GetAttr(), _matrices(posed.bow, posed.frog))
    for seg in bow_segments(bow):
        _capsule_along(stage, xform.GetPath().AppendChild(seg.name), np.asarray(seg.start),
                       np.asarray(seg.end), seg.radius)


def _capsule_body(stage: Usd.Stage, root: Sdf.Path, posed: PosedMotion) -> None:
    """The collision shapes on per-joint Xforms that follow each joint's world frame."""
    caps, boxes = skeleton.collision_shapes(posed.rest)
    group = UsdGeom.Xform.Define(stage, root.AppendChild("Capsules"))
    frames: dict[int, UsdGeom.Xform] = {}

    def frame(j: int) -> Sdf.Path:
        if j not in frames:
            xform = UsdGeom.Xform.Define(stage, group.GetPath().AppendChild(
                skeleton.JOINT_NAMES[j]))
            _animate(xform.AddTransformOp().GetAttr(),
                     _matrices(posed.world_rotations[:, j], posed.joints[:, j]))
            frames[j] = xform
        return frames[j].GetPath()

    for c in caps:
        _capsule_along(stage, frame(c.body).AppendChild(c.name), np.asarray(c.start),
                       np.asarray(c.end), c.radius)
    for b in boxes:
        cube = UsdGeom.Cube.Define(stage, frame(b.body).AppendChild(b.name))
        cube.CreateSizeAttr(1.0)
        cube.AddTranslateOp().Set(Gf.Vec3d(*b.center))
        cube.AddScaleOp().Set(Gf.Vec3f(*(2.0 * np.asarray(b.half_size))))


def _cello(stage: Usd.Stage, root: Sdf.Path, cello: CelloGeometry) -> None:
    from elgar_phys.geometry.cello_mesh import cello_meshes  # needs trimesh, as the meshes do

    group = UsdGeom.Xform.Define(stage, root.AppendChild("Cello"))
    for name, mesh in cello_meshes(cello).items():
        prim = UsdGeom.Mesh.Define(stage, group.GetPath().AppendChild(name))
        prim.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(mesh.vertices.astype(np.float32)))
        prim.CreateFaceVertexCountsAttr(Vt.IntArray([3] * len(mesh.faces)))
        prim.CreateFaceVertexIndicesAttr(Vt.IntArray(mesh.faces.reshape(-1).tolist()))
        prim.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
        prim.CreateOrientationAttr(UsdGeom.Tokens.rightHanded)  # trimesh winds outward CCW
        prim.CreateExtentAttr(Vt.Vec3fArray.FromNumpy(mesh.bounds.astype(np.float32)))
    strings = UsdGeom.BasisCurves.Define(stage, group.GetPath().AppendChild("strings"))
    points = np.stack([cello.nut, cello.bridge], 1).reshape(-1, 3)
    strings.CreateTypeAttr(UsdGeom.Tokens.linear)
    strings.CreateCurveVertexCountsAttr(Vt.IntArray([2] * len(cello.nut)))
    strings.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(points.astype(np.float32)))
    strings.CreateWidthsAttr(Vt.FloatArray([float(d) for d in np.repeat(2 * cello.string_radius,
                                                                          2)]))
    strings.SetWidthsInterpolation(UsdGeom.Tokens.vertex)


def _audio(stage: Usd.Stage, root: Sdf.Path, audio: Path, out: Path) -> None:
    if not audio.is_file():
        raise ExportError(f"{audio}: no such recording")
    prim = UsdMedia.SpatialAudio.Define(stage, root.AppendChild("Audio"))
    relative = os.path.relpath(audio.resolve(), out.resolve().parent)
    prim.CreateFilePathAttr(Sdf.AssetPath(Path(relative).as_posix()))
    prim.CreateAuralModeAttr(UsdMedia.Tokens.nonSpatial)
    prim.CreatePlaybackModeAttr(UsdMedia.Tokens.onceFromStart)
    # startTime is left at its default, time code 0: an authored timecode value would need a
    # newer crate version than many USD readers open.
    prim.CreateMediaOffsetAttr(0.0)


def build_stage(motion: Motion, path: Path, options: ExportOptions | None = None
                ) -> Usd.Stage:
    """The stage of `motion` in memory; `path` is where it will be written (for the audio's
    relative path)."""
    if Usd is None:
        raise ExportError("USD export needs the `usd-core` package: pip install usd-core")
    options = options or ExportOptions()
    cello, bow = default_cello(), BowGeometry()
    posed = pose_for_export(motion, cello, bow, axes=Z_UP)
    stage = Usd.Stage.CreateInMemory()
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z)
    stage.SetTimeCodesPerSecond(motion.fps)
    stage.SetFramesPerSecond(motion.fps)
    stage.SetStartTimeCode(0)
    stage.SetEndTimeCode(motion.num_frames - 1)
    root = UsdGeom.Xform.Define(stage, Sdf.Path("/" + Tf.MakeValidIdentifier(options.name)))
    stage.SetDefaultPrim(root.GetPrim())
    _skeleton(stage, root.GetPath(), posed)
    if options.bow and posed.bow is not None:
        _bow(stage, root.GetPath(), posed, bow)
    if options.cello:
        _cello(stage, root.GetPath(), cello)
    if options.capsules:
        _capsule_body(stage, root.GetPath(), posed)
    if options.audio is not None:
        _audio(stage, root.GetPath(), Path(options.audio), path)
    return stage


def write(motion: Motion, path: str | Path, options: ExportOptions | None = None) -> Path:
    """Write `motion` as USD at `path` (the suffix picks text or crate); returns the path."""
    path = Path(path)
    stage = build_stage(motion, path, options)
    with atomic.atomic_path(path) as tmp:
        if not stage.GetRootLayer().Export(str(tmp)):
            raise ExportError(f"{path}: USD could not write the file")
    return path
