import os
import subprocess
import sys
from importlib.metadata import version

import pytest

import dipa
from dipa_sumo import cli, commands
from dipa_sumo.commands import scenarios
from tests.conftest import pinned_version
from tests.finalised_at_exit import exit_output


def test_a_pipe_counts_as_gone_only_once_its_reader_has_closed():
    read_end, write_end = os.pipe()
    try:
        assert not cli.reader_gone(write_end)
        os.close(read_end)
        assert cli.reader_gone(write_end)
    finally:
        os.close(write_end)


def test_a_broken_pipe_that_is_not_stdout_exits_non_zero_in_one_line(monkeypatch, capsys):
    def run(args):
        raise BrokenPipeError("a worker's pipe")

    monkeypatch.setattr(scenarios, "run", run)
    assert cli.main(["scenarios"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "a pipe to another process broke" in err[0]


def test_a_worker_spawned_by_the_command_imports_no_command_before_its_task(tmp_path):
    # a spawned worker (macOS and Windows spawn) re-runs the script that started its parent; for `dipa-sumo` that
    # script's one import is dipa_sumo.cli, which must not bring torch or pandas with it
    script = tmp_path / "entry.py"
    script.write_text(
        "import sys\n"
        "from dipa_sumo.cli import main  # as the installed dipa-sumo script\n\n\n"
        "def loaded(_):\n"
        "    return [m for m in ('torch', 'pandas', 'libsumo') if m in sys.modules]\n\n\n"
        "if __name__ == '__main__':\n"
        "    from cosim.pool import run_tasks\n"
        "    print(run_tasks(loaded, [None], backend='process', workers=1, method='spawn')[0])\n")
    out = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, check=True, timeout=120)
    assert out.stdout.strip() == "[]"


def subcommands(parser) -> list[str]:
    return [name for action in parser._subparsers._group_actions for name in action.choices]


def summaries(parser) -> list[str]:
    return [action.help for action in parser._subparsers._group_actions[0]._choices_actions]


def test_each_command_module_registers_the_command_it_is_listed_under_with_its_line():
    # the parser for one command imports that command's module alone, found by its name
    assert subcommands(cli.build_parser()) == list(commands.COMMANDS)
    assert summaries(cli.build_parser()) == list(commands.COMMANDS.values())
    for name, summary in commands.COMMANDS.items():
        assert subcommands(cli.build_parser(name)) == [name]
        assert summaries(cli.build_parser(name)) == [summary]


def test_the_top_level_help_lists_every_command_without_importing_one():
    code = ("import sys; from dipa_sumo import cli\n"
            "try:\n    cli.main(['--help'])\nexcept SystemExit as stop:\n    print(stop.code)\n"
            "print([m for m in sys.modules if m.startswith('dipa_sumo.commands.') or m in ('pandas', 'numpy')])")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=120)
    *help_lines, code_line, loaded = out.stdout.strip().splitlines()
    assert (code_line, loaded) == ("0", "[]")
    listed = "\n".join(help_lines)
    assert all(name in listed for name in commands.COMMANDS)


# e.g. generate's workers import what simulates and exports, but the command that starts
# them need not, nor its progress bars; train's parser needs the model's sizes, which come
# from the feature names alone (dipa.data.features); evaluate's and experiment's name only
# specs and folds; the scenario catalogue writes its XML without urllib and ssl at import
@pytest.mark.parametrize("name", list(commands.COMMANDS))
def test_a_commands_parser_loads_without_torch_pandas_or_numpy(name):
    code = (f"import sys; from dipa_sumo import cli; cli.build_parser({name!r}); "
            "print([m for m in ('torch', 'matplotlib', 'pandas', 'numpy', 'tqdm', 'ssl') if m in sys.modules])")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=120)
    assert out.stdout.strip() == "[]"


# one mistake per command that takes arguments, each refused with exit status 2
MISTAKES = {
    "demo": ["--minutes", "-1"],
    "import-map": ["--lanelet2", "map.osm", "--name", "bad name"],
    "generate": ["--scenario", "t_junction", "--seeds", "x", "--out", "{out}"],
    "simulate": ["--scenario", "no_such_scenario", "--predictor", "cv"],
    "train": ["--data", "nope:x", "--val", "nope:y", "--out", "{out}"],
    "fit-cv": ["--data", "nope:x", "--out", "{out}/cv.json"],
    "evaluate": ["--predictor", "cv", "--data", "nope:x"],
    "experiment": ["augmentation", "--real", "nope:x", "--val", "nope:y", "--synthetic", "nope:z",
                   "--out", "{out}", "--seeds", "x"],
    "realism": ["--real", "nope:x", "--synthetic", "nope:y", "--out", "{out}"],
    "calibrate": ["--scenario", "t_junction", "--real", "nope:x", "--trials", "0", "--out", "{out}/c.json"],
    "whatif": ["--scenario", "t_junction", "--decisions", "0", "--out", "{out}"],
}


def test_every_commands_help_and_a_users_mistakes_answer_without_torch_or_libsumo(tmp_path):
    # a command module imports at its top only what its parser needs (dipa_sumo.commands),
    # and a command checks its arguments before the work's imports: every command's module
    # is imported, and then each command is given its mistake
    runs = [[name] + [a.format(out=tmp_path) for a in args] for name, args in MISTAKES.items()]
    code = ("import sys; from dipa_sumo import cli, commands; [commands.load(n) for n in commands.COMMANDS]; "
            f"print([cli.main(argv) for argv in {runs!r}]); "
            "print([m for m in ('torch', 'matplotlib', 'libsumo') if m in sys.modules])")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=120)
    codes, loaded = out.stdout.strip().splitlines()
    assert codes == str([2] * len(MISTAKES))
    assert loaded == "[]"
    assert len(out.stderr.strip().splitlines()) == len(MISTAKES)     # one line each


def test_the_command_exits_without_the_collectors_passes():
    # with torch loaded they are most of a second of every command's exit
    out = exit_output("keep_a_cycle_until_exit()\nfrom dipa_sumo import cli; cli.main(['scenarios'])")
    assert "junction_priority" in out and not out.endswith("finalised")


def test_version_names_this_package_and_the_pinned_sumo_and_torch(capsys):
    with pytest.raises(SystemExit) as stop:
        cli.main(["--version"])
    assert stop.value.code == 0
    line = capsys.readouterr().out.strip()
    # the CPU wheel's version carries a local label (2.13.0+cpu)
    sumo, torch_version = pinned_version("eclipse-sumo"), pinned_version("torch")
    assert line.startswith(f"dipa-sumo {dipa.__version__} (SUMO {sumo}, torch {torch_version}")
    assert version("dipa-sumo") == dipa.__version__    # the installed metadata reads dipa/__init__.py
