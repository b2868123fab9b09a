"""Training loop: sampling (with per-source mixing), validation, checkpoints, resume."""
