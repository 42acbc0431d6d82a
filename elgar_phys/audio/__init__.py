"""From a recording to what the model and the check read: decoding, the f0 track, the model's
features and the playing targets.
"""
