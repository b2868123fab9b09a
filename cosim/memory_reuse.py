"""Keeping freed memory for reuse in the online loop, where glibc's malloc would give it back.

Each prediction tick and each flush of scores allocates and frees temporaries of a few
hundred kB to a few MB: a busy junction's pair encodings, the metrics' float64 passes.
glibc serves blocks that large with fresh pages from the kernel (above its mmap threshold)
or returns the top of its heap once enough is free (its trim threshold), so each reuse
starts with page faults, and the simulation's own steps after a tick meet a colder
machine. On a quiet 2-core machine, bench_online's constant-velocity tick at the busy
junction took 0.6-1.0 ms longer this way (its scoring, its bridge and the steps after it),
and ratio_cv rose from 0.72-0.74 to 0.78 with the memory kept (`--give-memory-back` is the
baseline; benchmarks/README.md).
Keeping it costs no memory over a long run: bench_memory's 20 simulated minutes grew by
the same MB per minute and peaked at the same RSS either way.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import sys

_M_TRIM_THRESHOLD = -1
_M_MMAP_THRESHOLD = -3
# the largest mmap threshold glibc accepts on 64-bit systems: every block below it comes
# from the heap, where a freed block waits for the next allocation
KEEP_BELOW_BYTES = 32 * 2**20
TRIM_ABOVE_BYTES = 2**30


def keep_freed_memory() -> bool:
    """Have glibc serve blocks under KEEP_BELOW_BYTES from its heap and keep up to
    TRIM_ABOVE_BYTES of freed heap for reuse, for the rest of this process. True where it
    took effect (Linux with glibc); elsewhere nothing changes and it returns False."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        mallopt = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6").mallopt
    except (OSError, AttributeError):     # a C library without mallopt (musl)
        return False
    mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
    return bool(mallopt(_M_MMAP_THRESHOLD, KEEP_BELOW_BYTES)) and bool(mallopt(_M_TRIM_THRESHOLD, TRIM_ABOVE_BYTES))
