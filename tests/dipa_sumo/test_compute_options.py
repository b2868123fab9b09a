"""--threads and $DIPA_SUMO_THREADS: the flag, then the variable, then the command's own
default (the online loop's single thread), then the usable cores."""

import argparse

import pytest
import torch

from dipa.errors import UserInputError
from dipa_sumo.commands.compute import ENV, ONLINE_THREADS, apply_threads, usable_cores


@pytest.fixture
def restore_threads(monkeypatch):
    monkeypatch.delenv(ENV, raising=False)
    before = torch.get_num_threads()
    yield
    torch.set_num_threads(before)


@pytest.mark.parametrize(("flag", "env", "default", "expected"), [
    pytest.param(None, None, ONLINE_THREADS, ONLINE_THREADS, id="the-commands-default"),
    pytest.param(None, "3", ONLINE_THREADS, 3, id="the-variable-over-the-default"),
    pytest.param(2, "3", ONLINE_THREADS, 2, id="the-flag-over-the-variable"),
])
def test_threads_come_from_flag_then_variable_then_default(restore_threads, monkeypatch, flag, env, default, expected):
    if env is not None:
        monkeypatch.setenv(ENV, env)
    assert apply_threads(argparse.Namespace(threads=flag), default=default) == expected
    assert torch.get_num_threads() == expected


def test_without_a_default_the_usable_cores_cap_torchs_own(restore_threads):
    torch.set_num_threads(64)
    assert apply_threads(argparse.Namespace(threads=None)) == min(64, usable_cores())


def test_a_command_without_the_flag_reads_the_variable(restore_threads, monkeypatch):
    monkeypatch.setenv(ENV, "2")
    assert apply_threads(argparse.Namespace(), default=ONLINE_THREADS) == 2


@pytest.mark.parametrize("value", ["0", "two"])
def test_a_bad_variable_is_refused_by_name(restore_threads, monkeypatch, value):
    monkeypatch.setenv(ENV, value)
    with pytest.raises(UserInputError, match=f"{ENV} '{value}': expected a whole number of at least 1"):
        apply_threads(argparse.Namespace(threads=None), default=ONLINE_THREADS)
