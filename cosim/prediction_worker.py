"""Online prediction in a second process, beside the simulation.

libsumo holds the GIL while SUMO steps, so a thread cannot predict while SUMO steps; a
process can. The run's own process steps SUMO and records. Every prediction tick and every
simulated minute, it sends the frames recorded since its last send through a pipe to a
forked worker. The worker mirrors the recording (TrackRecorder.extend) and does the same
frame-by-frame work as a run in one process (cosim.online_predicting), so both give the
same outputs.

The pipe holds about a megabyte, a few ticks of a busy junction. Where prediction is
slower than the simulation, the simulation waits for it rather than queueing frames
without bound.
"""

from __future__ import annotations

import contextlib
import fcntl
import multiprocessing as mp
import os
import signal
import sys
import threading
import traceback
from multiprocessing.connection import Connection

import numpy as np
import torch

from cosim.interrupts import ctrl_c_deferred, ctrl_c_pending, raise_pending
from cosim.online_predicting import OnlinePredicting, PredictingOutcome, PredictorFailed, interrupted_at
from cosim.pool import die_with_parent
from cosim.recorder import RecordedFrames, TrackRecorder

_HELD_DURING_FORK = {signal.SIGINT, signal.SIGTERM}
PIPE_BYTES = 1 << 20     # Linux's default ceiling for an unprivileged pipe (/proc/sys/fs/pipe-max-size)


class WorkerDied(RuntimeError):
    """The prediction worker ended without handing back its outcome: killed or exited
    (`worker_traceback` None), or failed with an exception (its traceback)."""

    def __init__(self, message: str, worker_traceback: str | None = None):
        super().__init__(message if worker_traceback is None else f"{message}; the worker's traceback:\n"
                                                                  f"{worker_traceback}")
        self.worker_traceback = worker_traceback


def worker_is_possible() -> str | None:
    """Why this process cannot predict in a forked worker (None: it can).

    Forking keeps this process's imports, predictors and torch settings without a pickle,
    and is safe only on Linux, with no other Python thread running (a lock it holds at the
    fork stays held in the child), CUDA not yet started (a forked child cannot use it), and
    torch on one thread, as simulate runs it: a child that runs OpenMP on more threads
    than one after its parent has waits forever for the parent's threads, which a fork
    does not copy."""
    if sys.platform != "linux":
        return f"forking is not safe on {sys.platform}"
    if threading.active_count() > 1:
        return "another thread is running"
    if torch.cuda.is_initialized():
        return "CUDA is in use"
    if torch.get_num_threads() > 1:
        return f"torch runs on {torch.get_num_threads()} threads, and a forked worker can run on one only"
    return None


class PredictionWorker:
    """A forked process running `predicting` on a mirror of `recorder` (call `send` after
    the frames that need work: each prediction tick and minute), until `finish`."""

    def __init__(self, predicting: OnlinePredicting, recorder: TrackRecorder):
        context = mp.get_context("fork")
        frames_out, self._frames = context.Pipe(duplex=False)
        self._back, back_in = context.Pipe(duplex=False)
        _widen(self._frames)
        self._process = context.Process(target=_serve, name="dipa-prediction-worker", daemon=True,
                                        args=(predicting, frames_out, back_in, (self._frames, self._back),
                                              os.getpid()))
        # the child starts with Ctrl-C and SIGTERM held until its own handlers stand: one
        # landing during the fork would run this process' handlers in the child, inside
        # the at-fork hooks (logging's), where no exception can be handled
        held = signal.pthread_sigmask(signal.SIG_BLOCK, _HELD_DURING_FORK)
        try:
            self._process.start()
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, held)
        frames_out.close()       # the child's ends: its exit must show as the pipes' end here
        back_in.close()
        self._recorder = recorder
        self._sent: int | None = None
        self.rolling: dict[str, str] = {}
        self.stopped = False     # a predictor failed or was interrupted: the worker takes no more frames

    def send(self) -> None:
        """Send the frames recorded since the last send (nothing once the worker stopped)."""
        self._read_news()
        if self.stopped:
            return
        recorded = self._recorder.recorded_since(self._sent)
        if not recorded.frames:
            return
        # one buffer of keys and one of values, written as they are: a pickle of each
        # frame's arrays would copy every array once more in the simulation's process
        if not self._put(("frames", recorded.frames, [len(k) for k in recorded.keys], recorded.new_tracks),
                         np.concatenate(recorded.keys), np.concatenate(recorded.values, axis=1)):
            self.stopped = True  # it died: finish() says how
            return
        self._sent = recorded.frames[-1]

    def finish(self, interrupted: str | None = None) -> tuple[PredictingOutcome, str | None, bool]:
        """Send what is left, end the worker and hand back its outcome, with the message of
        a failure or interruption (None: it ran to the end) and whether it was interrupted.
        `interrupted`: this process's Ctrl-C, as interrupted_at says it. A Ctrl-C while
        the worker finishes waits for it; a second stops at once."""
        with ctrl_c_deferred():
            self.send()
            self._put(("end", interrupted))
            self._frames.close()
            while True:
                message = self._receive()
                if message[0] == "done":
                    break
        self._back.close()
        _, outcome, stopped, was_interrupted = message
        return outcome, stopped, was_interrupted

    def join(self) -> None:
        """Wait for the worker's exit after `finish`."""
        self._process.join()

    def kill(self) -> None:
        """Stop the worker at once (this process is stopping)."""
        if self._process.is_alive():
            self._process.kill()
        self._process.join()

    def _put(self, message: tuple, *arrays: np.ndarray) -> bool:
        """Send `message` and then `arrays` (False: the worker is gone). Callers defer
        Ctrl-C (cosim.interrupts): a message cut short would leave the rest unreadable."""
        try:
            self._frames.send(message)
            for array in arrays:
                self._frames.send_bytes(array)
            return True
        except (BrokenPipeError, ConnectionResetError):
            return False

    def _read_news(self) -> None:
        while not self.stopped and self._back.poll():
            message = self._receive()
            if message[0] == "rolling":
                self.rolling = message[1]
            elif message[0] == "stopped":
                self.stopped = True

    def _receive(self) -> tuple:
        try:
            message = self._back.recv()
        except EOFError:
            self._process.join()
            raise WorkerDied(f"the prediction worker ended (exit code {self._process.exitcode}) without its "
                             "results; rerun with --in-process to predict in the simulation's process") from None
        if message[0] == "oserror":
            self._process.join()
            raise OSError(*message[1:])
        if message[0] == "error":
            self._process.join()
            raise WorkerDied(f"the prediction worker failed: {message[1].strip().splitlines()[-1]}", message[1])
        return message


