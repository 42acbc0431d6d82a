"""glTF export round trip: pygltflib parses the file, a small numpy walk of its node hierarchy
evaluates the animation at sample times, and the joints must land on the project's FK."""

from __future__ import annotations

import base64
from pathlib import Path

import numpy as np
import pytest
import torch

pygltflib = pytest.importorskip("pygltflib")

from elgar_phys.export import ExportError, ExportOptions, write_export  # noqa: E402
from elgar_phys.geometry import skeleton  # noqa: E402
from elgar_phys.geometry.bow import BowGeometry  # noqa: E402
from elgar_phys.geometry.kinematics import BodyModel  # noqa: E402
from elgar_phys.motion.file import (  # noqa: E402
    Motion,
    demo_motion_path,  # noqa: E402
    load_motion,
)

REFERENCE = Path(__file__).resolve().parents[2] / "shared" / "reference" / "spd_cello01"
# glTF (+Y up) back to the project's world (+Z up): the inverse of (x, y, z) -> (x, z, -y).
Y_UP_TO_Z_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
COMPONENTS = {5126: np.float32, 5123: np.uint16, 5125: np.uint32, 5121: np.uint8}
WIDTH = {"SCALAR": 1, "VEC3": 3, "VEC4": 4, "MAT4": 16}


class Reader:
    """Accessors, node transforms and animation samples of a parsed glTF document."""

    def __init__(self, doc, blob: bytes):
        self.doc, self.blob = doc, blob
        self.names = [n.name for n in doc.nodes]
        self.parent = {c: i for i, n in enumerate(doc.nodes) for c in (n.children or [])}
        self.animated: dict[tuple[int, str], np.ndarray] = {}
        for ch in doc.animations[0].channels:
            s = doc.animations[0].samplers[ch.sampler]
            self.animated[ch.target.node, ch.target.path] = self.read(s.output)
        self.times = self.read(doc.animations[0].samplers[0].input)[:, 0]

    def read(self, index: int) -> np.ndarray:
        acc = self.doc.accessors[index]
        view = self.doc.bufferViews[acc.bufferView]
        start = (view.byteOffset or 0) + (acc.byteOffset or 0)
        dtype = COMPONENTS[acc.componentType]
        n = acc.count * WIDTH[acc.type]
        return np.frombuffer(self.blob, dtype, n, start).reshape(acc.count, WIDTH[acc.type])

    def local(self, node: int, frame: int) -> np.ndarray:
        n = self.doc.nodes[node]
        t = self.animated.get((node, "translation"))
        t = t[frame] if t is not None else (n.translation or [0.0, 0.0, 0.0])
        q = self.animated.get((node, "rotation"))
        x, y, z, w = (q[frame] if q is not None else (n.rotation or [0.0, 0.0, 0.0, 1.0]))
        x, y, z, w = np.array([x, y, z, w], float) / np.linalg.norm([x, y, z, w])
        m = np.eye(4)
        m[:3, :3] = [[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]]
        m[:3, 3] = t
        return m

    def world(self, node: int, frame: int) -> np.ndarray:
        m = self.local(node, frame)
        while node in self.parent:
            node = self.parent[node]
            m = self.local(node, frame) @ m
        return m

    def joints_z_up(self, frame: int) -> np.ndarray:
        """(55, 3) world joint positions in the project's axes."""
        idx = [self.names.index(n) for n in skeleton.JOINT_NAMES]
        return np.array([self.world(i, frame)[:3, 3] for i in idx]) @ Y_UP_TO_Z_UP.T


def parse(path: Path) -> Reader:
    if path.suffix == ".glb":
        doc = pygltflib.GLTF2.load_binary(path)
        return Reader(doc, doc.binary_blob())
    doc = pygltflib.GLTF2.load_json(path)
    uri = doc.buffers[0].uri
    return Reader(doc, base64.b64decode(uri.split(",", 1)[1]))


