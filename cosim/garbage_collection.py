"""Keeping Python's full garbage-collection passes short during a simulation loop and at exit.

With torch, pandas and libsumo imported a process holds ~200 k objects that live until it
exits, and every full (generation 2) pass walks all of them: as long as dozens of
simulation steps, which in a short benchmark run is a large share of its wall time.
Freezing the objects alive when the loop starts leaves them out of every pass; what the
loop itself creates is collected as before.

The interpreter's shut-down makes such passes too, over everything still alive, just
before the operating system reclaims the whole process anyway: with torch imported that
is most of the time a command takes to exit (`benchmarks/bench_exit.py`).
"""

from __future__ import annotations

import atexit
import gc
from collections.abc import Iterator
from contextlib import contextmanager


@contextmanager
def startup_objects_frozen() -> Iterator[None]:
    """Within the block, objects alive at its start are not walked by the collector
    (gc.freeze); at its end they are collectable again (gc.unfreeze). A freeze already in
    place (an outer block's, or the caller's own) is left exactly as it is."""
    ours = gc.get_freeze_count() == 0
    if ours:
        gc.freeze()
    try:
        yield
    finally:
        if ours:
            gc.unfreeze()


def no_collection_at_exit() -> None:
    """Let this process exit without the collector's passes over the objects still alive.

    Registers gc.freeze as an exit handler (once, however often this is called); the
    handlers registered before it still run after it, and files, locks and libsumo are
    closed as before. What is given up is finalising cyclic garbage left at exit, which
    Python never promises (a file must be closed by its owner, never by the collector).
    """
    atexit.unregister(gc.freeze)
    atexit.register(gc.freeze)
