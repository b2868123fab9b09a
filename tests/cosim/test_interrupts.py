"""Ctrl-C waits for a safe point inside ctrl_c_deferred, except inside interruptible()."""

import os
import signal
import threading

import pytest

from cosim.interrupts import ctrl_c_deferred, ctrl_c_pending, interruptible, raise_pending

pytestmark = pytest.mark.integration


def ctrl_c() -> None:
    """A Ctrl-C to this process: delivered before os.kill returns, handled right after."""
    os.kill(os.getpid(), signal.SIGINT)


def test_a_ctrl_c_waits_for_the_next_safe_point():
    with ctrl_c_deferred():
        ctrl_c()                      # halfway through some update: nothing raised here
        assert ctrl_c_pending()
        with pytest.raises(KeyboardInterrupt):
            raise_pending()
        assert not ctrl_c_pending()
        raise_pending()               # nothing waits any more


def test_inside_interruptible_a_ctrl_c_raises_at_once():
    with ctrl_c_deferred():
        with pytest.raises(KeyboardInterrupt):
            with interruptible():
                ctrl_c()
                pytest.fail("not interrupted")


def test_a_waiting_ctrl_c_raises_as_an_interruptible_block_starts():
    entered = []
    with ctrl_c_deferred():
        ctrl_c()
        with pytest.raises(KeyboardInterrupt):
            with interruptible():
                entered.append(True)
    assert entered == []


def test_a_second_ctrl_c_raises_wherever_it_lands():
    with ctrl_c_deferred():
        ctrl_c()
        with pytest.raises(KeyboardInterrupt):
            ctrl_c()


def test_python_s_own_handler_is_back_after_the_block():
    with ctrl_c_deferred():
        pass
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    with pytest.raises(KeyboardInterrupt):
        ctrl_c()


def test_outside_the_main_thread_nothing_changes():
    seen = []

    def run() -> None:
        with ctrl_c_deferred():
            with interruptible():
                raise_pending()
                seen.append(ctrl_c_pending())

    thread = threading.Thread(target=run)
    thread.start()
    thread.join()
    assert seen == [False]


def test_an_error_an_interrupt_caused_is_reported_as_the_interrupt(capsys, monkeypatch):
    """A Ctrl-C or SIGTERM that lands inside an import (numpy's, say) surfaces as an
    ImportError: the command says it was interrupted, in one line, not the ImportError."""
    import signal

    from dipa_sumo import cli
    from dipa_sumo.commands import scenarios

    def run(args):
        try:
            signal.raise_signal(signal.SIGTERM)
        except KeyboardInterrupt:
            raise ImportError('PyCapsule_Import could not import module "datetime"') from None

    monkeypatch.setattr(scenarios, "run", run)
    assert cli.main(["scenarios"]) == 143
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler      # the caller's handlers are back
    err = capsys.readouterr().err
    assert err.strip() == "dipa-sumo scenarios: terminated (SIGTERM); completed outputs are kept"