def _tell(back: Connection, message: tuple) -> None:
    """Hand a failure back, unless the run's process is gone already (nobody to tell)."""
    with contextlib.suppress(BrokenPipeError, ConnectionResetError):
        back.send(message)


def _widen(connection: Connection) -> None:
    # an older kernel or a lower ceiling: the default pipe still works
    with contextlib.suppress(AttributeError, OSError):
        fcntl.fcntl(connection.fileno(), fcntl.F_SETPIPE_SZ, PIPE_BYTES)


def _received_frames(message: tuple, frames: Connection) -> RecordedFrames:
    """The frames PredictionWorker.send sent: `message` and the two buffers after it."""
    _, numbers, sizes, new_tracks = message
    keys = np.frombuffer(frames.recv_bytes(), np.int64)
    values = np.frombuffer(frames.recv_bytes(), np.float64).reshape(-1, len(keys))   # [7, rows]
    cuts = np.cumsum(sizes)[:-1]
    return RecordedFrames(numbers, np.split(keys, cuts), np.split(values, cuts, axis=1), new_tracks)


def _serve(predicting: OnlinePredicting, frames: Connection, back: Connection, parents_ends: tuple[Connection, ...],
           parent_pid: int) -> None:
    """The worker: mirror the frames, do their work, and after "end" hand back the outcome.

    A terminal's Ctrl-C reaches this process too. As in a run in one process, it stops the
    predictions at the next safe point or inside a predictor (one stuck in a loop
    included), and what was scored is handed back."""
    die_with_parent(parent_pid)
    for end in parents_ends:    # else the parent's end of the frames stays open here, and its exit unseen
        end.close()
    torch.set_num_threads(1)    # as worker_is_possible asked of the parent: OpenMP's pool stays unused
    stopped: str | None = None
    interrupted = False
    try:
        with ctrl_c_deferred():
            signal.pthread_sigmask(signal.SIG_UNBLOCK, _HELD_DURING_FORK)   # held since the fork
            while True:
                try:
                    message = frames.recv()
                    if message[0] == "end":
                        if message[1] is not None and stopped is None:
                            stopped, interrupted = message[1], True
                        break
                    recorded = _received_frames(message, frames)
                    if stopped is not None:
                        continue         # drain until "end", so that a send never blocks on a full pipe
                    for one in recorded.one_by_one():   # the mirror holds what the recording held at each frame
                        predicting.recorder.extend(one)
                        predicting.after_step(one.frames[0])
                        raise_pending()
                    rolling = predicting.rolling()
                    if rolling:
                        back.send(("rolling", rolling))
                except PredictorFailed as exc:
                    stopped = str(exc)
                    back.send(("stopped",))
                except KeyboardInterrupt:
                    if stopped is None:
                        stopped, interrupted = interrupted_at(predicting.frame), True
                        back.send(("stopped",))
            if ctrl_c_pending() and stopped is None:
                stopped, interrupted = interrupted_at(predicting.frame), True
            back.send(("done", predicting.finish(), stopped, interrupted))
    except EOFError:             # the run's process closed the frames without "end": it is gone or stopping
        predicting.abort()
    except OSError as exc:       # the machine's fault (a full disk, a file-size limit), not the code's
        predicting.abort()
        _tell(back, ("oserror", exc.errno, exc.strerror or str(exc), exc.filename))
    except BaseException:
        predicting.abort()
        _tell(back, ("error", traceback.format_exc()))
    finally:
        predicting.recorder.close()
