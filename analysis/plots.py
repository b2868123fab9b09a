"""Figures a researcher would put in a paper: metrics against horizon, online timelines, the
k_n trade-off and training curves. Every function writes one PNG and returns the figure
(closed, but with its data, so tests can check what was drawn)."""

from __future__ import annotations

import zlib
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from dipa.data.interaction import WALKER_TYPES
from dipa.data.tracks import FRAME_DT_S

COLOURS = plt.rcParams["axes.prop_cycle"].by_key()["color"]
# The same predictor keeps its colour in every report: fixed for the common ones, and a
# stable hash of the label for the rest.
_FIXED_COLOURS = {"dipa": COLOURS[0], "cv": COLOURS[1]}


def predictor_colour(name: str) -> str:
    """Colour of a predictor label in every figure ('run/dipa' is coloured as 'dipa')."""
    base = name.rsplit("/", 1)[-1] if name.rsplit("/", 1)[-1] in _FIXED_COLOURS else name
    if base in _FIXED_COLOURS:
        return _FIXED_COLOURS[base]
    return COLOURS[2 + zlib.crc32(base.encode()) % (len(COLOURS) - 2)]


def save_figure(fig: Figure, path: Path) -> Figure:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=110, bbox_inches="tight")    # a long suptitle or label stays inside the image
    plt.close(fig)
    return fig


def plot_horizon(methods: dict[str, dict], path: Path, title: str = "") -> Figure:
    """predRMS and NLL against horizon with methods overlaid, and minADE / minFDE / MR bars;
    each with its 95 % interval (bands and error bars) where the metrics carry ci95."""
    fig, axes = plt.subplots(1, 3, figsize=(14, 4))
    for name, m in methods.items():
        secs = [float(s) for s in m["predRMS"]]
        c = predictor_colour(name)
        ci = m.get("ci95") or {}
        axes[0].plot(secs, list(m["predRMS"].values()), "o-", color=c, label=name)
        axes[1].plot(secs, list(m["NLL"].values()), "o-", color=c, label=f"{name} (capped)")
        axes[1].plot(secs, list(m["NLL_raw"].values()), "x:", color=c, alpha=0.6)
        for ax, key in ((axes[0], "predRMS"), (axes[1], "NLL")):
            band = [ci.get(key, {}).get(s) for s in m[key]]
            if band and all(band):
                ax.fill_between(secs, [b[0] for b in band], [b[1] for b in band], color=c, alpha=0.2, lw=0)
    axes[0].set(xlabel="horizon (s)", ylabel="predRMS (m)", title="most probable mode, RMS error")
    axes[1].set(xlabel="horizon (s)", ylabel="NLL (ln m$^{-2}$)", title="NLL (solid: capped at σ=0.1 m; dotted: raw)")
    names = list(methods)
    x = np.arange(3)
    width = 0.8 / max(len(names), 1)
    for i, name in enumerate(names):
        m = methods[name]
        ci = m.get("ci95") or {}
        keys = ("minADE", "minFDE", "MR")
        vals = [m[k] or 0.0 for k in keys]
        err = np.array([[v - ci[k][0], ci[k][1] - v] if ci.get(k) else [0.0, 0.0] for k, v in zip(keys, vals)]).T
        axes[2].bar(x + i * width, vals, width, color=predictor_colour(name), label=f"{name}, K={m['K']}",
                    yerr=err.clip(0) if ci else None, capsize=3)
    axes[2].set_xticks(x + width * (len(names) - 1) / 2, ["minADE (m)", "minFDE (m)", "MR (>2 m)"])
    axes[2].set_title("closest-mode metrics" + (", 95 % intervals" if any(m.get("ci95") for m in methods.values())
                                                else ""))
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    if title:
        fig.suptitle(title)
    return save_figure(fig, path)


