"""USD export read back through pxr's own UsdSkel: the skeleton's joint world transforms, the
bow's, the stage metadata, the cello meshes and the audio prim."""

from __future__ import annotations

import numpy as np
import pytest
from export_motions import REAL_SAMPLE_FRAMES, project_fk, random_motion, real_sample

from elgar_phys.export import ExportOptions, write_export
from elgar_phys.geometry import skeleton
from elgar_phys.motion.file import Motion, demo_motion_path, load_motion

pxr = pytest.importorskip("pxr")
from pxr import Usd, UsdGeom, UsdMedia, UsdSkel  # noqa: E402

DEMO_WAV = demo_motion_path().with_suffix(".wav")


def _skel_joints(stage: Usd.Stage, frames) -> tuple[list[str], np.ndarray]:
    """(joint names, (F, 55, 3) world joint positions) by UsdSkel.Cache's skeleton query."""
    root = UsdSkel.Root(stage.GetPrimAtPath("/cellist/Performer"))
    cache = UsdSkel.Cache()
    cache.Populate(root, Usd.PrimDefaultPredicate)
    query = cache.GetSkelQuery(UsdSkel.Skeleton(stage.GetPrimAtPath(
        "/cellist/Performer/Skeleton")))
    assert query and query.GetAnimQuery()  # the skeleton and its bound animation
    names = list(UsdSkel.Skeleton(query.GetPrim()).GetJointNamesAttr().Get())
    out = []
    for t in frames:
        xforms = query.ComputeJointWorldTransforms(UsdGeom.XformCache(Usd.TimeCode(t)))
        out.append([np.array(m.ExtractTranslation()) for m in xforms])
    return names, np.array(out)


def _round_trip(motion: Motion, path, frames, options: ExportOptions | None = None):
    options = options or ExportOptions()
    write_export(motion, path, options)
    stage = Usd.Stage.Open(str(path))
    assert UsdGeom.GetStageMetersPerUnit(stage) == 1.0
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.z
    assert stage.GetTimeCodesPerSecond() == motion.fps
    assert stage.GetEndTimeCode() == motion.num_frames - 1
    names, joints = _skel_joints(stage, frames)
    assert names == list(skeleton.JOINT_NAMES)
    fk = project_fk(motion)
    err = np.abs(joints - fk.joints.numpy()[frames]).max()
    assert err < 1e-3, f"joints off by {err * 1e3:.3f} mm"
    bow = stage.GetPrimAtPath("/cellist/Bow")
    if motion.bow_dir is None or not options.bow:
        assert not bow.IsValid()
    else:
        for t in frames:
            m = np.array(UsdGeom.Xformable(bow).ComputeLocalToWorldTransform(Usd.TimeCode(t)))
            frog, along = m[3, :3], m[0, :3]  # row-vector matrices: origin and local x
            assert np.abs(frog - fk.frog.numpy()[t]).max() < 1e-3
            tip = frog + fk.tip.numpy()[t] - fk.frog.numpy()[t]
            np.testing.assert_allclose(frog + 0.75 * along, tip, atol=1e-3)
    return stage


@pytest.mark.parametrize("suffix", [".usda", ".usdc", ".usd"])
def test_demo_round_trip(tmp_path, suffix):
    motion = load_motion(demo_motion_path())
    stage = _round_trip(motion, tmp_path / f"demo{suffix}", frames=[0, 11, 23, 35])
    text = suffix == ".usda"
    assert (tmp_path / f"demo{suffix}").read_bytes().startswith(b"#usda" if text else b"PXR-USDC")
    assert stage.GetDefaultPrim().GetName() == "cellist"


def test_random_motion_round_trip(tmp_path):
    motion = random_motion()
    _round_trip(motion, tmp_path / "random.usdc", frames=list(range(motion.num_frames)))


def test_real_sample_round_trip(tmp_path, spd_dir):
    _round_trip(real_sample(spd_dir), tmp_path / "cello01.usdc", REAL_SAMPLE_FRAMES)


