"""FK of the shared real sample puts the left hand on the strings."""

import numpy as np
import torch

from elgar_phys.geometry.cello import default_cello
from elgar_phys.geometry.kinematics import BodyModel
from elgar_phys.motion.file import load_motion


def nearest_left_fingertip_to_string_mm(spd_dir) -> np.ndarray:
    m = load_motion(spd_dir / "cello01_smplx.npz")
    fk = BodyModel.from_betas(m.betas, dtype=torch.float64)(
        m.rotation_matrices(), torch.as_tensor(m.trans))
    left_tips = fk.fingertips[:, :5].numpy()
    return default_cello().distance_to_string(left_tips).min(axis=(1, 2)) * 1e3


def test_left_fingertip_median_within_10mm_of_a_string(spd_dir):
    d = nearest_left_fingertip_to_string_mm(spd_dir)
    print(f"\nnearest left fingertip to nearest string: median {np.median(d):.2f} mm "
          f"(p10 {np.percentile(d, 10):.2f}, p90 {np.percentile(d, 90):.2f})")
    assert np.median(d) <= 10.0
