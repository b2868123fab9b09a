import io
import os
import queue
import subprocess
import sys

import pytest

from cosim.generation import ShardTask
from dipa.errors import UserInputError
from dipa.runtime.progress import ProgressBar
from dipa_sumo.cli import build_parser
from dipa_sumo.commands.generate import SIMULATED_S_PER_WALL_S, parse_seeds, request_estimate
from dipa_sumo.commands.generate_progress import move_reports

pytestmark = pytest.mark.integration


@pytest.mark.parametrize("text, seeds", [
    pytest.param("3", [3], id="one"), pytest.param("0-3", [0, 1, 2, 3], id="range"),
    pytest.param("0-1,5", [0, 1, 5], id="range-and-one"),
])
def test_parse_seeds(text, seeds):
    assert parse_seeds(text) == seeds


@pytest.mark.parametrize("text", ["a-b", "5-2", "-1", ""], ids=["letters", "backwards", "negative", "empty"])
def test_bad_seeds(text):
    with pytest.raises(UserInputError, match="--seeds"):
        parse_seeds(text)


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "dipa_sumo.cli", *args], capture_output=True, text=True)


@pytest.mark.parametrize("args, message", [
    pytest.param(["--scenario", "nope"], "unknown scenario 'nope'; known: junction_priority", id="unknown-scenario"),
    pytest.param(["--scenario", "t_junction", "--seeds", "x"], "--seeds 'x'", id="bad-seeds"),
])
def test_generate_bad_input_one_line_exit_2(args, message, tmp_path):
    r = run_cli("generate", *args, "--out", str(tmp_path))
    assert r.returncode == 2 and message in r.stderr and "Traceback" not in r.stderr


