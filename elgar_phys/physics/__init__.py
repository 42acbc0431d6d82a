"""The one physics objective and what uses it: inverse kinematics, guided sampling and refinement."""
