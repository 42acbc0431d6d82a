"""The motion file (npz and AMASS keys) and the positions a motion puts its body in."""