def project_fk(motion: Motion):
    body = BodyModel.from_betas(motion.betas, dtype=torch.float64)
    bow = None if motion.bow_dir is None else torch.as_tensor(motion.bow_dir)
    return body(motion.rotation_matrices(), torch.as_tensor(motion.trans), bow)


def generated_like(seed: int = 3, frames: int = 40, fps: float = 60.0) -> Motion:
    """The demo motion resampled, with random joint offsets, body shape and placement."""
    rng = np.random.default_rng(seed)
    demo = load_motion(demo_motion_path())
    idx = np.linspace(0, demo.num_frames - 1, frames).round().astype(int)
    poses = demo.poses[idx] + rng.normal(0, 0.15, (frames, 165))
    bow = demo.bow_dir[idx] + rng.normal(0, 0.05, (frames, 3))
    return Motion(poses=poses, trans=demo.trans[idx] + rng.normal(0, 0.02, 3),
                  betas=rng.normal(0, 1.0, 10), fps=fps,
                  bow_dir=bow / np.linalg.norm(bow, axis=1, keepdims=True))


def assert_round_trip(motion: Motion, path: Path, frames: list[int]) -> Reader:
    reader = parse(path)
    fk = project_fk(motion)
    assert np.allclose(reader.times, np.arange(motion.num_frames) / motion.fps, atol=1e-5)
    for f in frames:
        err = np.linalg.norm(reader.joints_z_up(f) - fk.joints[f].numpy(), axis=1)
        assert err.max() < 1e-3, (f, skeleton.JOINT_NAMES[int(err.argmax())], err.max())
    if motion.bow_dir is not None and "bow" in reader.names:
        bow = reader.names.index("bow")
        for f in frames:
            m = reader.world(bow, f)
            frog = Y_UP_TO_Z_UP @ m[:3, 3]
            tip = Y_UP_TO_Z_UP @ (m @ [BowGeometry().length, 0.0, 0.0, 1.0])[:3]
            assert np.linalg.norm(frog - fk.frog[f].numpy()) < 1e-3
            assert np.linalg.norm(tip - fk.tip[f].numpy()) < 1e-3
    return reader