def plot_timeline(online: dict, path: Path) -> Figure:
    """Rolling (60 s window) minFDE and NLL over simulated time, one line per predictor; the
    NLL is each prediction's mean over its known future steps (0.1 to 3 s)."""
    fig, axes = plt.subplots(1, 2, figsize=(12, 4))
    horizon_s = online["run"]["future_frames"] * FRAME_DT_S
    for name, m in online["predictors"].items():
        t = [p["time_s"] for p in m["timeline"]]
        c = predictor_colour(name)
        axes[0].plot(t, [p["rolling_minFDE"] for p in m["timeline"]], color=c, label=name)
        axes[1].plot(t, [p["rolling_NLL"] for p in m["timeline"]], color=c, label=name)
    axes[0].set(xlabel="simulated time (s)", ylabel="rolling minFDE (m)", title="online minFDE, last 60 s")
    axes[1].set(xlabel="simulated time (s)", ylabel="rolling NLL (ln m$^{-2}$)",
                title=f"online NLL (capped), mean over steps 0.1-{horizon_s:g} s, last 60 s")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(f"{online['run']['scenario']}, seed {online['run']['seed']}")
    return save_figure(fig, path)


def plot_kn_tradeoff(k_n: np.ndarray, pred_rms_last: np.ndarray, nll_last: np.ndarray, horizon_s: float,
                     path: Path, name: str, model_k_n: float | None = None) -> Figure:
    """predRMS and NLL at the last step as k_n sweeps 0...1 (paper Fig. 6); the model's own
    k_n (its W_o) as a dotted vertical line."""
    fig, ax = plt.subplots(figsize=(6, 4))
    if model_k_n is not None:
        ax.axvline(model_k_n, color="grey", linestyle=":", label=f"model's k_n = {model_k_n:g}")
        ax.legend(fontsize=8, loc="center left")
    ax.plot(k_n, pred_rms_last, "o-", color=COLOURS[0])
    ax.set_xlabel("k_n  (0: W_s, trajectory weight; 1: W_n, spatial weight)")
    ax.set_ylabel(f"predRMS at {horizon_s:.0f} s (m)", color=COLOURS[0])
    twin = ax.twinx()
    twin.plot(k_n, nll_last, "s--", color=COLOURS[1])
    twin.set_ylabel(f"NLL at {horizon_s:.0f} s (ln m$^{{-2}}$)", color=COLOURS[1])
    ax.set_title(f"k_n trade-off, {name}")
    ax.grid(alpha=0.3)
    return save_figure(fig, path)


def plot_training(history: list[dict], path: Path, title: str) -> Figure:
    """Per epoch: the training loss (and its terms where recorded), validation minADE /
    minFDE with the best epoch marked, and validation NLL at the last second."""
    epochs = [h["epoch"] for h in history]
    fig, axes = plt.subplots(1, 3, figsize=(15, 4))
    axes[0].plot(epochs, [h["train_loss"] for h in history], "o-", color="black", label="total")
    if all("loss_terms" in h for h in history):
        labels = {"spatial": "L_spatial", "mse": "L_MSE", "dist": "L_dist", "offroad": "off-road W_n"}
        # the off-road term of runs without it (map-free, or written before it existed) is not drawn
        drawn = [t for t in labels if t in ("spatial", "mse", "dist") or any(h["loss_terms"].get(t) for h in history)]
        for i, term in enumerate(drawn):
            axes[0].plot(epochs, [h["loss_terms"][term] for h in history], ".--", color=COLOURS[i],
                         label=labels[term])
    axes[0].set(xlabel="epoch", ylabel="training loss (mean over batches)", title="training loss")
    axes[0].legend(fontsize=8)
    fde = [h["val"]["minFDE"] for h in history]
    axes[1].plot(epochs, [h["val"]["minADE"] for h in history], "o-", label="val minADE")
    axes[1].plot(epochs, fde, "s-", label="val minFDE")
    best = int(np.argmin(fde))
    axes[1].plot(epochs[best], fde[best], "*", markersize=14, color="gold", markeredgecolor="black",
                 label=f"best epoch {epochs[best]} (best.pt)")
    n_val = history[-1]["val"].get("n_instances")
    axes[1].set(xlabel="epoch", ylabel="m", title=f"validation ({n_val} instances)")
    axes[1].legend(fontsize=8)
    last_s = list(history[-1]["val"]["NLL"])[-1]
    axes[2].plot(epochs, [h["val"]["NLL"][last_s] for h in history], "o-", color=COLOURS[2])
    axes[2].set(xlabel="epoch", ylabel="ln m$^{-2}$", title=f"validation NLL at {last_s} s (capped at σ = 0.1 m)")
    for ax in axes:
        ax.grid(alpha=0.3)
        # epochs are whole: each one ticked while they are few, else whole-number ticks
        ax.set_xlim(min(epochs) - 0.5, max(epochs) + 0.5)
        if len(epochs) <= 12:
            ax.set_xticks(epochs)
        else:
            ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    fig.suptitle(title)
    return save_figure(fig, path)


