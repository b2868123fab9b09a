import json

import pytest

from dipa.experiments.augmentation import (
    ARMS,
    CV_ROW,
    AugmentationPlan,
    paper_table,
    run_augmentation,
    source_shares,
    summarise_arms,
    summary_table,
)
from dipa.experiments.toy_fork import fork_instances
from dipa.model.config import DiPAConfig


def test_source_shares_split_the_real_share_by_size():
    real = [fork_instances(30, 0), fork_instances(10, 1)]
    assert source_shares(real, 0.5) == [0.375, 0.125, 0.5]


@pytest.fixture(scope="module")
def outcome(tmp_path_factory):
    out = tmp_path_factory.mktemp("augmentation")
    real, synthetic, val = [fork_instances(64, 0)], fork_instances(64, 1), fork_instances(32, 2)
    plan = AugmentationPlan(budget_steps=4, seeds=(0, 1), epochs=2, batch_size=16)
    rows = run_augmentation(real, synthetic, val, fork_instances(24, 3), out, plan, DiPAConfig(hidden=8, modes=2))
    return out, rows


def test_every_arm_and_seed_trains_with_the_same_budget_and_is_evaluated(outcome):
    out, rows = outcome
    assert [(r["arm"], r["seed"]) for r in rows[1:]] == [(a.name, s) for s in (0, 1) for a in ARMS]
    assert rows[0]["arm"] == CV_ROW
    assert all(r["metrics"]["n_instances"] == 24 for r in rows)
    for slug, mix in (("real_only", [1.0, 0.0]), ("mix", [0.5, 0.5]), ("synthetic_only", [0.0, 1.0])):
        config = json.loads((out / "runs" / f"{slug}-dipa-seed1" / "config.json").read_text())
        assert config["mix"] == mix and config["train"]["steps_per_epoch"] == 2 and config["train"]["seed"] == 1


def test_fine_tuning_starts_from_the_synthetic_model_of_the_same_seed(outcome):
    out, _ = outcome
    config = json.loads((out / "runs" / "pretrain_finetune-dipa-seed1" / "config.json").read_text())
    assert config["init"]["path"] == str(out / "runs" / "synthetic_only-dipa-seed1" / "best.pt")
    assert config["mix"] == [1.0, 0.0]


def test_a_fold_trains_in_its_own_folder_and_its_rows_name_it(tmp_path):
    real, synthetic, val = [fork_instances(32, 0)], fork_instances(32, 1), fork_instances(16, 2)
    plan = AugmentationPlan(budget_steps=2, seeds=(0,), epochs=1, batch_size=8)
    rows = run_augmentation(real, synthetic, val, val, tmp_path, plan, DiPAConfig(hidden=8, modes=2), fold=3)
    assert {r["fold"] for r in rows} == {3}
    assert sorted(p.name for p in (tmp_path / "runs" / "fold3").iterdir()) == sorted(
        f"{a.slug}-dipa-seed0" for a in ARMS)
    config = json.loads((tmp_path / "runs" / "fold3" / "pretrain_finetune-dipa-seed0" / "config.json").read_text())
    assert config["init"]["path"] == str(tmp_path / "runs" / "fold3" / "synthetic_only-dipa-seed0" / "best.pt")


def test_paired_change_compares_each_run_with_real_only_of_its_fold_and_seed():
    def row(arm, fold, seed, fde):
        return {"arm": arm, "variant": "dipa", "seed": seed, "fold": fold,
                "metrics": {"minADE": fde / 2, "minFDE": fde, "MR": 0.0, "NLL": {"3.0": 1.0}}}
    # fold 0 is hard (real only 2.0 m), fold 1 easy (1.0 m); the mix is 10 % better in both,
    # except seed 1 of fold 1, 10 % worse: changes -10, -10, -10, +10 %
    rows = [row("real only", 0, 0, 2.0), row("real only", 0, 1, 2.0), row("real only", 1, 0, 1.0),
            row("real only", 1, 1, 1.0), row("mix", 0, 0, 1.8), row("mix", 0, 1, 1.8), row("mix", 1, 0, 0.9),
            row("mix", 1, 1, 1.1)]
    mix = next(s for s in summarise_arms(rows) if s["arm"] == "mix")
    assert mix["n_seeds"] == 2 and mix["n_folds"] == 2
    assert mix["paired_minFDE_change"]["mean_percent"] == pytest.approx(-5.0)
    assert mix["paired_minFDE_change"]["std_percent"] == pytest.approx(10.0)      # sample std of -10, -10, -10, 10
    assert mix["paired_minFDE_change"]["better"] == 3 and mix["paired_minFDE_change"]["pairs"] == 4
    table = summary_table(summarise_arms(rows), 40)
    assert "2 cross-validation folds" in table and "| mix | dipa | 2 x 2 |" in table
    assert "-5.0 ± 10.0 % (3 / 4)" in table
    assert [(b["fold"], b["paired_percent"]) for b in mix["by_fold"]] == [
        (0, pytest.approx(-10.0)), (1, pytest.approx(0.0, abs=1e-9))]
    assert "| mix | dipa | 1.800 (-10.0 %) | 1.000 (+0.0 %) |" in table
    assert "| real only | dipa | 2.000 | 1.000 |" in table


