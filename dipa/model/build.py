"""One place that builds the network a config names: DiPA, or the MFP-general baseline."""

from __future__ import annotations

from torch import nn

from dipa.errors import UserInputError
from dipa.model import mfp, network
from dipa.model.config import MFP_VARIANT, DiPAConfig

# Parameters of the largest network built: the paper's has about 0.2 M; beyond this a
# checkpoint or a typo would allocate gigabytes before anything else could go wrong.
MAX_PARAMETERS = 20_000_000


def parameter_count(cfg: DiPAConfig) -> int:
    """The number of parameters build_network(cfg) has, from its layer sizes."""
    return mfp.parameter_count(cfg) if cfg.variant == MFP_VARIANT else network.parameter_count(cfg)


def check_size(cfg: DiPAConfig) -> None:
    """One UserInputError for a config whose network would exceed MAX_PARAMETERS, before
    any memory is allocated for it."""
    count = parameter_count(cfg)
    if count > MAX_PARAMETERS:
        raise UserInputError(f"a network of hidden {cfg.hidden}, {cfg.modes} modes and {cfg.history_frames} + "
                             f"{cfg.future_frames} frames has {count / 1e6:.0f} M parameters, above "
                             f"{MAX_PARAMETERS / 1e6:.0f} M; choose a smaller --hidden or window")


def build_network(cfg: DiPAConfig) -> nn.Module:
    """The network of `cfg.variant` (freshly initialised), after check_size."""
    check_size(cfg)
    return mfp.MFPGeneral(cfg) if cfg.variant == MFP_VARIANT else network.DiPA(cfg)