def plot_augmentation(summary: list[dict], path: Path, rows: list[dict] | None = None) -> Figure:
    """minFDE and NLL at 3 s per training recipe (mean ± std over seeds, and folds, as error
    bars); the cv reference as a dashed line. With the rows of a cross-validated experiment,
    a third panel gives each recipe's minFDE per fold (mean over seeds): whether a recipe
    wins on every fold, not only on average."""
    arms = [s for s in summary if s["variant"] != "cv"]
    labels = [s["arm"] if len({a["variant"] for a in arms}) == 1 else f"{s['arm']}\n{s['variant']}" for s in arms]
    folds = sorted({r["fold"] for r in rows or [] if r.get("fold") is not None})
    fig, axes = plt.subplots(1, 3 if len(folds) > 1 else 2, figsize=(18 if len(folds) > 1 else 12, 4.5))
    for ax, key, label in ((axes[0], "minFDE", "minFDE (m)"), (axes[1], "NLL@3.0", "NLL at 3 s (ln m$^{-2}$)")):
        ax.bar(range(len(arms)), [s["mean"][key] for s in arms], yerr=[s["std"][key] for s in arms],
               capsize=5, color=[COLOURS[i % len(COLOURS)] for i in range(len(arms))])
        for s in summary:
            if s["variant"] == "cv":
                ax.axhline(s["mean"][key], color="grey", linestyle="--", label=s["arm"])
        ax.set_xticks(range(len(arms)), labels, rotation=15, fontsize=8)
        ax.set(ylabel=label)
        ax.grid(alpha=0.3, axis="y")
        if ax.get_legend_handles_labels()[0]:   # the cv line, when the experiment has its row
            ax.legend(fontsize=8)
    if len(folds) > 1:
        ax = axes[2]
        for i, (s, label) in enumerate(zip(arms, labels)):
            per_fold = [np.mean([r["metrics"]["minFDE"] for r in rows if (r["arm"], r["variant"], r.get("fold"))
                                 == (s["arm"], s["variant"], f)]) for f in folds]
            ax.plot(folds, per_fold, marker="o", color=COLOURS[i % len(COLOURS)], label=label.replace("\n", ", "))
        ax.set(xlabel="cross-validation fold (its own test blocks)", ylabel="minFDE (m), mean over seeds",
               xticks=folds)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    seeds, n_folds = max(s["n_seeds"] for s in arms), max(s.get("n_folds", 1) for s in arms)
    runs = f"{seeds} seeds" + (f" x {n_folds} cross-validation folds" if n_folds > 1 else "")
    fig.suptitle(f"real evaluation set; same step budget per recipe; mean ± std over {runs}")
    return save_figure(fig, path)


