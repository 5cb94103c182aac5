"""Local worker processes: the one pool that the planner actors and the evaluation protocol share.

A :class:`WorkerPool` starts ``num_workers`` processes (``spawn`` context:
each child imports the project afresh and loads the numba kernels from their
on-disk cache, never a forked copy of the parent's threads). Worker ``i``
builds its handler once, ``make_handler(*args_of(i))`` (a planner actor, or
the protocol's episode runner), then answers the requests sent to its own
inbox in order; every answer goes to one shared outbox tagged with the
worker's index and the request's tag. A handler that raises answers with a
:class:`Failed` and goes on serving; one that cannot be built answers every
request that way.

Children run one BLAS / OpenMP thread each (:func:`single_threaded_children`)
and leave by themselves when their parent dies (:func:`exit_with_parent`): a
SIGKILL gives the parent no chance to stop them, and they would otherwise
wait on their inbox for ever.
"""

from __future__ import annotations

import multiprocessing
import os
import pickle
import queue
import threading
import time
import traceback
from dataclasses import dataclass
from typing import Any, Callable

CONTEXT = "spawn"
_THREAD_VARS = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")
# How often a wait for answers checks that the workers are still alive [s].
_LIVENESS_S = 1.0


def single_threaded_children() -> None:
    """Give children started from now on one BLAS / OpenMP thread each (unless the user set more).

    Spawned children inherit the environment; two workers on two cores each
    running a thread pool would oversubscribe them.
    """
    for var in _THREAD_VARS:
        os.environ.setdefault(var, "1")


def exit_with_parent(parent: int, poll_s: float = 1.0) -> None:
    """Start a daemon thread that ends this process once its parent ``parent`` (a pid) is gone.

    Args:
        parent: the pid of the process whose death ends this one.
        poll_s: how often the parent is checked [s].
    """

    def watch():
        while os.getppid() == parent:
            time.sleep(poll_s)
        os._exit(1)

    threading.Thread(target=watch, daemon=True, name="exit-with-parent").start()


class WorkerError(RuntimeError):
    """Worker processes died (killed, or out of memory) with requests outstanding."""


@dataclass
class Failed:
    """A request's answer when its handler raised.

    Attributes:
        error: the exception (a RuntimeError with its text where it cannot be pickled).
        traceback: the worker's formatted traceback.
    """

    error: BaseException
    traceback: str


@dataclass
class Answer:
    """One request's answer: which worker, the request's tag, and the result or a :class:`Failed`."""

    worker: int
    tag: Any
    result: Any


def _failed(exc: BaseException) -> Failed:
    try:
        pickle.loads(pickle.dumps(exc))  # some pickle but cannot be rebuilt (required arguments)
    except Exception:  # noqa: BLE001 - any exception must reach the parent as text at least
        exc = RuntimeError(f"{type(exc).__name__}: {exc}")
    return Failed(exc, traceback.format_exc())


def _serve(index: int, make_handler: Callable, args: tuple, inbox, outbox, parent: int) -> None:
    exit_with_parent(parent)
    try:
        handler, broken = make_handler(*args), None
    except Exception as exc:  # noqa: BLE001 - answered to every request
        handler, broken = None, _failed(exc)
    try:
        while (message := inbox.get()) is not None:
            tag, request = message
            if broken is not None:
                outbox.put(Answer(index, tag, broken))
                continue
            try:
                result = handler(request)
            except Exception as exc:  # noqa: BLE001 - the parent decides what a failure means
                result = _failed(exc)
            outbox.put(Answer(index, tag, result))
    except KeyboardInterrupt:  # Ctrl-C reaches the whole process group; the parent shuts the pool down
        pass


class WorkerPool:
    """``num_workers`` local processes, each serving the requests sent to it.

    Args:
        num_workers: processes to start.
        make_handler: a picklable callable (a module-level function or class);
            worker ``i`` calls ``make_handler(*args_of(i))`` once and then
            ``handler(request)`` per request.
        args_of: worker index -> the arguments of ``make_handler`` (picklable).
        name: process name prefix (``NAME-i``).
    """

    def __init__(self, num_workers: int, make_handler: Callable, args_of: Callable[[int], tuple] = lambda i: (),
                 name: str = "leader-worker"):
        if num_workers < 1:
            raise ValueError(f"a worker pool needs at least one worker, got {num_workers}")
        single_threaded_children()
        ctx = multiprocessing.get_context(CONTEXT)
        self.outbox = ctx.Queue()
        self.inboxes = [ctx.Queue() for _ in range(num_workers)]
        self.pending = [0] * num_workers
        """Requests sent to each worker and not yet answered."""
        self.procs = [ctx.Process(target=_serve, name=f"{name}-{i}", daemon=True,
                                  args=(i, make_handler, tuple(args_of(i)), self.inboxes[i], self.outbox,
                                        os.getpid()))
                      for i in range(num_workers)]
        for p in self.procs:
            p.start()

    @property
    def num_workers(self) -> int:
        return len(self.procs)

    def submit(self, worker: int, request: Any, tag: Any = None) -> None:
        """Queue ``request`` (picklable) for worker ``worker``; its answer carries ``tag``."""
        self.inboxes[worker].put((tag, request))
        self.pending[worker] += 1

    def answers(self, timeout: float | None = None) -> list[Answer]:
        """The answers that arrive within ``timeout`` seconds (None: wait for one), and any already there.

        Raises:
            WorkerError: a worker process died while nothing arrived.
        """
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            wait = _LIVENESS_S if deadline is None else max(0.0, min(_LIVENESS_S, deadline - time.monotonic()))
            try:
                out = [self.outbox.get(timeout=wait)]
                break
            except queue.Empty:
                dead = [p.name for p in self.procs if not p.is_alive()]
                if dead:
                    raise WorkerError(f"worker processes died: {', '.join(dead)}") from None
                if deadline is not None and time.monotonic() >= deadline:
                    return []
        while True:
            try:
                out.append(self.outbox.get_nowait())
            except queue.Empty:
                break
        for answer in out:
            self.pending[answer.worker] -= 1
        return out

    def close(self, timeout: float = 10.0) -> None:
        """Ask every worker to stop after the requests it has, and kill those still running after ``timeout`` [s]."""
        for inbox in self.inboxes:
            inbox.put(None)
        for p in self.procs:
            p.join(timeout=timeout)
            if p.is_alive():
                p.kill()
                p.join()
