"""The one physics objective and what uses it: inverse kinematics, contact IK, sampling
guidance and refinement.
"""