def plot_realism(result: dict, path: Path, samples: dict[str, tuple[np.ndarray, np.ndarray]] | None = None) -> Figure:
    """One panel per quantity of realism.json: real and synthetic ECDFs as steps, each with
    its sample count, and the quantity's W1 / real std (and its floor) in the title. With
    `samples` ({quantity: (real, synthetic)}) the ECDFs are exact; without, they are drawn
    from the JSON's quantiles."""
    quantities = {k: v for k, v in result["quantities"].items() if v.get("quantiles") or v.get("percentiles")}
    floor = result.get("floor", {}).get("quantities", {})
    cols = 4
    rows = max(1, -(-len(quantities) // cols))
    fig, axes = plt.subplots(rows, cols, figsize=(4 * cols, 3.2 * rows), squeeze=False)
    for ax, (name, q) in zip(axes.ravel(), quantities.items()):
        for side, colour in (("real", "black"), ("synthetic", COLOURS[1])):
            if samples is not None:
                x = np.sort(samples[name][0 if side == "real" else 1])
                y = np.arange(1, len(x) + 1) / len(x)
                # the ECDF at 20 000 evenly spaced ranks at most: exact there, the same picture
                ranks = np.unique(np.linspace(0, len(x) - 1, min(len(x), 20_000)).astype(int))
                x, y = x[ranks], y[ranks]
            else:
                x = np.asarray((q.get("quantiles") or q["percentiles"])[side])
                y = np.linspace(0.0, 1.0, len(x))
            ax.plot(x, y, color=colour, drawstyle="steps-post", label=f"{side} (n={q['n_' + side]})")
        quantiles = q.get("quantiles") or q["percentiles"]
        lo, hi = (np.quantile(np.r_[quantiles["real"], quantiles["synthetic"]], [0.01, 0.99]))
        if hi > lo:           # a constant sample has no range to show
            ax.set_xlim(lo, hi)   # the 1-99 % range: extremes squash the rest
        title = "not scored: too few samples" if not q.get("scored", True) else f"W1/std = {q['normalised']:.2f}"
        if floor.get(name, {}).get("normalised") is not None:
            title += f" (floor {floor[name]['normalised']:.2f})"
        ax.set(xlabel=f"{name} ({q['unit']})", ylabel="ECDF", title=title)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="lower right")
    for ax in axes.ravel()[len(quantities):]:
        ax.axis("off")
    suptitle = f"realism: score {result['score']:.2f} (sum of W1 / real std; lower is better)"
    if "floor" in result:
        suptitle += f"; real against itself: {result['floor']['score']:.2f}"
    if "unsmoothed" in result:
        suptitle += (f"\nSUMO tracks smoothed with a {result['sumo_smoothing_s']:g} s Gaussian, as recorded ones are "
                     f"(raw: {result['unsmoothed']['score']:.2f})")
    fig.suptitle(suptitle)
    return save_figure(fig, path)


def plot_toy_fork(outcomes: list[dict], path: Path) -> Figure:
    """Per training variant: closest-mode ADE to each branch, and the W_o mass on modes that
    go left against the share of test agents that did."""
    names = [o["variant"] for o in outcomes]
    x = np.arange(len(names))
    fig, axes = plt.subplots(1, 2, figsize=(12, 4))
    axes[0].bar(x - 0.2, [o["left_ade_m"] for o in outcomes], 0.4, label="left branch", color=COLOURS[0])
    axes[0].bar(x + 0.2, [o["right_ade_m"] for o in outcomes], 0.4, label="right branch", color=COLOURS[1])
    axes[0].set(ylabel="closest-mode ADE (m)", title="does some mode follow each branch?")
    axes[1].bar(x, [o["left_mass"] for o in outcomes], 0.5, color=COLOURS[2], label="W_o on left-going modes")
    axes[1].axhline(float(np.mean([o["data_left_share"] for o in outcomes])), color="black", linestyle="--",
                    label="test agents going left")
    axes[1].set(ylabel="share", ylim=(0, 1), title="is the left branch weighted as often as it happens?")
    for ax in axes:
        ax.set_xticks(x, names, fontsize=8)
        ax.grid(alpha=0.3, axis="y")
        ax.legend(fontsize=8)
    return save_figure(fig, path)


def plot_calibration(trials: list[dict], uncalibrated: float, path: Path) -> Figure:
    """Realism score of every calibration trial and the best so far; trial 0 is the default."""
    scores = np.array([t["score"] for t in trials], dtype=float)
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.plot(np.arange(len(scores)), scores, ".", color=COLOURS[0], alpha=0.6, label="trial")
    ax.plot(np.arange(len(scores)), np.minimum.accumulate(scores), "-", color=COLOURS[1], label="best so far")
    ax.axhline(uncalibrated, color="grey", linestyle="--", label=f"uncalibrated ({uncalibrated:.2f})")
    ax.set(xlabel="trial", ylabel="realism score (sum of W1 / real std)", yscale="log",
           title="calibration: realism score per trial")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return save_figure(fig, path)


SHARD_PANELS = 4
OCCUPANCY_CELLS = 80      # cells across a panel: coarse enough to see at a whole network's scale


def plot_shards_on_maps(shards: list[tuple[str, pd.DataFrame, Path]], path: Path) -> Figure:
    """Up to SHARD_PANELS shards (label, track table, lanelet2 map), a panel each: the map,
    and where its agents were as a density over square cells, OCCUPANCY_CELLS across the
    tracks' extent (vehicle-seconds per cell, log scale, blue; pedestrians and bicycles
    orange). A density stays visible at a whole network's scale, where single tracks would
    be thinner than a pixel."""
    from matplotlib.colors import LogNorm

    from analysis.road_map import draw_lanelet2_map

    shown = shards[:SHARD_PANELS]
    fig, axes = plt.subplots(1, len(shown), figsize=(5.5 * len(shown), 5.5), squeeze=False)
    for ax, (label, tracks, osm_file) in zip(axes[0], shown):
        draw_lanelet2_map(ax, osm_file)
        walker = tracks["agent_type"].isin(WALKER_TYPES).to_numpy()
        x, y = tracks["x"].to_numpy(float), tracks["y"].to_numpy(float)
        cell = max(np.ptp(x), np.ptp(y), 1.0) / OCCUPANCY_CELLS
        bins = [np.arange(x.min(), x.max() + cell, cell), np.arange(y.min(), y.max() + cell, cell)]
        for who, cmap in ((~walker, "Blues"), (walker, "Oranges")):
            if not who.any():
                continue
            counts, xe, ye = np.histogram2d(x[who], y[who], bins=bins)
            seconds = np.where(counts > 0, counts * FRAME_DT_S, np.nan).T
            # vehicles over walkers: sidewalks run beside the lanes
            image = ax.pcolormesh(xe, ye, seconds, cmap=cmap, norm=LogNorm(), zorder=3 if cmap == "Blues" else 2,
                                  alpha=0.9 if cmap == "Blues" else 0.6)
            if cmap == "Blues":
                fig.colorbar(image, ax=ax, shrink=0.7, label=f"vehicle-seconds per {cell:.0f} m cell")
        ax.set(xlabel="x (m)", ylabel="y (m)", title=label)
        ax.set_aspect("equal")
    more = f" (the first {SHARD_PANELS} of {len(shards)})" if len(shards) > SHARD_PANELS else ""
    fig.suptitle(f"where agents were, vehicles blue, pedestrians and bicycles orange{more}", fontsize=10)
    return save_figure(fig, path)


def plot_conflict_scores(conflicts: dict, pairs, path: Path) -> Figure:
    """Reliability diagram (10 equal-width bins, point size by count, each bin's count
    written beside it) and ROC curve of each predictor's conflict probability against the
    realised conflicts, with the number of them and each score's 95 % interval."""
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.5))
    axes[0].plot([0, 1], [0, 1], ":", color="grey", label="perfectly calibrated")
    axes[1].plot([0, 1], [0, 1], ":", color="grey", label="chance")
    for name, c in conflicts.items():
        if not isinstance(c, dict) or "reliability" not in c:
            continue
        colour = predictor_colour(name)
        bins = c["reliability"]
        axes[0].plot([b["predicted"] for b in bins], [b["realised"] for b in bins], "-", color=colour, alpha=0.5)
        axes[0].scatter([b["predicted"] for b in bins], [b["realised"] for b in bins],
                        s=[10 + 90 * np.sqrt(b["n"] / max(c["n_pairs"], 1)) for b in bins], color=colour,
                        label=f"{name} (ECE {_with_interval(c, 'ece')})")
        for b in bins:         # every bin's count: a frequency of 3 pairs is not one of 3000
            axes[0].annotate(str(b["n"]), (b["predicted"], b["realised"]), fontsize=6, color=colour,
                             xytext=(3, 3), textcoords="offset points")
        g = pairs[pairs["predictor"] == name]
        fpr, tpr = _roc_points(g["probability"].to_numpy(float), g["realised"].to_numpy(bool))
        axes[1].plot(fpr, tpr, "-", color=colour, label=f"{name} (AUC {_with_interval(c, 'auc')}, "
                                                         f"AUPRC {_with_interval(c, 'average_precision')})")
    scored = [c for c in conflicts.values() if isinstance(c, dict) and "n_pairs" in c]
    n = max((c["n_pairs"] for c in scored), default=0)
    positives = max((c["n_realised"] for c in scored), default=0)
    axes[0].set(xlabel="predicted conflict probability", ylabel="realised conflict frequency",
                title=f"reliability ({n} pairs; pairs per bin beside it)", xlim=(0, 1), ylim=(0, 1))
    axes[1].set(xlabel="false positive rate", ylabel="true positive rate",
                title=f"ROC ({positives} realised conflicts; 95 % intervals)")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    return save_figure(fig, path)


