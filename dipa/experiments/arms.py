"""The augmentation experiment's arms and variant labels, apart from the experiment (which
needs torch) so that the command's checks and --help load neither."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Arm:
    name: str
    slug: str                        # its run folders: runs/<slug>-<variant>-seed<N>
    synthetic_share: float | None    # of each batch; None: the plan's mix share
    pretrained: bool = False         # starts from the synthetic-only model of its seed


# Synthetic only comes first: it is the pre-trained model that fine-tuning starts from.
ARMS: tuple[Arm, ...] = (
    Arm("synthetic only", "synthetic_only", 1.0),
    Arm("real only", "real_only", 0.0),
    Arm("mix", "mix", None),
    Arm("pretrain + fine-tune", "pretrain_finetune", 0.0, pretrained=True),
)
ARM_SLUGS: tuple[str, ...] = tuple(a.slug for a in ARMS)
# a variant label with this suffix ('dipa+map') is the variant's map-aware network
MAP_SUFFIX = "+map"
