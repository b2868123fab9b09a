"""Constant turn rate and acceleration with K manoeuvre hypotheses: a dipa-sumo plugin."""

from ctra_predictor.model import CTRAPredictor, make_predictor

__all__ = ["CTRAPredictor", "make_predictor"]
