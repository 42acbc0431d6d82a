"""`check`, `refine` and `generate --refine` with warp and torch on CUDA give what the CPU gives.

Skipped unless torch and warp both reach a CUDA device. The MuJoCo replay runs on the CPU on
either device, so only the warp queries (check) and the solve (refine) move.
"""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest
import torch

from elgar_phys.audio.targets import targets_for_motion
from elgar_phys.check.measure import CheckConfig, check_motion
from elgar_phys.cli import main
from elgar_phys.geometry.cello import default_cello
from elgar_phys.geometry.rotations import axis_angle_to_matrix
from elgar_phys.motion.file import Motion, demo_motion_path, load_motion, save_motion
from elgar_phys.physics.refine import RefineConfig, refine_motion


def _warp_has_cuda() -> bool:
    try:
        import warp as wp

        from elgar_phys.scene.warp_runtime import init_warp
    except ImportError:
        return False
    init_warp()
    return wp.is_cuda_available()


pytestmark = pytest.mark.skipif(not torch.cuda.is_available() or not _warp_has_cuda(),
                                reason="needs a CUDA device in torch and in warp")

CUDA = "cuda"
GEOM = default_cello()
BOW_INTO_CELLO = range(10, 18)
MAX_DEPTH_GAP_MM = 0.1


@pytest.fixture(scope="module")
def demo() -> Motion:
    return load_motion(demo_motion_path())


@pytest.fixture(scope="module")
def faulty(demo) -> Motion:
    """The demo with the bow tilted about the frog into the cello for a few frames, so some
    pair classes have depth to compare."""
    bow = demo.bow_dir.copy()
    for f in BOW_INTO_CELLO:
        axis = np.cross(bow[f], GEOM.axis_front)
        axis /= np.linalg.norm(axis)
        bow[f] = axis_angle_to_matrix(torch.as_tensor(axis * 0.25)).numpy() @ bow[f]
    fields = {k: getattr(demo, k) for k in ("poses", "trans", "betas", "fps",
                                            "contact_string", "contact_fraction")}
    return Motion(**fields, bow_dir=bow)


def _assert_same_check(cpu, cuda) -> None:
    assert cuda.passed == cpu.passed
    assert [f.split(":")[0] for f in cuda.failures] == [f.split(":")[0] for f in cpu.failures]
    assert cuda.classes.keys() == cpu.classes.keys()
    for cls, stats in cpu.classes.items():
        assert abs(cuda.classes[cls]["max_mm"] - stats["max_mm"]) < MAX_DEPTH_GAP_MM, cls
        gap = np.abs(np.asarray(cuda.series[f"depth_mm/{cls}"])
                     - np.asarray(cpu.series[f"depth_mm/{cls}"])).max()
        assert gap < MAX_DEPTH_GAP_MM, (cls, gap)
    for key in ("fcd_mm", "bsd_mm", "implied_pitch_accuracy"):  # positions: CPU on both
        assert cuda.summary.get(key) == cpu.summary.get(key)


@pytest.mark.parametrize("which", ["demo", "faulty"])
def test_check_on_cuda_gives_the_cpu_verdict(which, request):
    motion = request.getfixturevalue(which)
    targets = targets_for_motion(motion)
    cpu = check_motion(motion, targets, config=CheckConfig(device="cpu"))
    cuda = check_motion(motion, targets, config=CheckConfig(device=CUDA))
    if which == "faulty":
        assert cpu.classes["bow-cello"]["max_mm"] > 2.0  # the planted fault is seen
    _assert_same_check(cpu, cuda)


def test_check_command_on_cuda(tmp_path):
    """`check --device cuda` of the demo file, against the recording beside it."""
    reports = {}
    for device in ("cpu", CUDA):
        out = tmp_path / f"{device}.json"
        code = main(["check", str(demo_motion_path()), "--device", device, "--json", str(out)])
        reports[device] = (code, json.loads(out.read_text()))
    assert reports[CUDA][0] == reports["cpu"][0]
    cpu, cuda = reports["cpu"][1], reports[CUDA][1]
    assert cuda["passed"] == cpu["passed"]
    assert [f.split(":")[0] for f in cuda["failures"]] == [f.split(":")[0]
                                                          for f in cpu["failures"]]
    for cls, stats in cpu["classes"].items():
        assert abs(cuda["classes"][cls]["max_mm"] - stats["max_mm"]) < MAX_DEPTH_GAP_MM


@pytest.fixture(scope="module")
def shifted(demo) -> Motion:
    """The demo asked to play a semitone higher in its first half: the left hand must move."""
    f0 = targets_for_motion(demo).f0_hz.copy()
    f0[: len(f0) // 2] *= 2.0 ** (1.0 / 12.0)
    return replace(demo, f0=f0)


def test_refine_on_cuda_does_what_it_does_on_the_cpu(shifted):
    targets = targets_for_motion(shifted)
    before = check_motion(shifted, targets, config=CheckConfig(with_mujoco=False))
    assert not before.passed
    results = {}
    for device in ("cpu", CUDA):
        refined, info = refine_motion(shifted, targets, RefineConfig(
            steps=60, check_every=10, min_steps=0, device=device))
        # Judged on the CPU alike, so only the solve's device differs.
        after = check_motion(refined, targets, config=CheckConfig(with_mujoco=False),
                             thresholds=RefineConfig().thresholds)
        results[device] = (info, after)
    (cpu_info, cpu_after), (cuda_info, cuda_after) = results["cpu"], results[CUDA]
    assert cuda_info.passed == cpu_info.passed
    assert cuda_after.passed == cpu_after.passed
    assert len(cuda_after.failures) <= len(before.failures)
    assert cuda_after.summary["fcd_mm"] < before.summary["fcd_mm"]
    assert cuda_after.summary["implied_pitch_accuracy"] >= before.summary[
        "implied_pitch_accuracy"]


def test_refine_command_on_cuda(shifted, tmp_path):
    given, out = tmp_path / "shifted.npz", tmp_path / "refined.npz"
    save_motion(shifted, given)
    code = main(["refine", str(given), "-o", str(out), "--device", CUDA, "--steps", "60",
                 "--no-mujoco"])
    assert code == 0
    refined = load_motion(out)
    assert refined.num_frames == shifted.num_frames
    assert not np.allclose(refined.poses, shifted.poses)


def test_generate_refine_on_cuda_runs_end_to_end(tmp_path):
    motion, report = tmp_path / "m.npz", tmp_path / "m.json"
    code = main(["generate", "-o", str(motion), "--device", CUDA, "--refine",
                 "--refine-steps", "20", "--steps", "4", "--json", str(report)])
    assert code == 0
    written = load_motion(motion)
    assert written.num_frames > 0 and np.isfinite(written.poses).all()
    data = json.loads(report.read_text())
    assert data["summary"]["pitch_source"].startswith("audio:crepe")
    assert set(data["classes"]) >= {"hand-cello_body", "bow-cello", "body-chair"}
