"""Where the shipped model and baseline parameters live (made as assets/README.md says)."""

from importlib.resources import files

ASSETS = files("dipa_sumo") / "assets"
SHIPPED_MODEL = ASSETS / "dipa_synthetic.pt"
SHIPPED_CV = ASSETS / "cv_synthetic.json"   # also what a plain `cv` uses in simulate and demo


def with_shipped_model(spec: str) -> str:
    """A predictor spec with a bare `dipa` expanded to the shipped checkpoint."""
    return f"dipa:{SHIPPED_MODEL}" if spec == "dipa" else spec
