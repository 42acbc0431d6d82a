"""Raw SPD motion capture (keypoints in mm, capture frame) moved into the instrument frame.

The capture's own cello keypoints are fitted per frame onto the project's cello by a rigid
Kabsch fit on the nut, bridge and end-pin points, so raw fingertips and bow markers can be
measured with the same metrics as any motion file.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from elgar_phys.geometry.cello import CelloGeometry, default_cello

# Layout of SPD's (T, 155, 3) keypoint array: COCO-WholeBody 0–132, then the instrument.
LEFT_HAND = slice(91, 112)
RIGHT_HAND = slice(112, 133)
HAND_TIPS = (4, 8, 12, 16, 20)  # thumb, index, middle, ring, pinky within a 21-point hand
CELLO = {"scroll_top": 133, "nut_l": 134, "nut_r": 135, "bridge_l": 136, "bridge_r": 137,
         "tail_gut": 138, "end_pin": 139}
BOW_FROG, BOW_TIP = 140, 141
CONTACT_POINT = 150


@dataclass
class AlignedCapture:
    keypoints: np.ndarray  # (T, 155, 3) m, instrument frame; NaN where missing
    residual_m: np.ndarray  # (T,) RMS of the Kabsch fit
    fps: float = 30.0

    @property
    def left_fingertips(self) -> np.ndarray:
        return self.keypoints[:, LEFT_HAND][:, list(HAND_TIPS)]

    @property
    def frog(self) -> np.ndarray:
        return self.keypoints[:, BOW_FROG]

    @property
    def tip(self) -> np.ndarray:
        return self.keypoints[:, BOW_TIP]

    @property
    def body_keypoints(self) -> np.ndarray:
        return self.keypoints[:, :133]


def kabsch(src: np.ndarray, dst: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rotation R and translation t minimising |R·src + t − dst| (rows are points)."""
    cs, cd = src.mean(0), dst.mean(0)
    u, _, vt = np.linalg.svd((src - cs).T @ (dst - cd))
    d = np.sign(np.linalg.det(vt.T @ u.T))
    r = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
    return r, cd - r @ cs


def align_capture(kp_mm: np.ndarray, geom: CelloGeometry | None = None, fps: float = 30.0
                  ) -> AlignedCapture:
    """Per-frame rigid fit of the captured cello onto `geom`; returns keypoints in metres."""
    geom = geom or default_cello()
    kp = np.asarray(kp_mm, dtype=np.float64) / 1000.0
    kp = np.where(np.all(kp == 0, axis=-1, keepdims=True), np.nan, kp)
    # Which captured nut/bridge side is the C string is decided by the better fit.
    targets = {"l_is_C": (geom.nut[0], geom.nut[3], geom.bridge[0], geom.bridge[3]),
               "l_is_A": (geom.nut[3], geom.nut[0], geom.bridge[3], geom.bridge[0])}
    src_idx = [CELLO["nut_l"], CELLO["nut_r"], CELLO["bridge_l"], CELLO["bridge_r"],
               CELLO["end_pin"]]
    best = None
    for mapping in targets.values():
        dst = np.stack([*mapping, geom.keypoints[6]])
        out = np.full_like(kp, np.nan)
        res = np.full(len(kp), np.nan)
        for f in range(len(kp)):
            src = kp[f, src_idx]
            if not np.all(np.isfinite(src)):
                continue
            r, t = kabsch(src, dst)
            out[f] = kp[f] @ r.T + t
            res[f] = np.sqrt(np.mean(np.sum((src @ r.T + t - dst) ** 2, axis=1)))
        if best is None or np.nanmedian(res) < np.nanmedian(best.residual_m):
            best = AlignedCapture(out, res, fps)
    return best
