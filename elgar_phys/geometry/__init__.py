"""The bodies in the scene as numbers: the SMPL-X skeleton, rotations, forward kinematics, the
cello, its meshes and the bow, and the one definition of each distance.
"""
