import os

from dipa_sumo import cli
from dipa_sumo.commands import scenarios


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
