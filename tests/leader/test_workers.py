"""The worker pool: answers and failures come back tagged, and orphaned workers leave by themselves."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from leader import workers

ROOT = Path(__file__).resolve().parents[2]


class Scaled:
    """A handler with state built once per worker."""

    def __init__(self, factor: int):
        self.factor = factor

    def __call__(self, request):
        if request < 0:
            raise ValueError(f"negative request {request}")
        return self.factor * request


def test_answers_carry_worker_and_tag_and_failures_do_not_stop_a_worker():
    pool = workers.WorkerPool(2, Scaled, lambda i: (10 + i,))
    try:
        pool.submit(0, 1, tag="a")
        pool.submit(1, 1, tag="b")
        pool.submit(1, -1, tag="c")
        pool.submit(1, 2, tag="d")
        got = []
        while len(got) < 4:
            got += pool.answers(timeout=30)
        assert pool.pending == [0, 0]
        by_tag = {a.tag: a for a in got}
        assert (by_tag["a"].worker, by_tag["a"].result) == (0, 10)
        assert (by_tag["b"].result, by_tag["d"].result) == (11, 22)
        failed = by_tag["c"].result
        assert isinstance(failed, workers.Failed) and isinstance(failed.error, ValueError)
        assert "negative request -1" in failed.traceback
    finally:
        pool.close()


PARENT = """
import sys, time
from leader import workers
from tests.leader.test_workers import Scaled

pool = workers.WorkerPool(1, Scaled, lambda i: (1,))
pool.submit(0, 1)
pool.answers(timeout=60)
print(pool.procs[0].pid, flush=True)
time.sleep(600)
"""


def alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_a_worker_exits_when_its_parent_is_killed():
    parent = subprocess.Popen([sys.executable, "-c", PARENT], cwd=ROOT, stdout=subprocess.PIPE, text=True,
                              env={**os.environ, "PYTHONPATH": str(ROOT)}, start_new_session=True)
    try:
        worker = int(parent.stdout.readline())
        assert alive(worker)
        parent.send_signal(signal.SIGKILL)  # no chance to close its pool
        parent.wait(timeout=30)
        deadline = time.monotonic() + 30
        while alive(worker) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not alive(worker)
    finally:
        try:
            os.killpg(parent.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        parent.stdout.close()
