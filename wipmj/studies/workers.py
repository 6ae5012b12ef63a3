"""Worker processes that never outlive the run: the process pools of validate, claims and sweep.

A worker dies with its parent (Linux's parent-death signal: even a SIGKILL of the parent takes the
workers with it), and a run that is interrupted (Ctrl-C, SIGTERM, an error) terminates its
workers at once instead of waiting for their episodes to end; finished work is already saved.
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import ctypes
import multiprocessing
import os
import signal
import sys

_PR_SET_PDEATHSIG = 1


def _die_with_parent() -> None:
    """Pool initializer: SIGKILL when the parent dies; SIGTERM back to its default (the parent's
    handler, inherited by fork, is for the parent)."""
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    if sys.platform.startswith("linux"):
        with contextlib.suppress(OSError, AttributeError):
            ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGKILL)
        if os.getppid() == 1:  # the parent died before the signal was set
            os._exit(1)


def executor(jobs: int) -> concurrent.futures.ProcessPoolExecutor:
    """A process pool of `jobs` workers that die with this process."""
    from wipmj.loop.engine import announce_compilation

    announce_compilation()  # here, once, not in each worker as it compiles
    return concurrent.futures.ProcessPoolExecutor(max_workers=jobs, initializer=_die_with_parent)


def stop(pool: concurrent.futures.Executor) -> None:
    """Terminate the pool's workers now (no waiting for running tasks) and drop what is queued."""
    pool.shutdown(wait=False, cancel_futures=True)
    for child in multiprocessing.active_children():
        child.kill()  # SIGKILL: a worker's episode may be catching SIGTERM to end cleanly (runner)


@contextlib.contextmanager
def pool(jobs: int):
    """executor(jobs) for the block; interrupted or failed, its workers are terminated at once."""
    running = executor(jobs)
    try:
        yield running
    except BaseException:
        stop(running)
        raise
    running.shutdown(wait=True)


_FORKED: list | None = None  # the tasks forked() hands its workers (inherited through fork, never pickled)


def _run_forked(i: int):
    return _FORKED[i]()


def forked(tasks: list, jobs: int) -> list:
    """The results of the callables, in order, run on up to `jobs` forked workers: closures over this
    process's data (a study's episodes), which each worker inherits instead of receiving it pickled;
    only the results come back. One task, or one job, runs here."""
    global _FORKED
    if jobs <= 1 or len(tasks) <= 1:
        return [task() for task in tasks]
    _FORKED = tasks
    running = concurrent.futures.ProcessPoolExecutor(
        cap(jobs, len(tasks)), mp_context=multiprocessing.get_context("fork"), initializer=_die_with_parent
    )
    try:
        results = list(running.map(_run_forked, range(len(tasks))))
    except BaseException:
        stop(running)
        raise
    finally:
        _FORKED = None
    running.shutdown(wait=True)
    return results


def cap(jobs: int, tasks: int) -> int:
    """No more workers than tasks (at least one)."""
    return max(1, min(jobs, tasks))


class Terminated(KeyboardInterrupt):
    """SIGTERM, handled like Ctrl-C (exit 143 instead of 130)."""


# Set by the CLI's SIGTERM handler while completed() waits: the wait raises Terminated at its next
# poll, a safe point, instead of the handler raising inside the pool's own locking.
_waiting = False
_terminate_requested = False


def request_termination() -> bool:
    """SIGTERM arrived: True if completed() will raise Terminated at its next poll (else the caller raises)."""
    global _terminate_requested
    _terminate_requested = True
    return _waiting


def completed(futures, poll_s: float = 0.2):
    """The futures as they complete, like concurrent.futures.as_completed, but waking every poll_s:
    a signal delivered to another thread is handled within poll_s, not when the next task ends."""
    global _waiting, _terminate_requested
    pending = set(futures)
    while pending:
        _waiting = True
        try:
            done, pending = concurrent.futures.wait(pending, timeout=poll_s, return_when="FIRST_COMPLETED")
        finally:
            _waiting = False
        if _terminate_requested:
            _terminate_requested = False
            raise Terminated()
        yield from done
