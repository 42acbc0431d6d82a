import numpy as np
import pytest
import torch

from elgar_phys.geometry import skeleton
from elgar_phys.geometry.kinematics import BodyModel


def _random_pose(t: int, seed: int = 0, scale: float = 0.4) -> tuple[torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    aa = torch.randn(t, 55, 3, generator=g, dtype=torch.float64) * scale
    trans = torch.randn(t, 3, generator=g, dtype=torch.float64) * 0.1
    return aa, trans


def test_rest_pose_reproduces_rest_joints():
    body = BodyModel.from_betas(dtype=torch.float64)
    fk = body(torch.zeros(1, 55, 3, dtype=torch.float64), torch.zeros(1, 3, dtype=torch.float64))
    np.testing.assert_allclose(fk.joints[0].numpy(), skeleton.rest_joints(), atol=1e-12)


def test_betas_change_the_skeleton():
    tall = skeleton.rest_joints(np.array([2.0] + [0.0] * 9))
    short = skeleton.rest_joints(np.array([-2.0] + [0.0] * 9))
    height = lambda j: j[skeleton.JOINT_INDEX["head"], 1] - j[skeleton.JOINT_INDEX["left_ankle"], 1]  # noqa: E731
    assert abs(height(tall) - height(short)) > 0.05


def test_bones_keep_their_length_under_rotation():
    body = BodyModel.from_betas(dtype=torch.float64)
    aa, trans = _random_pose(8)
    fk = body(aa, trans)
    parents = np.array(skeleton.PARENTS)
    rest = skeleton.rest_joints()
    for j in range(1, 55):
        got = (fk.joints[:, j] - fk.joints[:, parents[j]]).norm(dim=-1)
        np.testing.assert_allclose(got, np.linalg.norm(rest[j] - rest[parents[j]]), atol=1e-12)


def test_bow_tip_is_a_bow_length_from_the_frog():
    body = BodyModel.from_betas(dtype=torch.float64)
    aa, trans = _random_pose(4)
    bow = torch.randn(4, 3, dtype=torch.float64) * 3
    fk = body(aa, trans, bow)
    np.testing.assert_allclose((fk.tip - fk.frog).norm(dim=-1), body.bow.length, atol=1e-12)
    frog = fk.joints[:, list(skeleton.FROG_JOINTS)].mean(1)
    np.testing.assert_allclose(fk.frog, frog, atol=1e-12)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_dtypes_agree_and_gradients_flow(dtype):
    aa, trans = _random_pose(3)
    ref = BodyModel.from_betas(dtype=torch.float64)(aa, trans)
    x = aa.to(dtype).requires_grad_(True)
    fk = BodyModel.from_betas(dtype=dtype)(x, trans.to(dtype))
    assert fk.joints.dtype == dtype
    np.testing.assert_allclose(fk.fingertips.detach().double(), ref.fingertips, atol=1e-5)
    fk.fingertips.sum().backward()
    assert x.grad is not None and torch.isfinite(x.grad).all() and x.grad.abs().sum() > 0


@pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device")
def test_cuda_matches_cpu():
    aa, trans = _random_pose(3)
    cpu = BodyModel.from_betas(dtype=torch.float32)(aa, trans)
    gpu = BodyModel.from_betas(dtype=torch.float32, device="cuda")(aa.cuda(), trans.cuda())
    np.testing.assert_allclose(gpu.joints.cpu(), cpu.joints, atol=1e-5)


def test_batch_shape_is_free():
    aa, trans = _random_pose(6)
    body = BodyModel.from_betas(dtype=torch.float64)
    flat = body(aa, trans)
    batched = body(aa.reshape(2, 3, 55, 3), trans.reshape(2, 3, 3))
    np.testing.assert_allclose(batched.joints.reshape(6, 55, 3), flat.joints, atol=1e-12)


def test_smplx_model_option_uses_the_packages_joints(monkeypatch, tmp_path):
    """With the user's SMPL-X files, joints come from `smplx` (stubbed here: no model files)."""
    import sys
    import types

    expected = skeleton.rest_joints() + 0.01

    class FakeOutput:
        joints = torch.as_tensor(np.concatenate([expected, np.zeros((72, 3))]))[None]

    class FakeModel:
        def __call__(self, betas, return_full_pose):
            assert betas.shape == (1, 10)
            return FakeOutput()

    fake = types.SimpleNamespace(create=lambda *a, **k: FakeModel())
    monkeypatch.setitem(sys.modules, "smplx", fake)
    body = BodyModel.from_betas(None, smplx_model_dir=str(tmp_path), dtype=torch.float64)
    np.testing.assert_allclose(body.joints_rest_np, expected, atol=1e-12)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_level_by_level_fk_equals_joint_by_joint(dtype):
    body = BodyModel.from_betas(dtype=dtype)
    aa, trans = _random_pose(16, seed=5)
    from elgar_phys.geometry.rotations import axis_angle_to_matrix

    rot = axis_angle_to_matrix(aa).to(dtype).requires_grad_(True)
    fk = body(rot, trans.to(dtype))
    R, P = body.forward_joint_by_joint(rot, trans.to(dtype))
    assert torch.equal(fk.rotations, R) and torch.equal(fk.joints, P)
    w = torch.randn(P.shape, generator=torch.Generator().manual_seed(1), dtype=dtype)
    (g_levels,) = torch.autograd.grad((fk.joints * w).sum(), rot)
    (g_joints,) = torch.autograd.grad((P * w).sum(), rot)
    torch.testing.assert_close(g_levels, g_joints)
