"""Progress bars start no thread, so that a command may fork after showing one."""

import ast
import io
import threading
from pathlib import Path

import pytest

from dipa.runtime.progress import ProgressBar

PACKAGES = ("dipa", "cosim", "analysis", "dipa_sumo", "sumo_scenarios")


@pytest.mark.parametrize("disable", [pytest.param(True, id="disabled"), pytest.param(False, id="shown")])
def test_a_bar_starts_no_thread(disable):
    threads = threading.active_count()
    with ProgressBar(total=10, file=io.StringIO(), disable=disable) as bar:
        bar.update(3)
        assert threading.active_count() == threads


def test_every_bar_of_the_package_is_a_progress_bar():
    root = Path(__file__).resolve().parents[3]
    direct = []
    for package in PACKAGES:
        for path in (root / package).rglob("*.py"):
            for node in ast.walk(ast.parse(path.read_text())):
                if isinstance(node, ast.Call) and getattr(node.func, "id", None) == "tqdm":
                    direct.append(f"{path.relative_to(root)}:{node.lineno}")
    assert direct == [], "construct dipa.runtime.progress.ProgressBar, not tqdm, which starts a monitor thread"
