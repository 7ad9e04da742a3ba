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
from typing import Callable, Iterator, TypeVar

from threadpoolctl import threadpool_limits

F = TypeVar("F", bound=Callable)


def single_threaded(fn: F) -> F:
    """Run ``fn`` with every BLAS / OpenMP thread pool limited to one thread."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        with threadpool_limits(limits=1):
            return fn(*args, **kwargs)

    return wrapper  # type: ignore[return-value]


_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


@contextlib.contextmanager
def single_thread_pool(max_workers: int) -> Iterator[cf.ProcessPoolExecutor]:
    """A ProcessPoolExecutor of spawned workers that start with one BLAS / OpenMP thread each.

    A worker per core: threaded BLAS on these small matrices is 100x slower when the cores are
    shared (measured: 18 ms -> 5.6 s). The parent's environment is restored afterwards.
    """
    saved = {v: os.environ.get(v) for v in _THREAD_VARS}
    os.environ.update({v: "1" for v in _THREAD_VARS})
    try:
        with cf.ProcessPoolExecutor(max_workers=max_workers, mp_context=multiprocessing.get_context("spawn")) as ex:
            yield ex
    finally:
        for v, val in saved.items():
            if val is None:
                os.environ.pop(v, None)
            else:
                os.environ[v] = val
