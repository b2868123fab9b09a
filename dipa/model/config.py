"""Plain, serialisable configuration of a DiPA model (stored in every checkpoint)."""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields

from dipa.data.features import ATTRIBUTE_FEATURES, HISTORY_FEATURES
from dipa.errors import UserInputError

# DiPA, its ablations, and the paper's MFP baseline (another network: dipa.model.mfp)
MFP_VARIANT = "mfp-general"
VARIANTS: tuple[str, ...] = ("dipa", "standard-nll", "closest-mode", "posterior", MFP_VARIANT)
# Far above any useful network on this data (the paper's is 64 wide, 6 modes, 1 s + 3 s):
# beyond them a typo or a corrupt checkpoint would ask for hundreds of GB.
# The recipe's weight of a map-aware network's off-road term (dipa.model.losses.offroad_loss:
# the weight W_n it gives modes that leave the lanes); a training option
# (dipa.training.trainer.TrainConfig).
OFFROAD_LOSS_WEIGHT = 5.0
SIZE_LIMITS = {"modes": 64, "hidden": 2048, "history_frames": 600, "future_frames": 600,
               "history_features": 64, "attribute_features": 64}


@dataclass(frozen=True)
class DiPAConfig:
    """Sizes of the network and the constants of the training regime (paper Sec. III);
    `variant` names the loss ablation, or MFP_VARIANT for the MFP-general network."""

    history_frames: int = 10
    future_frames: int = 30
    history_features: int = len(HISTORY_FEATURES)
    attribute_features: int = len(ATTRIBUTE_FEATURES)
    modes: int = 6
    hidden: int = 64
    variant: str = "dipa"
    # lane context per agent (dipa.data.lane_context); False is the paper's map-free network
    lanes: bool = False
    # ego-conditioned: the ego's planned future is an input to every other agent's encoding
    # (dipa.model.network.DiPA.encode_plan); False predicts without a plan
    plan: bool = False
    k_r: float = 0.5
    k_n: float = 0.9
    sigma_min_m: float = 0.05
    # L_MSE divided by each instance's mean over modes (see losses.py); False is the
    # paper's raw m^2 term.
    normalise_mse: bool = True

    def __post_init__(self) -> None:
        if self.variant not in VARIANTS:
            raise UserInputError(f"variant {self.variant!r}: expected one of {', '.join(VARIANTS)}")
        for name, limit in SIZE_LIMITS.items():
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or not 1 <= value <= limit:
                raise UserInputError(f"model {name} {value!r}: must be a whole number from 1 to {limit}")
        for name in ("k_r", "k_n"):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or not 0.0 <= value <= 1.0:
                raise UserInputError(f"model {name} {value!r}: must be a number in [0, 1]")
        if not isinstance(self.sigma_min_m, (int, float)) or not 0.0 < self.sigma_min_m < 10.0:
            raise UserInputError(f"model sigma_min_m {self.sigma_min_m!r}: must be a number in (0, 10) m")
        for name in ("lanes", "plan"):
            if not isinstance(getattr(self, name), bool):
                raise UserInputError(f"model {name} {getattr(self, name)!r}: must be true or false")
        if self.plan and self.variant == MFP_VARIANT:
            raise UserInputError("an ego-conditioned network is a DiPA network; MFP-general takes no plan")
        if not isinstance(self.normalise_mse, bool):
            raise UserInputError(f"model normalise_mse {self.normalise_mse!r}: must be true or false")

    @property
    def training_k_r(self) -> float:
        """k_r of W_r = (1 - k_r) W_c + k_r W_p; the ablations fix it at 0 or 1."""
        return {"closest-mode": 0.0, "posterior": 1.0}.get(self.variant, self.k_r)

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> DiPAConfig:
        if not isinstance(d, dict):
            raise UserInputError(f"model config is a {type(d).__name__}, not a mapping of settings")
        known = {f.name for f in fields(cls)}
        unknown = set(d) - known
        if unknown:
            raise UserInputError(f"model config has unknown keys {sorted(unknown)}; was it written by another version?")
        return cls(**d)