def test_the_paired_change_has_an_interval_over_clusters_and_pairs():
    def row(arm, seed, sums):
        fde = sum(sums) / 4.0
        return {"arm": arm, "variant": "dipa", "seed": seed, "fold": None,
                "metrics": {"minADE": fde / 2, "minFDE": fde, "MR": 0.0, "NLL": {"3.0": 1.0},
                            "cluster_sums": {"keys": ["r@0", "r@1"], "min_fde": sums, "n_full": [2.0, 2.0]}}}
    # the mix is 10 % better in every cluster of both seeds: every resample gives -10 %
    same = [row("real only", 0, [2.0, 4.0]), row("real only", 1, [3.0, 3.0]),
            row("mix", 0, [1.8, 3.6]), row("mix", 1, [2.7, 2.7])]
    mix = next(s for s in summarise_arms(same) if s["arm"] == "mix")["paired_minFDE_change"]
    assert mix["ci95_percent"] == pytest.approx([-10.0, -10.0])
    # seed 1 is 10 % better in one block and 10 % worse in the other: the interval widens
    mixed = same[:3] + [row("mix", 1, [2.7, 3.3])]
    lo, hi = next(s for s in summarise_arms(mixed) if s["arm"] == "mix")["paired_minFDE_change"]["ci95_percent"]
    assert lo < -5.0 < hi and lo >= -10.0 - 1e-9 and hi <= 1e-9
    assert ", 95 % [" in summary_table(summarise_arms(mixed), 8)


def test_summary_gives_mean_and_sample_std_over_seeds():
    def row(arm, seed, fde):
        return {"arm": arm, "variant": "dipa", "seed": seed,
                "metrics": {"minADE": fde / 2, "minFDE": fde, "MR": 0.0, "NLL": {"3.0": 1.0}}}
    summary = summarise_arms([row("real only", 0, 1.0), row("real only", 1, 3.0), row("mix", 0, 1.5),
                              row("mix", 1, 1.5)])
    real = next(s for s in summary if s["arm"] == "real only")
    assert real["n_seeds"] == 2 and real["mean"]["minFDE"] == 2.0
    assert real["std"]["minFDE"] == pytest.approx(2 ** 0.5)             # sample std of 1 and 3
    table = summary_table(summary, 10)
    assert "| mix | dipa | 2 | 0.750 ± 0.000 | 1.500 ± 0.000 |" in table and "-25.0 %" in table


def test_a_map_aware_variant_is_paired_with_its_map_free_runs():
    def row(variant, fold, seed, fde):
        return {"arm": "pretrain + fine-tune", "variant": variant, "seed": seed, "fold": fold,
                "metrics": {"minADE": fde / 2, "minFDE": fde, "MR": 0.1, "NLL": {"3.0": 1.0}, "offroad_rate": 0.3}}
    # map-aware 20 % better on fold 0 (both seeds), 10 % worse on fold 1 seed 0
    rows = [row("dipa", 0, 0, 2.0), row("dipa", 0, 1, 1.0), row("dipa", 1, 0, 1.0),
            row("dipa+map", 0, 0, 1.6), row("dipa+map", 0, 1, 0.8), row("dipa+map", 1, 0, 1.1)]
    aware = next(s for s in summarise_arms(rows) if s["variant"] == "dipa+map")
    assert aware["vs_map_free"]["mean_percent"] == pytest.approx((-20 - 20 + 10) / 3)
    assert aware["vs_map_free"]["better"] == 2 and aware["vs_map_free"]["pairs"] == 3
    assert next(s for s in summarise_arms(rows) if s["variant"] == "dipa")["vs_map_free"] is None
    assert "| pretrain + fine-tune | dipa+map | -10.0 ± 17.3 % (2 / 3) |" in summary_table(summarise_arms(rows), 9)


def test_the_paper_table_gives_every_column_and_checks_the_papers_relations():
    def row(variant, fde, rms1):
        return {"arm": "pretrain + fine-tune", "variant": variant, "seed": 0, "fold": None,
                "metrics": {"minADE": fde / 2, "minFDE": fde, "MR": 0.1, "offroad_rate": 0.2,
                            "NLL": {"1.0": 0.1, "2.0": 0.2, "3.0": 0.3},
                            "predRMS": {"1.0": rms1, "2.0": 1.0, "3.0": 2.0}}}
    rows = [row("dipa", 1.0, 0.5), row("standard-nll", 1.2, 0.4), row("dipa+map", 0.9, 0.6)]
    table = paper_table(rows)
    assert "| dipa | 1 | 0.500 ± 0.000 | 1.000 ± 0.000 | 2.000 ± 0.000 | 0.100 ± 0.000 |" in table
    # the paper: DiPA's minFDE6 below standard NLL's; here 1.0 vs 1.2, so it holds
    assert "DiPA's minFDE below standard-nll's (0.34 vs 0.47); here dipa 1.000 vs standard-nll 1.200: holds" in table
    assert "- dipa+map below dipa in 2 of 10 columns (minADE6 (m), minFDE6 (m))" in table