def test_demo_round_trip_glb(tmp_path):
    motion = load_motion(demo_motion_path())
    out = write_export(motion, tmp_path / "demo.glb", ExportOptions(capsules=True))
    n = motion.num_frames
    reader = assert_round_trip(motion, out, [0, n // 3, n // 2, n - 1])
    assert set(skeleton.JOINT_NAMES) <= set(reader.names)
    assert {"bow", "cello", "cellist_capsules"} <= set(reader.names)
    for mesh in reader.doc.meshes:  # glTF requires unit normals
        for prim in mesh.primitives:
            normals = reader.read(prim.attributes.NORMAL)
            assert np.abs(np.linalg.norm(normals, axis=1) - 1).max() < 1e-5, mesh.name
    skin = reader.doc.skins[0]
    assert [reader.names[j] for j in skin.joints] == list(skeleton.JOINT_NAMES)
    # Node hierarchy is the SMPL-X tree.
    for j, p in enumerate(skeleton.PARENTS):
        node = reader.names.index(skeleton.JOINT_NAMES[j])
        if p >= 0:
            assert reader.names[reader.parent[node]] == skeleton.JOINT_NAMES[p]


def test_generated_like_round_trip_gltf_at_its_rate(tmp_path):
    motion = generated_like()
    out = write_export(motion, tmp_path / "gen.gltf", ExportOptions(cello=False))
    reader = assert_round_trip(motion, out, [0, 7, 21, motion.num_frames - 1])
    assert "cello" not in reader.names
    assert reader.doc.asset.extras["fps"] == 60.0


def test_upright_rest_pose_and_skin_bind(tmp_path):
    """Static node transforms are the T-pose: +Y up (head above pelvis), rest offsets from the
    motion's betas; the inverse bind matrices undo that pose."""
    motion = generated_like(seed=5, frames=3)
    reader = parse(write_export(motion, tmp_path / "rest.glb", ExportOptions(cello=False)))
    reader.animated.clear()
    rest = skeleton.rest_joints(motion.betas)
    idx = [reader.names.index(n) for n in skeleton.JOINT_NAMES]
    posed = np.array([reader.world(i, 0)[:3, 3] for i in idx])
    assert np.abs(posed - rest).max() < 1e-6
    ibm = reader.read(reader.doc.skins[0].inverseBindMatrices).reshape(-1, 4, 4)
    assert np.abs(ibm[:, 3, :3] + rest).max() < 1e-6  # column-major: translation in row 3


def test_no_bow_and_capsules_off_by_default(tmp_path):
    motion = generated_like(frames=5)
    reader = parse(write_export(motion, tmp_path / "x.glb", ExportOptions(bow=False)))
    assert "bow" not in reader.names and "cellist_capsules" not in reader.names


def test_thirty_seconds_stay_small(tmp_path):
    demo = load_motion(demo_motion_path())
    reps = int(np.ceil(900 / demo.num_frames))
    motion = Motion(poses=np.tile(demo.poses, (reps, 1))[:900],
                    trans=np.tile(demo.trans, (reps, 1))[:900], betas=demo.betas, fps=30.0,
                    bow_dir=np.tile(demo.bow_dir, (reps, 1))[:900])
    out = write_export(motion, tmp_path / "long.glb", ExportOptions(capsules=True))
    assert out.stat().st_size < 4_000_000


def test_audio_copied_beside(tmp_path):
    audio = tmp_path / "rec.wav"
    audio.write_bytes(b"RIFF-not-really")
    motion = generated_like(frames=4)
    out = write_export(motion, tmp_path / "perf.glb", ExportOptions(audio=audio, cello=False))
    assert (tmp_path / "perf.wav").read_bytes() == audio.read_bytes()
    assert parse(out).doc.asset.extras["audio"] == "perf.wav"
    with pytest.raises(ExportError):
        write_export(motion, tmp_path / "b.glb", ExportOptions(audio=tmp_path / "missing.wav"))
    assert not (tmp_path / "b.glb").exists()


def test_unknown_suffix_writes_nothing(tmp_path):
    with pytest.raises(ExportError):
        write_export(generated_like(frames=3), tmp_path / "x.fbx")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.skipif(not (REFERENCE / "cello01_smplx.npz").is_file(),
                    reason="../shared/reference is absent")
def test_real_sample_round_trip(tmp_path):
    motion = load_motion(REFERENCE / "cello01_smplx.npz")
    out = write_export(motion, tmp_path / "cello01.glb")
    assert_round_trip(motion, out, [0, 100, 333, motion.num_frames - 1])


def test_cli_export_and_its_errors(tmp_path, capsys):
    from elgar_phys.cli import main
    from elgar_phys.export.html import web_assets_present

    demo = str(demo_motion_path())
    html = ["--html", str(tmp_path / "a.html")] if web_assets_present() else []
    assert main(["export", demo, "-o", str(tmp_path / "a.glb"), "--capsules", *html]) == 0
    assert_round_trip(load_motion(demo), tmp_path / "a.glb", [0, 5])
    written = sorted(p.name for p in tmp_path.iterdir())
    assert written == (["a.glb", "a.html"] if html else ["a.glb"])
    capsys.readouterr()
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a motion")
    glb = ["-o", str(tmp_path / "x.glb")]
    for argv in (["export", demo, "-o", str(tmp_path / "x.fbx")],
                 ["export", str(bad), *glb],
                 ["export", demo, *glb, "--html", str(tmp_path / "x.htm")],
                 ["export", demo, *glb, "--audio", str(tmp_path / "no.wav")],
                 ["export", demo]):
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and err.startswith("elgar-phys: error:"), err
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([*written, "bad.npz"])


def test_generated_motion_round_trip_glb(tmp_path):
    from export_motions import generated_motion

    motion = generated_motion()
    out = write_export(motion, tmp_path / "generated.glb")
    n = motion.num_frames
    assert_round_trip(motion, out, [0, n // 2, n - 1])
