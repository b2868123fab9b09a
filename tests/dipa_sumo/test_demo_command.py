import pytest
import torch

from dipa_sumo.cli import main
from dipa_sumo.shipped import SHIPPED_CV, SHIPPED_MAPFREE_MODEL, SHIPPED_MODEL

pytestmark = pytest.mark.integration


def test_shipped_assets_are_small_and_load_with_weights_only():
    for model, lanes in ((SHIPPED_MODEL, True), (SHIPPED_MAPFREE_MODEL, False)):
        assert model.stat().st_size < 5_000_000
        payload = torch.load(model, weights_only=True)
        assert payload["format"] == "dipa-checkpoint-v1" and payload["config"]["modes"] == 6
        assert payload["config"].get("lanes", False) is lanes
        assert all(spec.startswith("sumo:") for spec in payload["run_config"]["data"]["train"])   # synthetic only
    assert SHIPPED_CV.is_file()


def test_demo_writes_the_report(tmp_path, capsys):
    assert main(["demo", "--out", str(tmp_path), "--minutes", "0.5"]) == 0
    printed = capsys.readouterr().out
    assert f"report: {tmp_path / 'report' / 'report.md'}" in printed
    report = (tmp_path / "report" / "report.md").read_text()
    assert "| dipa |" in report and "| cv |" in report
    assert len(list((tmp_path / "report").glob("*.png"))) == 4
    # a second run with the same settings is the same demo: it says so instead of failing
    report_bytes = (tmp_path / "report" / "report.md").read_bytes()
    assert main(["demo", "--out", str(tmp_path), "--minutes", "0.5"]) == 0
    assert "already holds this demo" in capsys.readouterr().out
    assert (tmp_path / "report" / "report.md").read_bytes() == report_bytes
    # other settings into the same folder are refused, not overwritten
    assert main(["demo", "--out", str(tmp_path), "--minutes", "0.6"]) == 2
