"""`ctra-fit --data SPEC --out ctra.json`: fit the hypotheses' priors and the spread on data."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import torch

from ctra_predictor.model import HYPOTHESES, CTRAPredictor, default_spread


def fit(predictor: CTRAPredictor, batch) -> CTRAPredictor:
    """Priors: how often each hypothesis ends closest to the target's realised position
    (one added to each, so none is ruled out); spread per step: the RMS error per axis of
    the closest hypothesis, over the steps observed."""
    paths = predictor.rollouts(batch, targets_only=True)[:, 0]                # [N, K, Tf, 2]
    future, mask = batch.future[:, 0], batch.future_mask[:, 0]
    full = mask.all(-1)
    end_error = (paths[:, :, -1] - future[:, None, -1]).norm(dim=-1)           # [N, K]
    best = end_error[full].argmin(-1)
    counts = torch.bincount(best, minlength=predictor.k).double() + 1.0
    closest = paths[torch.arange(len(paths)), end_error.argmin(-1)]            # [N, Tf, 2]
    sq = ((closest - future) ** 2).sum(-1) * mask                               # [N, Tf]
    spread = (sq.sum(0) / (2 * mask.sum(0).clamp_min(1))).sqrt().clamp_min(0.05)
    return CTRAPredictor((counts / counts.sum()).tolist(), spread.tolist())


def main(argv: list[str] | None = None) -> int:
    from dipa.data.batch import collate
    from dipa.data.datasets import load_instances
    from dipa.data.specs import parse_spec

    p = argparse.ArgumentParser(prog="ctra-fit", description=__doc__)
    p.add_argument("--data", required=True, help="a dipa-sumo data spec, e.g. interaction:data/?split=train")
    p.add_argument("--out", type=Path, required=True, help="parameters JSON for `example?params=...`")
    p.add_argument("--k", type=int, default=len(HYPOTHESES), help="hypotheses (1-5)")
    args = p.parse_args(argv)
    instances = load_instances(parse_spec(args.data))
    start = CTRAPredictor([1.0] * args.k, default_spread(instances.future.shape[2]))
    fitted = fit(start, collate(instances, lanes=False))
    tmp = args.out.with_name(args.out.name + ".tmp")
    tmp.write_text(json.dumps(fitted.to_json(), indent=1))
    tmp.replace(args.out)
    print(f"fitted on {len(instances)} instances: priors {[round(p, 3) for p in fitted.priors.tolist()]}, "
          f"spread at the horizon {fitted.spread_m[-1]:.2f} m; wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
