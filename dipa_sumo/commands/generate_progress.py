"""`generate`'s progress bars, fed by the shards' workers. The command imports this only
once it has shards to run, so that its --help answers without tqdm (bench_cli.py)."""

from __future__ import annotations

import functools
import multiprocessing as mp
import queue
import sys

from tqdm import tqdm

from cosim.generation import ShardTask, generate_shard, report_progress_to
from cosim.pool import quiet_resource_tracker, run_tasks
from dipa.runtime.progress import ProgressBar


def run_with_progress(todo: list[ShardTask], backend: str, workers: int) -> None:
    """Generate the `todo` shards on `workers` of `backend` (cosim.pool.run_tasks), with two
    bars on a terminal; in a log (no terminal), where bars would leave escape codes, one
    plain line per finished shard instead."""
    seconds = sum(t.simulated_s for t in todo)
    interactive = sys.stderr.isatty()
    sim_bar = ProgressBar(total=round(seconds), desc="simulated s", unit="s", position=1, disable=not interactive)
    shard_bar = ProgressBar(total=len(todo), desc="shards", unit="shard", position=0, disable=not interactive)
    done = []

    def finished(result: dict) -> None:
        shard_bar.update()
        done.append(result)
        if not interactive:
            print(f"[{len(done)}/{len(todo)}] {result['shard']}", flush=True)

    fn, worker_setup, drain = generate_shard, {}, None
    if backend == "sequential":
        fn = functools.partial(generate_shard, progress_queue=_Direct(sim_bar))
    elif backend == "process":   # Ray workers cannot reach a local queue: progress per shard only
        # handed to each worker as it starts, not through a manager process, whose start, stop
        # and round trip per report would all be paid in series with the shards; read by
        # this thread while it waits, since a thread of its own would keep the workers from
        # being forked (cosim.pool.start_method)
        quiet_resource_tracker()
        reports = mp.get_context("spawn").Queue()
        drain = functools.partial(move_reports, reports, sim_bar)
        worker_setup = {"worker_initializer": report_progress_to, "worker_initargs": (reports,), "on_wait": drain}
    try:
        run_tasks(fn, todo, backend=backend, workers=workers, on_result=finished, **worker_setup)
        if drain:    # every worker has exited, so every report is in the queue
            drain()
    finally:
        sim_bar.close()
        shard_bar.close()


class _Direct:
    """A queue stand-in that updates the bar in-process (sequential runs)."""

    def __init__(self, bar: tqdm):
        self.bar = bar

    def put(self, seconds: float) -> None:
        self.bar.update(seconds)


def move_reports(reports, bar: tqdm) -> None:
    """Move the simulated seconds that worker processes have reported so far onto `bar`."""
    while True:
        try:
            bar.update(reports.get_nowait())
        except queue.Empty:
            return
