"""Predictors: anything with `predict(batch) -> GMMPrediction`."""

# the specs the command line takes (dipa.predictors.registry reads them); here, without
# torch, so that a command's --help can list them
PREDICTOR_SCHEMES = ("cv", "cv:PARAMS.json", "dipa (the shipped map-aware model)",
                     "dipa-mapfree (the shipped map-free model)", "dipa:CHECKPOINT",
                     "NAME (an installed plugin)", "py:MODULE:FACTORY[?key=value]", "LABEL=SPEC (any of them)")