def test_cello_meshes_and_audio(tmp_path):
    from elgar_phys.geometry.cello_mesh import cello_meshes

    motion = random_motion(t=3)
    sub = tmp_path / "out"
    sub.mkdir()
    stage = _round_trip(motion, sub / "m.usda", frames=[0, 2],
                        options=ExportOptions(audio=DEMO_WAV))
    for name, mesh in cello_meshes().items():
        prim = UsdGeom.Mesh(stage.GetPrimAtPath(f"/cellist/Cello/{name}"))
        points = np.array(prim.GetPointsAttr().Get())
        np.testing.assert_allclose(points, mesh.vertices, atol=1e-6)
        assert len(prim.GetFaceVertexCountsAttr().Get()) == len(mesh.faces)
    audio = UsdMedia.SpatialAudio(stage.GetPrimAtPath("/cellist/Audio"))
    asset = audio.GetFilePathAttr().Get()
    assert asset.resolvedPath and open(asset.resolvedPath, "rb").read(4) == b"RIFF"
    assert audio.GetAuralModeAttr().Get() == UsdMedia.Tokens.nonSpatial
    assert audio.GetStartTimeAttr().Get() == 0


def test_crate_stays_at_the_widely_read_version(tmp_path):
    """No value in the file forces usd-core to upgrade the crate past 0.8 (which older USD
    readers cannot open)."""
    path = write_export(random_motion(t=2), tmp_path / "m.usdc", ExportOptions(audio=DEMO_WAV))
    major, minor = path.read_bytes()[8:10]
    assert (major, minor) <= (0, 8)


def test_options_leave_out_bow_and_cello(tmp_path):
    motion = random_motion(t=2)
    stage = _round_trip(motion, tmp_path / "bare.usda", frames=[0, 1],
                        options=ExportOptions(bow=False, cello=False))
    assert not stage.GetPrimAtPath("/cellist/Cello").IsValid()
    assert not stage.GetPrimAtPath("/cellist/Audio").IsValid()


def test_missing_audio_is_refused_and_nothing_written(tmp_path):
    from elgar_phys.export import ExportError

    out = tmp_path / "m.usda"
    with pytest.raises(ExportError, match="no such recording"):
        write_export(random_motion(t=2), out, ExportOptions(audio=tmp_path / "none.wav"))
    assert list(tmp_path.iterdir()) == []


def test_capsule_body_follows_the_joints(tmp_path):
    """Each capsule's ends, from the stage's own transforms, sit where the FK puts them."""
    motion = random_motion(t=4)
    stage = _round_trip(motion, tmp_path / "caps.usdc", frames=[0, 3],
                        options=ExportOptions(capsules=True, cello=False))
    fk = project_fk(motion)
    caps, boxes = skeleton.collision_shapes(skeleton.rest_joints(motion.betas))
    for t in (0, 3):
        cache = UsdGeom.XformCache(Usd.TimeCode(t))
        for c in caps:
            prim = stage.GetPrimAtPath(f"/cellist/Capsules/{skeleton.JOINT_NAMES[c.body]}/{c.name}")
            capsule = UsdGeom.Capsule(prim)
            m = np.array(cache.GetLocalToWorldTransform(prim))
            half = capsule.GetHeightAttr().Get() / 2 * m[0, :3]
            R, p = fk.rotations.numpy()[t, c.body], fk.joints.numpy()[t, c.body]
            np.testing.assert_allclose(m[3, :3] - half, p + R @ np.array(c.start), atol=1e-6)
            np.testing.assert_allclose(m[3, :3] + half, p + R @ np.array(c.end), atol=1e-6)
            assert capsule.GetRadiusAttr().Get() == pytest.approx(c.radius)
        for b in boxes:
            prim = stage.GetPrimAtPath(f"/cellist/Capsules/{skeleton.JOINT_NAMES[b.body]}/{b.name}")
            m = np.array(cache.GetLocalToWorldTransform(prim))
            R, p = fk.rotations.numpy()[t, b.body], fk.joints.numpy()[t, b.body]
            np.testing.assert_allclose(m[3, :3], p + R @ np.array(b.center), atol=1e-6)


def test_generated_motion_round_trip(tmp_path):
    from export_motions import generated_motion

    motion = generated_motion()
    n = motion.num_frames
    _round_trip(motion, tmp_path / "generated.usdc", frames=[0, n // 2, n - 1])
