"""Real captured performances brought into the project's frames: SPD keypoints, normalisation, SPD-GEN."""