def _with_interval(c: dict, key: str) -> str:
    """A conflict score with its 95 % interval where it has one ('n/a' without the score)."""
    if c.get(key) is None:
        return "n/a"
    ci = (c.get("ci95") or {}).get(key)
    return f"{c[key]:.3f}" + (f" [{ci[0]:.2f}, {ci[1]:.2f}]" if ci else "")


def _roc_points(p: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    order = np.argsort(-p, kind="stable")
    y = y[order]
    tp, fp = np.r_[0, np.cumsum(y)], np.r_[0, np.cumsum(~y)]
    return fp / max(fp[-1], 1), tp / max(tp[-1], 1)


WHATIF_PANELS = 8


def plot_whatif(whatif: dict, path: Path) -> Figure:
    """One panel per decision (the first WHATIF_PANELS): each candidate plan's predicted
    conflict risk against the least footprint distance the counterfactual run realised, the
    plans labelled; a predictor that ranks well puts its risky plans low (close calls)."""
    decisions = whatif["decisions"][:WHATIF_PANELS]
    columns = min(len(decisions), 4)
    rows = -(-len(decisions) // columns)
    fig, axes = plt.subplots(rows, columns, figsize=(3.6 * columns, 3.3 * rows), squeeze=False)
    margin = whatif.get("margin_m")
    for ax, d in zip(axes.flat, decisions):
        risk = [c["predicted_risk"] for c in d["candidates"]]
        near = [np.nan if c["realised"]["min_distance_m"] is None else c["realised"]["min_distance_m"]
                for c in d["candidates"]]
        ax.plot(risk, near, "o", color=COLOURS[0])
        for c, x, y in zip(d["candidates"], risk, near):
            if np.isfinite(y):
                ax.annotate(c["plan"], (x, y), xytext=(3, 3), textcoords="offset points", fontsize=7)
        if margin is not None:
            ax.axhline(margin, color="red", linestyle=":", linewidth=1)
        agreement = d["rank_agreement"]["conditioned"]
        ax.set_title(f"ego {d['ego']}, t = {d['time_s']:.0f} s: rank agreement "
                     + ("n/a" if agreement is None else f"{agreement:.2f}"), fontsize=8)
        ax.set_xlabel("predicted conflict risk", fontsize=8)
        ax.set_ylabel("realised least distance (m)", fontsize=8)
        ax.set_xlim(-0.05, 1.05)
        ax.grid(alpha=0.3)
    for ax in list(axes.flat)[len(decisions):]:
        ax.set_visible(False)
    more = f", the first {WHATIF_PANELS} of {len(whatif['decisions'])} decisions" \
        if len(whatif["decisions"]) > WHATIF_PANELS else ""
    fig.suptitle(f"what-if: {whatif['scenario']}, seed {whatif['seed']}, {whatif['predictor']}: "
                 f"each plan's predicted risk and realised closeness (red: the conflict margin){more}", fontsize=9)
    return save_figure(fig, path)


def plot_rank_agreement(whatif: dict, path: Path) -> Figure:
    """Each decision's rank agreement (dots) and the mean over decisions with its 95 %
    bootstrap interval (bar), conditioned on the plan and unconditioned, side by side."""
    fig, ax = plt.subplots(figsize=(4.2, 3.2))
    for x, kind in enumerate(("conditioned", "unconditioned")):
        values = [d["rank_agreement"][kind] for d in whatif["decisions"] if d["rank_agreement"][kind] is not None]
        ax.plot(np.full(len(values), x) + np.linspace(-0.15, 0.15, len(values)), values, ".", color=COLOURS[x],
                alpha=0.5)
        mean, ci = whatif["rank_agreement"][kind], whatif["rank_agreement_ci95"][kind]
        if mean is not None:
            ax.errorbar([x + 0.3], [mean], yerr=[[mean - ci[0]], [ci[1] - mean]], fmt="o", color=COLOURS[x],
                        capsize=4)
    ax.set_xticks([0, 1], [f"conditioned (n = {whatif['decisions_with_agreement']['conditioned']})",
                           f"unconditioned (n = {whatif['decisions_with_agreement']['unconditioned']})"], fontsize=8)
    ax.axhline(0.0, color="grey", linewidth=0.8)
    ax.set_ylim(-1.05, 1.05)
    ax.set_ylabel("rank agreement (Spearman)", fontsize=8)
    ax.set_title(f"{whatif['scenario']}, seed {whatif['seed']}, {whatif['predictor']}: mean and 95 % interval",
                 fontsize=8)
    ax.grid(alpha=0.3)
    return save_figure(fig, path)


def plot_ranking(groups: dict[str, dict], path: Path) -> Figure:
    """Per group (a scenario, or all pooled), each predictor's minFDE with its 95 %
    interval as a horizontal error bar, best at the top (a study's `ranking`)."""
    fig, axes = plt.subplots(1, len(groups), figsize=(4.5 * len(groups), 0.6 + 0.5 * max(
        len(g["ranking"]) for g in groups.values())), squeeze=False, sharex=True)
    for ax, (name, group) in zip(axes[0], groups.items()):
        rows = [r for r in group["ranking"] if r["minFDE"] is not None][::-1]
        y = np.arange(len(rows))
        values = np.array([r["minFDE"] for r in rows])
        err = np.array([[v - r["ci95"][0], r["ci95"][1] - v] if r["ci95"] else [0.0, 0.0]
                        for v, r in zip(values, rows)]).T.clip(0)
        ax.errorbar(values, y, xerr=err, fmt="none", ecolor="0.3", capsize=4)
        ax.scatter(values, y, c=[predictor_colour(r["predictor"]) for r in rows], zorder=3)
        ax.set_yticks(y, [r["predictor"] for r in rows])
        ax.set(title=name, xlabel="minFDE (m), 95 % interval")
        ax.grid(alpha=0.3, axis="x")
    return save_figure(fig, path)
