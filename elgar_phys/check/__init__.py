"""The verdict on a motion: measuring it in the scene, the paper's metrics, realism and the
report.
"""
