"""Real captured performances in the project's frames: SPD keypoints, normalisation into a
motion, and the SPD-GEN release.
"""
