"""Ctrl-C at safe points only, so that a run stopped by it still writes consistent outputs.

A KeyboardInterrupt raised halfway through scoring, recording or sending a message would
leave the scores, the recording or the pipe half-updated, and the outputs written after it
wrong or unreadable. Within `ctrl_c_deferred()`, Ctrl-C raises only inside
`interruptible()` (a predictor's call: one stuck in a loop can still be stopped) and at
`raise_pending()`, which a loop calls where its state is whole; elsewhere it waits for the
next of those. A second Ctrl-C while one waits raises at once, wherever it lands.
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator


class _Deferral:
    def __init__(self) -> None:
        self.pending = False
        self.open = False

    def handle(self, signum: int, frame: object) -> None:
        if self.open or self.pending:
            raise KeyboardInterrupt
        self.pending = True


_active: _Deferral | None = None


@contextlib.contextmanager
def ctrl_c_deferred() -> Iterator[None]:
    """Defer Ctrl-C within the block (in the main thread; elsewhere, where Python delivers
    no signals, nothing changes). A Ctrl-C that arrived before the block raises as the
    block starts; one still waiting when the block ends is dropped unless the caller asked
    `ctrl_c_pending()` or called `raise_pending()` first."""
    global _active
    if _active is not None or threading.current_thread() is not threading.main_thread():
        yield
        return
    deferral = _Deferral()
    previous = signal.signal(signal.SIGINT, deferral.handle)   # raises one already pending first
    _active = deferral
    try:
        yield
    finally:
        _active = None
        signal.signal(signal.SIGINT, previous)


@contextlib.contextmanager
def interruptible() -> Iterator[None]:
    """Within the block, Ctrl-C raises as usual (a waiting one raises as the block starts)."""
    deferral = _active
    if deferral is None:
        yield
        return
    raise_pending()
    deferral.open = True
    try:
        yield
    finally:
        deferral.open = False


_received: str | None = None      # "SIGINT" or "SIGTERM", once one arrived


@contextlib.contextmanager
def stop_signals_as_interrupts() -> Iterator[None]:
    """Within the block, take SIGTERM (a `kill`, a job scheduler's stop) as this process's Ctrl-C: it stops at
    the same safe points, removes its staging and keeps what it finished, instead of dying
    where it stands. Both are remembered: `terminated()` tells them apart, and
    `signalled()` says that an error raised after one (an import cut short by it) is the
    interrupt's doing, not a fault of its own."""
    def on_int(signum: int, frame: object) -> None:
        global _received
        _received = _received or "SIGINT"
        raise KeyboardInterrupt

    def on_term(signum: int, frame: object) -> None:
        global _received
        _received = "SIGTERM"
        handler = signal.getsignal(signal.SIGINT)    # Ctrl-C's, deferred to a safe point where it is
        if callable(handler):
            handler(signal.SIGINT, frame)
        else:
            raise KeyboardInterrupt

    global _received
    _received = None        # a command run again in the same process (a test) starts afresh
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, on_int), signal.signal(signal.SIGTERM, on_term)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous[0])
        signal.signal(signal.SIGTERM, previous[1])


def terminated() -> bool:
    """Whether a SIGTERM, not a Ctrl-C, interrupted this process."""
    return _received == "SIGTERM"


def signalled() -> bool:
    """Whether a Ctrl-C or SIGTERM reached this process (stop_signals_as_interrupts)."""
    return _received is not None


def ctrl_c_pending() -> bool:
    """Whether a Ctrl-C waits for the next safe point."""
    return _active is not None and _active.pending


def raise_pending() -> None:
    """Raise KeyboardInterrupt if a Ctrl-C waits: call where the caller's state is whole."""
    if _active is not None and _active.pending:
        _active.pending = False
        raise KeyboardInterrupt
