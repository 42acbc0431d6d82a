import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from elgar_phys.geometry import rotations as R


@pytest.fixture
def aa() -> torch.Tensor:
    g = torch.Generator().manual_seed(0)
    v = torch.randn(256, 3, generator=g, dtype=torch.float64)
    angle = torch.rand(256, 1, generator=g, dtype=torch.float64) * 3.1
    v = v / v.norm(dim=-1, keepdim=True) * angle
    v[0] = 0.0
    v[1] = 1e-9
    return v


def test_matrix_matches_scipy(aa):
    ours = R.axis_angle_to_matrix(aa).numpy()
    ref = Rotation.from_rotvec(aa.numpy()).as_matrix()
    np.testing.assert_allclose(ours, ref, atol=1e-12)


def test_quaternion_wxyz_matches_scipy(aa):
    q = R.axis_angle_to_quaternion(aa).numpy()
    ref = Rotation.from_rotvec(aa.numpy()).as_quat()  # xyzw
    ref = np.concatenate([ref[:, 3:], ref[:, :3]], 1)
    ref *= np.sign(ref[:, :1] + 1e-300)
    np.testing.assert_allclose(q, ref, atol=1e-10)


def test_round_trips(aa):
    m = R.axis_angle_to_matrix(aa)
    np.testing.assert_allclose(R.matrix_to_axis_angle(m), aa, atol=1e-9)
    np.testing.assert_allclose(R.rot6d_to_matrix(R.matrix_to_rot6d(m)), m, atol=1e-12)
    np.testing.assert_allclose(R.quaternion_to_matrix(R.matrix_to_quaternion(m)), m, atol=1e-12)
    np.testing.assert_allclose(R.rot6d_to_axis_angle(R.axis_angle_to_rot6d(aa)), aa, atol=1e-9)


def test_rot6d_of_any_vector_is_a_rotation():
    m = R.rot6d_to_matrix(torch.randn(100, 6, dtype=torch.float64))
    eye = torch.eye(3, dtype=torch.float64).expand(100, 3, 3)
    np.testing.assert_allclose(m.transpose(-1, -2) @ m, eye, atol=1e-12)
    np.testing.assert_allclose(torch.linalg.det(m), 1.0, atol=1e-12)


def test_gradient_finite_at_identity():
    aa = torch.zeros(4, 3, dtype=torch.float64, requires_grad=True)
    R.axis_angle_to_matrix(aa).sum().backward()
    assert torch.isfinite(aa.grad).all()
