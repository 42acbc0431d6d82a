"""BVH export read back by the `bvh` parser from PyPI: the hierarchy it reads, posed by this
test's own BVH forward kinematics, lands every joint, the frog and the bow tip within 1 mm of the
project's FK."""

from __future__ import annotations

import numpy as np
import pytest
from export_motions import REAL_SAMPLE_FRAMES, project_fk, random_motion, real_sample

from elgar_phys.export import ExportOptions, write_export
from elgar_phys.geometry import skeleton
from elgar_phys.motion.file import Motion, demo_motion_path, load_motion

bvh = pytest.importorskip("bvh")

# BVH (+Y up, cm) back to the project's world (+Z up, m): the inverse of (x, y, z) -> (x, z, -y).
TO_WORLD = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]]) / 100.0


def _axis_rotation(axis: str, degrees: np.ndarray) -> np.ndarray:
    a = np.radians(degrees)
    c, s = np.cos(a), np.sin(a)
    one, zero = np.ones_like(a), np.zeros_like(a)
    rows = {"X": [[one, zero, zero], [zero, c, -s], [zero, s, c]],
            "Y": [[c, zero, s], [zero, one, zero], [-s, zero, c]],
            "Z": [[c, -s, zero], [s, c, zero], [zero, zero, one]]}[axis]
    return np.moveaxis(np.array(rows), (0, 1), (-2, -1))


class _Joint:
    def __init__(self, node, parent: _Joint | None):
        self.name = node.name
        self.parent = parent
        self.offset = np.array([float(v) for v in node["OFFSET"]])
        channels = node["CHANNELS"]
        self.channels = channels[1:1 + int(channels[0])]
        ends = list(node.filter("End"))
        self.end = np.array([float(v) for v in ends[0]["OFFSET"]]) if ends else None
        self.children = [_Joint(c, self) for c in node.filter("JOINT")]

    def walk(self):
        yield self
        for c in self.children:
            yield from c.walk()


def _pose_bvh(text: str) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray], float, int]:
    """(world joint positions (T,3) by name, End Site positions by joint name, frame time,
    frame count) of a BVH, composed here: R = R(ch1)·R(ch2)·R(ch3), the root's position
    channels added to its OFFSET."""
    mocap = bvh.Bvh(text)
    roots = [_Joint(r, None) for r in mocap.root.filter("ROOT")]
    frames = np.array(mocap.frames, dtype=np.float64)
    assert frames.shape == (mocap.nframes, sum(len(j.channels) for r in roots
                                                for j in r.walk()))
    pos: dict[str, np.ndarray] = {}
    rot: dict[str, np.ndarray] = {}
    ends: dict[str, np.ndarray] = {}
    col = 0
    for root in roots:
        for j in root.walk():
            values = frames[:, col:col + len(j.channels)]
            col += len(j.channels)
            local = np.broadcast_to(np.eye(3), (len(frames), 3, 3))
            shift = np.zeros((len(frames), 3))
            for k, ch in enumerate(j.channels):
                if ch.endswith("rotation"):
                    local = local @ _axis_rotation(ch[0], values[:, k])
                else:
                    shift[:, "XYZ".index(ch[0])] = values[:, k]
            if j.parent is None:
                pos[j.name] = j.offset + shift
                rot[j.name] = local
            else:
                p = j.parent.name
                pos[j.name] = pos[p] + rot[p] @ j.offset
                rot[j.name] = rot[p] @ local
            if j.end is not None:
                ends[j.name] = pos[j.name] + rot[j.name] @ j.end
    return pos, ends, mocap.frame_time, mocap.nframes


