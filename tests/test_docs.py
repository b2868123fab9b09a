"""The user docs as a user meets them: the README stays a short entry point, every relative
link leads to a file, no page or code comment names a commit (history is the changelog's),
the command reference matches the parsers, and the commands marked runnable run as written."""

import hashlib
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
RUNNABLE = re.compile(r"^<!-- runnable -->\n```(bash|python)\n(.*?)^```", re.M | re.S)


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
    digest = hashlib.sha256(b"a data file").hexdigest()      # 64 hex digits: a file's hash, not a commit
    assert not COMMIT.findall(f"seed {2**31 - 1}, sha256 {digest}, decade, 0x{digest[:8]}, tests/{digest[:9]}.py")


def test_the_command_reference_is_current():
    page = (REPO / "docs" / "cli.md").read_text()
    assert page == page_with_reference(page), \
        "rewrite it: python -m dipa_sumo.cli_reference --write docs/cli.md"


def _runnable(page: Path) -> list[tuple[str, str]]:
    """The page's blocks marked runnable, as (language, text), in the page's order."""
    return [(m.group(1), m.group(2)) for m in RUNNABLE.finditer(page.read_text())]


def test_the_readme_and_the_python_page_have_runnable_examples():
    assert _runnable(REPO / "README.md") and _runnable(REPO / "docs" / "python.md")


@pytest.mark.integration
@pytest.mark.slow
@pytest.mark.parametrize("page", [p for p in PAGES if _runnable(p)], ids=_id)
def test_the_runnable_examples_of_a_page_run_as_written(page, tmp_path):
    # one folder per page, its blocks in order, as a reader runs them: a later example may
    # use what an earlier one made. As in an activated environment: this interpreter's
    # scripts (dipa-sumo) come first on PATH.
    env = os.environ | {"PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}"}
    for n, (language, block) in enumerate(_runnable(page), 1):
        command = ["bash", "-euo", "pipefail", "-c", block] if language == "bash" else [sys.executable, "-c", block]
        done = subprocess.run(command, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
        assert done.returncode == 0, f"example {n} of {_id(page)}:\n{done.stderr[-3000:]}"


def test_code_and_docs_point_to_the_projects_own_pages():
    team_notes = "DESIGN" + ".md"       # outside the repository: users cannot follow it
    pointing = [_id(path) for path in _tracked_text_files() if team_notes in path.read_text()]
    assert not pointing, pointing
