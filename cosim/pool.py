"""One `map(task, items)` with sequential, local-process and Ray back ends.

libsumo keeps one simulation per process, so parallel work means processes. They are
forked where that is safe (`start_method`), so that a worker begins with its parent's
imports instead of paying half a second to import numpy, pandas and libsumo again, and
spawned otherwise. With $RAY_ADDRESS set, the Ray back end joins that running cluster
instead of starting one on this machine.
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterable
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from typing import Any

from cosim.garbage_collection import no_collection_at_exit
from sumo_scenarios.errors import ScenarioError

BACKENDS = ("sequential", "process", "ray")
START_METHODS = ("fork", "spawn")
WAIT_POLL_S = 0.1   # how often the process back end calls on_wait while its tasks run


def start_method() -> str:
    """How the process back end starts its workers here: "fork" where that is safe, else "spawn".

    Forking is safe on Linux in a process that runs no other thread (a lock another thread
    holds at the fork stays held in the child forever), has no libsumo simulation loaded
    (the child would inherit it) and has not imported torch (whose native thread pools are
    not threads Python knows of, and do not survive a fork). macOS and Windows spawn."""
    libsumo = sys.modules.get("libsumo")
    if (sys.platform != "linux" or threading.active_count() > 1 or "torch" in sys.modules
            or (libsumo is not None and libsumo.simulation.isLoaded())):
        return "spawn"
    return "fork"


def run_tasks(fn: Callable[[Any], Any], items: Iterable[Any], backend: str = "process", workers: int = 1,
              on_result: Callable[[Any], None] | None = None, worker_initializer: Callable[..., None] | None = None,
              worker_initargs: tuple = (), on_wait: Callable[[], None] | None = None,
              method: str | None = None) -> list[Any]:
    """Apply `fn` to every item; results in item order. `on_result` sees each as it finishes.

    `worker_initializer(*worker_initargs)` runs first in each worker process of the process
    back end (the other back ends have none): it is how a multiprocessing queue, which
    cannot travel with a task, reaches the workers. `on_wait` is called in this thread
    every WAIT_POLL_S while the process back end waits for its tasks: how a caller reads
    such a queue without a thread of its own, which would rule out forking the workers.
    `method` ("fork" or "spawn") overrides start_method()'s choice."""
    items = list(items)
    if backend not in BACKENDS:
        raise ScenarioError(f"unknown backend {backend!r}; expected one of {', '.join(BACKENDS)}")
    if method is not None and method not in START_METHODS:
        raise ScenarioError(f"unknown start method {method!r}; expected one of {', '.join(START_METHODS)}")
    if backend == "sequential":
        results = []
        for item in items:
            results.append(fn(item))
            if on_result:
                on_result(results[-1])
        return results
    if backend == "process":
        quiet_resource_tracker()
        out: list[Any] = [None] * len(items)
        # a worker's exit is part of the pool's wall time: without the collector's passes it is
        # a fraction of what it is with pandas and libsumo loaded (benchmarks/bench_exit.py)
        context = mp.get_context(method or start_method())
        pool = ProcessPoolExecutor(max_workers=max(1, workers), mp_context=context,
                                   initializer=_start_worker,
                                   initargs=(os.getpid(), worker_initializer, worker_initargs))
        try:
            futures = {pool.submit(_run_in_worker, fn, item): i for i, item in enumerate(items)}
            pending = set(futures)
            while pending:
                done, pending = wait(pending, timeout=WAIT_POLL_S if on_wait else None,
                                     return_when=FIRST_COMPLETED)
                for fut in done:
                    try:
                        out[futures[fut]] = fut.result()
                    except BrokenProcessPool:
                        raise ScenarioError("a worker process died without its result (killed, or out of "
                                            "memory?); finished outputs are kept: rerun to complete them, with "
                                            "fewer --workers if memory ran out") from None
                    if on_result:
                        on_result(out[futures[fut]])
                if on_wait:
                    on_wait()
        except BaseException:
            # Ctrl-C or a failed task: queued tasks never start, instead of running them all
            # first: those not yet handed to a worker are cancelled, and a worker that got the
            # same Ctrl-C fails the ones it holds (_run_in_worker). The pool's own pipes may
            # have broken with its processes: the error to raise is what stopped the run, not
            # a BrokenPipeError from the shutdown
            processes = list((getattr(pool, "_processes", None) or {}).values())
            with contextlib.suppress(OSError):
                pool.shutdown(wait=False, cancel_futures=True)
            stop_workers(processes)
            raise
        pool.shutdown()
        return out
    return _run_ray(fn, items, workers, on_result)


# set in a worker process once it was told to stop: Ctrl-C reaches the whole process group,
# and the worker would otherwise go on with the tasks the executor queued ahead
_interrupted = False
_in_task = False


