"""Pictures of a motion: offscreen frames, videos and the interactive viewer."""
