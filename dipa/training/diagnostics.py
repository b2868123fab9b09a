"""What a finished run's validation history says about its training, for the user.

A fine-tune on a short recording at too high a learning rate shrinks the mixture's spreads
until the model is over-confident: validation NLL climbs epoch after epoch while minFDE
stays put (docs/training.md, "Fine-tuning on a real recording"). The best checkpoint is
chosen by minFDE, so nothing else would tell.
"""

from __future__ import annotations

from itertools import pairwise

OVERCONFIDENT_EPOCHS = 3      # consecutive epochs of rising validation NLL
OVERCONFIDENT_RISE = 0.5      # nats of NLL gained over them at the last horizon
FLAT_MIN_FDE = 0.02           # while minFDE moved by less than this share


def overconfidence_note(epochs: list[dict]) -> str | None:
    """One line for the user when the last OVERCONFIDENT_EPOCHS epochs of a history
    (history.json's "epochs", each with "val" holding "minFDE" (m) and "NLL" by horizon in
    seconds) raised validation NLL at the last horizon every epoch, by at least
    OVERCONFIDENT_RISE in all, while minFDE changed by less than FLAT_MIN_FDE of itself;
    else None."""
    if len(epochs) < OVERCONFIDENT_EPOCHS:
        return None
    last = epochs[-OVERCONFIDENT_EPOCHS:]
    horizon = max(last[-1]["val"]["NLL"], key=float)
    nll = [e["val"]["NLL"][horizon] for e in last]
    fde = [e["val"]["minFDE"] for e in last]
    rising = all(b > a for a, b in pairwise(nll)) and nll[-1] - nll[0] >= OVERCONFIDENT_RISE
    if not rising or abs(fde[-1] - fde[0]) >= FLAT_MIN_FDE * fde[0]:
        return None
    return (f"note: validation NLL@{float(horizon):g}s rose in each of the last {OVERCONFIDENT_EPOCHS} epochs "
            f"({nll[0]:.2f} to {nll[-1]:.2f}) while minFDE stayed at {fde[-1]:.3f} m: the model is growing "
            "over-confident; a lower --lr (e.g. 0.0003) and, on a short recording, every frame (hz=10 in the "
            "data spec) keep its spreads (docs/training.md, \"Fine-tuning on a real recording\")")
