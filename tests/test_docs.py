"""The user docs as a user meets them: the README stays a short entry point, every relative
link leads to a file, no page or code comment names a commit (history is the changelog's),
the command reference matches the parsers, and the commands marked runnable run as written."""

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from dipa_sumo.cli_reference import page_with_reference

REPO = Path(__file__).resolve().parents[1]
PAGES = [REPO / "README.md", REPO / "CHANGELOG.md", *sorted((REPO / "docs").glob("*.md")),
         REPO / "benchmarks" / "README.md", REPO / "dipa_sumo" / "assets" / "README.md"]
# a word of 7 to 12 hex digits with a letter and a digit in it: how a short commit hash reads
COMMIT = re.compile(r"(?<![0-9A-Za-z_./-])(?=[0-9a-f]*[a-f])(?=[0-9a-f]*[0-9])[0-9a-f]{7,12}(?![0-9A-Za-z_-])")
RUNNABLE = re.compile(r"^<!-- runnable -->\n```bash\n(.*?)^```", re.M | re.S)


def _id(path: Path) -> str:
    return str(path.relative_to(REPO))


def test_the_readme_is_at_most_250_lines():
    assert len((REPO / "README.md").read_text().splitlines()) <= 250


@pytest.mark.parametrize("page", PAGES, ids=_id)
def test_every_relative_link_leads_to_a_file(page):
    targets = re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", page.read_text())
    local = [t for t in targets if not re.match(r"[a-z]+://", t)]
    missing = [t for t in local if not (page.parent / t).exists()]
    assert not missing, missing


def _tracked_text_files() -> list[Path]:
    files = [REPO / "README.md", *(REPO / "docs").glob("*.md"), REPO / "benchmarks" / "README.md",
             REPO / "dipa_sumo" / "assets" / "README.md"]
    for package in ("dipa", "dipa_sumo", "cosim", "analysis", "sumo_scenarios", "benchmarks", "tests"):
        files += (REPO / package).rglob("*.py")
    return sorted(files)


def test_no_page_or_code_names_a_commit():
    named = [f"{_id(path)}:{n}: {m.group()}" for path in _tracked_text_files()
             for n, line in enumerate(path.read_text().splitlines(), 1) for m in COMMIT.finditer(line)]
    assert not named, "name the version, not the commit (the changelog keeps history):\n" + "\n".join(named)


def test_the_hash_pattern_finds_a_commit_and_passes_numbers_and_words():
    short, other = "843e" + "82a", "b8d5" + "73d"     # split, so that this file names no commit
    assert COMMIT.findall(f"measured at {short}, then {other}.") == [short, other]
    digest = "9f86d081884c7d659a2feaa0c55ad015a3bf4f1b2b0b822cd15d6c15b0f00a08"
    assert not COMMIT.findall(f"seed 2147483647, sha256 {digest}, decade, 0x1f2e3d4c, tests/a1b2c3d4e.py")


def test_the_command_reference_is_current():
    page = (REPO / "docs" / "cli.md").read_text()
    assert page == page_with_reference(page), \
        "rewrite it: python -m dipa_sumo.cli_reference --write docs/cli.md"


def _runnable_blocks() -> list[tuple[str, str]]:
    blocks = []
    for page in PAGES:
        for n, match in enumerate(RUNNABLE.finditer(page.read_text())):
            blocks.append((f"{_id(page)}-{n}", match.group(1)))
    return blocks


def test_the_readme_has_runnable_commands():
    assert any(name.startswith("README.md") for name, _ in _runnable_blocks())


@pytest.mark.integration
@pytest.mark.slow
@pytest.mark.parametrize("block", [b for _, b in _runnable_blocks()], ids=[n for n, _ in _runnable_blocks()])
def test_a_runnable_block_runs_as_written(block, tmp_path):
    # as in an activated environment: this interpreter's scripts (dipa-sumo) come first
    env = os.environ | {"PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}"}
    done = subprocess.run(["bash", "-euo", "pipefail", "-c", block], cwd=tmp_path, env=env, capture_output=True,
                          text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]


def test_code_and_docs_point_to_the_projects_own_pages():
    team_notes = "DESIGN" + ".md"       # outside the repository: users cannot follow it
    pointing = [_id(path) for path in _tracked_text_files() if team_notes in path.read_text()]
    assert not pointing, pointing
