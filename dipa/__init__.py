"""DiPA: probabilistic multi-modal interactive trajectory prediction (no SUMO inside)."""

__version__ = "0.1.0"
