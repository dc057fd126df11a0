"""Training: the compiled epoch, replay, curriculum, device layout, run directory and checkpoints."""
