"""Where the shipped model and baseline parameters live (made as assets/README.md says)."""

from importlib.resources import files

ASSETS = files("dipa_sumo") / "assets"
SHIPPED_MODEL = ASSETS / "dipa_synthetic.pt"
SHIPPED_CV = ASSETS / "cv_synthetic.json"   # also what a plain `cv` uses in simulate and demo