def test_unwritable_output_folder(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    r = run_cli("generate", "--scenario", "t_junction", "--out", str(blocker / "sub"))
    assert r.returncode == 2 and "not writable" in r.stderr and blocker.read_text() == "not a folder"


def test_scenarios_lists_and_plots(tmp_path):
    r = run_cli("scenarios", "--plot", str(tmp_path))
    assert r.returncode == 0 and "roundabout_1lane" in r.stdout
    from sumo_scenarios.catalog import SCENARIOS

    assert {p.stem for p in tmp_path.glob("*.png")} >= set(SCENARIOS)     # and any imported ones


@pytest.mark.parametrize("flag, value, message", [
    pytest.param("--minutes", "nan", "--minutes nan: must be a positive number", id="nan-minutes"),
    pytest.param("--minutes", "inf", "--minutes inf: must be a positive number", id="inf-minutes"),
    pytest.param("--workers", "0", "--workers 0: must be at least 1", id="no-workers"),
    pytest.param("--rate-scale", "-1", "--rate-scale -1.0: must be a positive number", id="negative-rate"),
    pytest.param("--view-radius", "-5", "--view-radius -5: must be a positive number of metres", id="negative-view"),
    pytest.param("--view-radius", "nan", "--view-radius nan: must be a positive number", id="nan-view"),
    pytest.param("--interventions", "-1", "--interventions -1: must be 0 (no branches) or more",
                 id="negative-branching"),
])
def test_bad_numbers_end_in_one_line(tmp_path, capsys, flag, value, message):
    from dipa_sumo.cli import main

    assert main(["generate", "--scenario", "roundabout_1lane", "--out", str(tmp_path), flag, value]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1


def test_a_log_gets_plain_lines_not_bar_escape_codes(tmp_path):
    r = run_cli("generate", "--scenario", "t_junction", "--seeds", "0-1", "--minutes", "0.1", "--warmup", "10",
                "--out", str(tmp_path), "--backend", "sequential")
    assert r.returncode == 0, r.stderr
    assert "\r" not in r.stderr and "\x1b[" not in r.stderr + r.stdout
    assert "[1/2]" in r.stdout and "[2/2]" in r.stdout
    # a rerun with another layout is refused rather than mixing layouts in one folder
    r = run_cli("generate", "--scenario", "t_junction", "--seeds", "0", "--minutes", "0.1", "--warmup", "10",
                "--out", str(tmp_path), "--layout", "challenge")
    assert r.returncode == 2 and "layout recording vs challenge" in r.stderr


def test_huge_seed_ranges_are_refused_before_any_work():
    with pytest.raises(UserInputError, match="more than 10000 seeds"):
        parse_seeds("0-99999999999")
    with pytest.raises(UserInputError, match="seeds go up to 2147483647"):
        parse_seeds("2147483647-2147483648")


def test_a_second_generate_into_the_same_folder_is_refused(tmp_path):
    from dipa.io.atomic import exclusive_output

    with exclusive_output(tmp_path):          # a run in this process holds the folder
        r = run_cli("generate", "--scenario", "t_junction", "--minutes", "0.1", "--out", str(tmp_path))
    assert r.returncode == 2 and f"another run (process {os.getpid()}) is writing there" in r.stderr


def test_a_refused_generate_leaves_no_folder_and_no_lock(tmp_path):
    out = tmp_path / "new"
    r = run_cli("generate", "--scenario", "t_junction", "--minutes", "1e9", "--out", str(out))
    assert r.returncode == 2 and "--force" in r.stderr and not out.exists()


def test_a_huge_request_is_estimated_and_refused_without_force(tmp_path, capsys):
    from dipa_sumo.cli import main

    assert main(["generate", "--scenario", "t_junction", "--minutes", "1e9", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "simulated minutes: about" in err and "--force" in err and len(err.strip().splitlines()) == 1
    assert not list(tmp_path.glob("t_junction/*"))                       # nothing was started


def test_the_wall_estimate_counts_the_warm_up_of_every_branch_rerun():
    # 232.5 s simulated after warm-ups (tests/cosim/test_interventions.py), and 2 decisions
    # x 5 plans reruns, each with its 60 s warm-up: 832.5 s at the rate, on 2 workers
    task = ShardTask("t_junction", 0, 1.0, "out", warmup_s=60.0, interventions=2)
    minutes, _, hours = request_estimate([task, task], workers=2)
    assert minutes == pytest.approx(2 * 232.5 / 60)
    assert hours * 3600 == pytest.approx(832.5 / SIMULATED_S_PER_WALL_S)
    plain = ShardTask("t_junction", 0, 1.0, "out", warmup_s=60.0)
    assert request_estimate([plain], workers=1)[2] * 3600 == pytest.approx(60.0 / SIMULATED_S_PER_WALL_S)


def test_interventions_are_refused_in_the_challenge_layout(tmp_path, capsys):
    from dipa_sumo.cli import main

    assert main(["generate", "--scenario", "t_junction", "--interventions", "2", "--layout", "challenge",
                 "--out", str(tmp_path)]) == 2
    assert "drop --layout challenge" in capsys.readouterr().err and not list(tmp_path.glob("t_junction"))


def test_a_shard_without_branches_is_not_reused_for_a_request_with_them(tmp_path, capsys):
    from dipa_sumo.cli import main

    base = ["generate", "--scenario", "t_junction", "--minutes", "0.1", "--warmup", "5", "--out", str(tmp_path)]
    assert main(base) == 0
    assert main(base + ["--interventions", "1"]) == 2
    assert "interventions 0 vs 1" in capsys.readouterr().err


def test_a_rerun_with_other_settings_is_refused_not_skipped(tmp_path, capsys):
    from dipa_sumo.cli import main

    base = ["generate", "--scenario", "t_junction", "--seeds", "0", "--warmup", "5", "--out", str(tmp_path)]
    assert main(base + ["--minutes", "0.1"]) == 0
    assert main(base + ["--minutes", "0.1"]) == 0                      # the same request: reused
    assert main(base + ["--minutes", "0.2"]) == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert "was made with other settings (minutes 0.1 vs 0.2)" in err
    assert main(base + ["--minutes", "0.1", "--rate-scale", "2"]) == 2
    assert "rate_scale 1.0 vs 2.0" in capsys.readouterr().err
    other_seed = ["generate", "--scenario", "t_junction", "--seeds", "1", "--warmup", "5", "--out", str(tmp_path)]
    assert main(other_seed + ["--minutes", "0.2"]) == 2                # a new seed, made otherwise
    assert "seed_0000 was made with other settings (minutes 0.1 vs 0.2)" in capsys.readouterr().err
    assert not (tmp_path / "t_junction" / "seed_0001").exists()
    assert not list(tmp_path.glob(".dipa-sumo.lock"))                  # no lock left after any of the runs


def test_reports_move_onto_the_bar_until_the_queue_is_empty():
    reports: queue.Queue = queue.Queue()
    bar = ProgressBar(total=100, file=io.StringIO())
    for seconds in (1.0, 2.0, 3.0, 4.0):   # as workers report between two of the command's polls
        reports.put(seconds)
    move_reports(reports, bar)
    assert bar.n == 10.0
    assert reports.empty()


def test_the_command_forks_its_workers_on_linux(tmp_path):
    # what would make it spawn is a thread of its own (a progress pump, tqdm's monitor) or
    # torch: so a process pool is started from a process that has neither
    script = ("import sys\n"
              "import cosim.pool, dipa_sumo.commands.generate_progress as progress\n"
              "from dipa_sumo.cli import main\n"
              "seen = []\n"
              "def watched(*args, **kwargs):\n"
              "    seen.append(cosim.pool.start_method())\n"
              "    return cosim.pool.run_tasks(*args, **kwargs)\n"
              "progress.run_tasks = watched\n"
              f"code = main(['generate', '--scenario', 't_junction', '--seeds', '0-1', '--minutes', '0.1', "
              f"'--warmup', '5', '--workers', '2', '--out', {str(tmp_path)!r}])\n"
              "print(code, seen)\n")
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300, check=True)
    assert done.stdout.splitlines()[-1] == ("0 ['fork']" if sys.platform == "linux" else "0 ['spawn']")
    assert len(list(tmp_path.glob("t_junction/seed_*/manifest.json"))) == 2


def test_the_default_workers_are_the_cores_this_process_may_run_on(monkeypatch):
    # a container pinned to 2 of a machine's 64 cores: 64 simulations would share those 2
    monkeypatch.setattr(os, "cpu_count", lambda: 64)
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {4, 5}, raising=False)
    args = build_parser("generate").parse_args(["generate", "--scenario", "t_junction", "--out", "out"])
    assert args.workers == 2
