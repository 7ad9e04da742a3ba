"""Studies: the main job's story, the multi-robot study and its report."""
