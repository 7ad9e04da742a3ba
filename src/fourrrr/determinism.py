"""Bit-identical results on any machine: the fits run their linear algebra on one BLAS thread.

A multi-threaded BLAS splits a matrix product into blocks whose partial sums are added in an
order that depends on the thread count, so the last bits of a least-squares solve change with
the machine's cores, and a trained model's weights with them (measured: the structured MLP's
weights differed between 1 and 2 OpenBLAS threads). The fits here work on matrices of a few
hundred rows, where one thread is as fast anyway.
"""

from __future__ import annotations

import functools
from typing import Callable, TypeVar

from threadpoolctl import threadpool_limits

F = TypeVar("F", bound=Callable)


def single_threaded(fn: F) -> F:
    """Run ``fn`` with every BLAS / OpenMP thread pool limited to one thread."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        with threadpool_limits(limits=1):
            return fn(*args, **kwargs)

    return wrapper  # type: ignore[return-value]
