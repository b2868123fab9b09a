"""The DiPA network, its losses (the paper's training regime) and checkpoints."""
