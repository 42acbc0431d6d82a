"""A real client: Blender (the `bpy` wheel) imports the GLB, and one joint's world position at
three frames matches the project's FK. Blender's importer turns glTF's +Y up back into +Z up,
so its world coordinates are the project's."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from elgar_phys.export import ExportOptions, write_export
from elgar_phys.geometry.kinematics import BodyModel
from elgar_phys.geometry.skeleton import JOINT_INDEX
from elgar_phys.motion.file import demo_motion_path, load_motion


def test_blender_imports_the_armature(tmp_path):
    bpy = pytest.importorskip("bpy")
    pytest.importorskip("pygltflib")
    motion = load_motion(demo_motion_path())
    path = write_export(motion, tmp_path / "demo.glb", ExportOptions(capsules=True))
    fk = BodyModel.from_betas(motion.betas, dtype=torch.float64)(
        motion.rotation_matrices(), torch.as_tensor(motion.trans))

    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    # The importer maps glTF seconds to frames at the scene's rate.
    scene.render.fps = int(round(motion.fps))
    assert bpy.ops.import_scene.gltf(filepath=str(path)) == {"FINISHED"}
    armatures = [o for o in bpy.data.objects if o.type == "ARMATURE"]
    assert len(armatures) == 1
    arm = armatures[0]
    assert len(arm.pose.bones) == 55
    joint = "left_wrist"
    n = motion.num_frames
    for frame in (0, n // 2, n - 1):
        scene.frame_set(frame)
        head = np.array(arm.matrix_world @ arm.pose.bones[joint].head)
        err = np.linalg.norm(head - fk.joints[frame, JOINT_INDEX[joint]].numpy())
        assert err < 1e-3, (frame, err)