def _stop(signum: int, frame: object) -> None:
    """A worker's SIGINT or SIGTERM, taken once: the task it runs stops with a
    KeyboardInterrupt and cleans up undisturbed (later signals, such as the pool's own stop
    after a terminal's Ctrl-C, are ignored); a worker between tasks has nothing to clean and
    exits at once, without a traceback."""
    global _interrupted
    for s in (signal.SIGINT, signal.SIGTERM):     # a no-op, not SIG_IGN: one already on its way would
        signal.signal(s, _ignore)                 # then raise "ignored due to race condition"
    _interrupted = True
    if _in_task:
        _raise_outside_finalisers(frame)
        return
    os._exit(128 + signum)


def _raise_outside_finalisers(frame: object) -> None:
    """KeyboardInterrupt where the signal found the task, unless that is inside a __del__:
    Python prints an exception raised there as "Exception ignored" and drops it, so the
    task would go on. Then it is raised a millisecond later, by an alarm, once out of it."""
    while frame is not None:
        if frame.f_code.co_name == "__del__":
            signal.signal(signal.SIGALRM, lambda signum, later: _raise_outside_finalisers(later))
            signal.setitimer(signal.ITIMER_REAL, 0.001)
            return
        frame = frame.f_back
    raise KeyboardInterrupt


def _ignore(signum: int, frame: object) -> None:
    pass


def _run_in_worker(fn: Callable[[Any], Any], item: Any) -> Any:
    global _in_task
    if _interrupted:
        raise KeyboardInterrupt
    _in_task = True
    try:
        return fn(item)
    finally:
        _in_task = False


# the warning multiprocessing's resource tracker (a process of its own) prints when a parent
# was killed outright: it then removes the parent's semaphores itself, and its lines on the
# terminal would tell the user nothing to do
_TRACKER_WARNING = "ignore::UserWarning:multiprocessing.resource_tracker"


def quiet_resource_tracker() -> None:
    """Have the tracker start without that warning: it takes this interpreter's -W options
    when it starts, which is at the first semaphore a process makes (a queue, a pool)."""
    if _TRACKER_WARNING not in sys.warnoptions:
        sys.warnoptions.append(_TRACKER_WARNING)


def die_with_parent(parent_pid: int) -> None:
    """Have the kernel kill this process when its parent dies (Linux), so that a parent
    killed by SIGKILL or SIGTERM leaves no worker behind holding memory and the output's
    lock; elsewhere, and where the parent is already gone, nothing is held up: a worker
    whose parent died before this call exits at once."""
    if sys.platform == "linux":
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    if os.getppid() != parent_pid:
        os._exit(1)


PR_SET_PDEATHSIG = 1     # <linux/prctl.h>
STOP_GRACE_S = 5.0       # how long stopped workers get to end their task at a safe point


def stop_workers(processes: list) -> None:
    """Stop the pool's worker processes now: SIGINT first, which each takes at a safe point
    of its task (its staging is removed), then SIGKILL for any still running after
    STOP_GRACE_S. Without this, a parent interrupted alone would wait at its exit for the
    workers to finish every task already handed to them."""
    for p in processes:
        with contextlib.suppress(OSError, ValueError, AttributeError):
            os.kill(p.pid, signal.SIGINT)
    deadline = time.monotonic() + STOP_GRACE_S
    for p in processes:
        with contextlib.suppress(OSError, ValueError, AttributeError, AssertionError):
            p.join(max(0.0, deadline - time.monotonic()))
            if p.is_alive():
                p.kill()
                p.join()


def _start_worker(parent_pid: int, initializer: Callable[..., None] | None, initargs: tuple) -> None:
    die_with_parent(parent_pid)
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, _stop)
    no_collection_at_exit()
    if initializer is not None:
        initializer(*initargs)


def _run_ray(fn, items, workers, on_result):
    try:
        import ray
    except ImportError:
        raise ScenarioError("--backend ray needs Ray: pip install 'dipa-sumo[ray]'") from None
    started = not ray.is_initialized()
    if started and os.environ.get("RAY_ADDRESS"):   # a running cluster (`ray start`): its nodes set the CPUs
        ray.init(log_to_driver=False)
    elif started:                                   # a private one on this machine
        ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False)
    try:
        # workers are reused across tasks: a libsumo run closes its simulation at its end,
        # and the next one starts afresh in the same process, without its start-up cost
        remote = ray.remote(num_cpus=1)(fn)
        refs = [remote.remote(item) for item in items]
        index = {ref: i for i, ref in enumerate(refs)}
        out: list[Any] = [None] * len(items)
        pending = list(refs)
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            out[index[done[0]]] = ray.get(done[0])
            if on_result:
                on_result(out[index[done[0]]])
        return out
    finally:
        if started:
            ray.shutdown()
