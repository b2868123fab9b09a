"""Predictors: anything with `predict(batch) -> GMMPrediction`."""
