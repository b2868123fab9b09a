"""Where the shipped models and baseline parameters live (made as assets/README.md says)."""

from importlib.resources import files

ASSETS = files("dipa_sumo") / "assets"
SHIPPED_MODEL = ASSETS / "dipa_map_synthetic.pt"        # a bare `dipa`: map-aware
SHIPPED_MAPFREE_MODEL = ASSETS / "dipa_synthetic.pt"    # a bare `dipa-mapfree`: the paper's network
SHIPPED_MODELS = {"dipa": SHIPPED_MODEL, "dipa-mapfree": SHIPPED_MAPFREE_MODEL}
SHIPPED_CV = ASSETS / "cv_synthetic.json"   # also what a plain `cv` uses in simulate and demo


def with_shipped_model(spec: str) -> str:
    """A predictor spec with a bare `dipa` or `dipa-mapfree` expanded to its shipped checkpoint."""
    return f"dipa:{SHIPPED_MODELS[spec]}" if spec in SHIPPED_MODELS else spec
