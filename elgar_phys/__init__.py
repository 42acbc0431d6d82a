"""elgar-phys: audio-driven whole-body cello performance motion, physics-checked in MuJoCo."""

__version__ = "0.1.0"