def _assert_round_trip(motion: Motion, path, frames) -> None:
    write_export(motion, path)
    pos, ends, frame_time, n = _pose_bvh(path.read_text())
    assert n == motion.num_frames
    assert frame_time == pytest.approx(1.0 / motion.fps, rel=1e-8)
    assert set(pos) == set(skeleton.JOINT_NAMES) | ({"bow"} if motion.bow_dir is not None
                                                     else set())
    fk = project_fk(motion)
    joints = np.stack([pos[n] for n in skeleton.JOINT_NAMES], 1) @ TO_WORLD.T
    err = np.abs(joints[frames] - fk.joints.numpy()[frames]).max()
    assert err < 1e-3, f"joints off by {err * 1e3:.3f} mm"
    tips = np.stack([ends[skeleton.JOINT_NAMES[j]] for j in skeleton.FINGERTIP_PARENTS], 1)
    err = np.abs(tips @ TO_WORLD.T - fk.fingertips.numpy())[frames].max()
    assert err < 1e-3, f"fingertips off by {err * 1e3:.3f} mm"
    if motion.bow_dir is not None:
        frog = pos["bow"] @ TO_WORLD.T
        tip = ends["bow"] @ TO_WORLD.T
        assert np.abs(frog - fk.frog.numpy())[frames].max() < 1e-3
        assert np.abs(tip - fk.tip.numpy())[frames].max() < 1e-3
    else:
        assert "bow" not in pos


def test_demo_round_trip(tmp_path):
    motion = load_motion(demo_motion_path())
    _assert_round_trip(motion, tmp_path / "demo.bvh", frames=[0, 11, 23, 35])


def test_random_motion_round_trip(tmp_path):
    motion = random_motion()
    _assert_round_trip(motion, tmp_path / "random.bvh", frames=slice(None))


def test_real_sample_round_trip(tmp_path, spd_dir):
    _assert_round_trip(real_sample(spd_dir), tmp_path / "cello01.bvh", REAL_SAMPLE_FRAMES)


def test_hierarchy_offsets_and_rest_pose(tmp_path):
    """OFFSETs are the betas' rest offsets in cm; channels as documented."""
    motion = random_motion(t=3)
    path = write_export(motion, tmp_path / "m.bvh")
    mocap = bvh.Bvh(path.read_text())
    rest = skeleton.rest_joints(motion.betas)
    for j in (4, 20, 37, 54):
        name, parent = skeleton.JOINT_NAMES[j], skeleton.PARENTS[j]
        np.testing.assert_allclose(mocap.joint_offset(name), (rest[j] - rest[parent]) * 100,
                                   atol=1e-5)
        assert mocap.joint_channels(name) == ["Zrotation", "Xrotation", "Yrotation"]
    assert mocap.joint_channels("pelvis")[:3] == ["Xposition", "Yposition", "Zposition"]
    assert len(mocap.get_joints_names()) == skeleton.NUM_JOINTS


def test_without_bow(tmp_path):
    motion = random_motion(t=4)
    _assert_round_trip(Motion(poses=motion.poses, trans=motion.trans, betas=motion.betas,
                              fps=motion.fps), tmp_path / "nobow.bvh", frames=slice(None))
    write_export(motion, tmp_path / "off.bvh", ExportOptions(bow=False))
    assert "ROOT bow" not in (tmp_path / "off.bvh").read_text()


def test_euler_channels_do_not_wrap(tmp_path):
    """A joint turning steadily through 180° keeps continuous angles (no 360° jumps)."""
    t = 50
    poses = np.zeros((t, 165))
    poses[:, 3 * 18 + 1] = np.linspace(2.5, 4.0, t)  # left elbow about y through pi
    motion = Motion(poses=poses, trans=np.zeros((t, 3)), betas=np.zeros(10))
    path = write_export(motion, tmp_path / "turn.bvh")
    rows = np.array(bvh.Bvh(path.read_text()).frames, dtype=np.float64)
    assert np.abs(np.diff(rows, axis=0)).max() < 10.0


def test_generated_motion_round_trip(tmp_path):
    from export_motions import generated_motion

    motion = generated_motion()
    n = motion.num_frames
    _assert_round_trip(motion, tmp_path / "generated.bvh", frames=[0, n // 2, n - 1])
