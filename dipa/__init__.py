"""DiPA: probabilistic multi-modal interactive trajectory prediction (no SUMO inside)."""

__version__ = "0.2.0.dev0"
