from concurrent.futures import ProcessPoolExecutor

import pytest

from cosim.pool import run_tasks


def _fail(item: int) -> int:
    raise ValueError(f"task {item} failed")


def test_a_shutdown_that_breaks_does_not_hide_what_stopped_the_run(monkeypatch):
    # Ctrl-C also reaches the pool's processes, so its pipes can break while it shuts down
    real = ProcessPoolExecutor.shutdown

    def breaking(self, wait=True, *, cancel_futures=False):
        real(self, wait=True, cancel_futures=cancel_futures)
        if cancel_futures:
            raise BrokenPipeError("the pool's pipe broke")

    monkeypatch.setattr(ProcessPoolExecutor, "shutdown", breaking)
    with pytest.raises(ValueError, match="task 0 failed"):
        run_tasks(_fail, [0], backend="process", workers=1)
