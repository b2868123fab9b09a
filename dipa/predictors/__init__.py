"""Predictors: anything with `predict(batch) -> GMMPrediction`."""

# the specs the command line takes (dipa.predictors.registry reads them); here, without
# torch, so that a command's --help can list them
PREDICTOR_SCHEMES = ("cv", "cv:PARAMS.json", "dipa (the shipped model)", "dipa:CHECKPOINT")
