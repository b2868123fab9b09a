"""keep_freed_memory: a loop that allocates and frees blocks of 1-24 MB, as a prediction
tick and a flush of scores do, stops paying page faults for each reuse."""

import subprocess
import sys

import pytest

pytestmark = pytest.mark.integration

LOOP = """
import resource, sys
import numpy as np
from cosim.memory_reuse import keep_freed_memory
kept = keep_freed_memory() if sys.argv[1] == "keep" else False
def work():
    for _ in range(5):
        for mb in (1, 3, 6, 12, 24):
            a = np.ones(mb * 2**17)
            b = a * 2.0
            del a, b
work()                                   # the first pass takes its pages from the kernel
before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
work()
print(kept, resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
"""


def faults_of_a_second_pass(mode: str) -> tuple[str, int]:
    out = subprocess.run([sys.executable, "-c", LOOP, mode], capture_output=True, text=True, check=True, timeout=120)
    kept, faults = out.stdout.split()
    return kept, int(faults)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's mallopt: Linux only")
def test_freed_blocks_are_reused_without_page_faults():
    kept, faults_kept = faults_of_a_second_pass("keep")
    if kept != "True":
        pytest.skip("this C library has no mallopt (not glibc)")
    _, faults_default = faults_of_a_second_pass("default")
    # a pass maps 50 blocks: by default each faults its pages in again (about 15 k faults
    # with 4 kB pages, at least one a block where huge pages back them), once kept none do
    assert faults_default >= 50
    assert faults_kept * 10 < faults_default


def test_elsewhere_nothing_changes(monkeypatch):
    from cosim import memory_reuse

    monkeypatch.setattr(memory_reuse.sys, "platform", "darwin")
    assert memory_reuse.keep_freed_memory() is False
