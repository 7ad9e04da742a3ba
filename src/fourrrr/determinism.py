"""Bit-identical results on any machine: the fits run their linear algebra on one BLAS thread.

A multi-threaded BLAS splits a matrix product into blocks whose partial sums are added in an
order that depends on the thread count, so the last bits of a least-squares solve change with
the machine's cores, and a trained model's weights with them (measured: the structured MLP's
weights differed between 1 and 2 OpenBLAS threads). The fits here work on matrices of a few
hundred rows, where one thread is as fast anyway.
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import functools
import multiprocessing
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator
from typing import TypeVar

from threadpoolctl import threadpool_limits

F = TypeVar("F", bound=Callable)


def single_threaded(fn: F) -> F:
    """Run ``fn`` with every BLAS / OpenMP thread pool limited to one thread."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        with threadpool_limits(limits=1):
            return fn(*args, **kwargs)

    return wrapper  # type: ignore[return-value]


# --- workers die with their parent ---------------------------------------------------------------

#: ``PR_SET_PDEATHSIG`` of <linux/prctl.h>: the kernel sends the given signal to this process when
#: the thread that created it exits.
_PR_SET_PDEATHSIG = 1
#: How often the portable watch looks at the parent's pid [s]: an orphan stops within this.
PARENT_POLL_S = 1.0
#: Exit status of a worker that found its parent gone (what a shell shows for SIGKILL, 128 + 9).
ORPHAN_EXIT_STATUS = 128 + signal.SIGKILL


def _pdeathsig_kill() -> bool:
    """Ask Linux to SIGKILL this process when its parent dies; False where that is not available."""
    if not sys.platform.startswith("linux"):
        return False
    import ctypes

    try:
        libc = ctypes.CDLL(None, use_errno=True)
        return libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0) == 0
    except (OSError, AttributeError):  # no prctl symbol (an unusual libc): the watch thread does it
        return False


def watch_parent(parent_pid: int, poll_s: float = PARENT_POLL_S) -> threading.Thread:
    """Portable: a daemon thread that ends this process (``os._exit``, no cleanup: the parent that
    would collect the results is gone) once its parent is no longer ``parent_pid`` (an orphan is
    re-parented to PID 1 or a subreaper)."""

    def watch():
        while os.getppid() == parent_pid:
            time.sleep(poll_s)
        os._exit(ORPHAN_EXIT_STATUS)

    t = threading.Thread(target=watch, name="watch-parent", daemon=True)
    t.start()
    return t


def die_with_parent(parent_pid: int) -> None:
    """Make this process end when ``parent_pid``, its parent, dies (a pool worker's initializer).

    Linux: ``prctl(PR_SET_PDEATHSIG, SIGKILL)``, at once and even mid-job; elsewhere the polling
    :func:`watch_parent`. The parent may have died before this ran (between the spawn and here), and
    then no death signal will come: ``getppid`` is no longer ``parent_pid``, so exit now.
    (PDEATHSIG follows the parent *thread* that started the worker; the pools here are opened and
    closed by one thread, which outlives its workers.)
    """
    armed = _pdeathsig_kill()
    if os.getppid() != parent_pid:
        os._exit(ORPHAN_EXIT_STATUS)
    if not armed:
        watch_parent(parent_pid)


_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


@contextlib.contextmanager
def one_thread() -> Iterator[None]:
    """Everything inside on one thread, whatever the process started with (a Dask worker does not
    get :func:`single_thread_pool`'s environment): the thread variables set to 1 (for a library
    loaded inside), every loaded BLAS / OpenMP pool limited to 1 (threadpoolctl) and torch's
    intra-op pool set to 1 when torch is loaded. All restored afterwards."""
    saved = {v: os.environ.get(v) for v in _THREAD_VARS}
    os.environ.update({v: "1" for v in _THREAD_VARS})
    torch = sys.modules.get("torch")
    torch_threads = torch.get_num_threads() if torch is not None else None
    try:
        if torch is not None:
            torch.set_num_threads(1)
        with threadpool_limits(limits=1):
            yield
    finally:
        if torch is not None and torch_threads is not None:
            torch.set_num_threads(torch_threads)
        for v, val in saved.items():
            if val is None:
                os.environ.pop(v, None)
            else:
                os.environ[v] = val


@contextlib.contextmanager
def single_thread_pool(max_workers: int) -> Iterator[cf.ProcessPoolExecutor]:
    """A ProcessPoolExecutor of spawned workers that start with one BLAS / OpenMP thread each.

    A worker per core: threaded BLAS on these small matrices is 100x slower when the cores are
    shared (measured: 18 ms -> 5.6 s). The parent's environment is restored afterwards.

    Each worker dies with the process that opened the pool (:func:`die_with_parent`): after a
    ``kill -9`` of ``fourrrr report`` its workers do not finish their jobs as orphans.
    """
    saved = {v: os.environ.get(v) for v in _THREAD_VARS}
    os.environ.update({v: "1" for v in _THREAD_VARS})
    try:
        with cf.ProcessPoolExecutor(
            max_workers=max_workers,
            mp_context=multiprocessing.get_context("spawn"),
            initializer=die_with_parent,
            initargs=(os.getpid(),),
        ) as ex:
            yield ex
    finally:
        for v, val in saved.items():
            if val is None:
                os.environ.pop(v, None)
            else:
                os.environ[v] = val
