"""Synthetic performances: the seated rest pose and the IK performer that plays given targets."""
