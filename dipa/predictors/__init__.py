"""Predictors: anything with `predict(batch) -> GMMPrediction`."""

from dipa.errors import UserInputError

# the specs the command line takes (dipa.predictors.registry reads them); here, without
# torch, so that a command's --help can list them
PREDICTOR_SCHEMES = ("cv", "cv:PARAMS.json", "dipa (the shipped map-aware model)",
                     "dipa-mapfree (the shipped map-free model)", "dipa:CHECKPOINT")


def refuse_repeated(specs: list[str]) -> None:
    """One UserInputError for a predictor spec named more than once."""
    for i, text in enumerate(specs):
        if text in specs[:i]:
            raise UserInputError(f"predictor {text!r} is given twice; name each predictor once")
