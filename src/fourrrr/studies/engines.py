"""Where the study's jobs run: a small registry of engines, each a ``concurrent.futures``-like
executor and a way to close it.

- ``local`` (the default): a process pool of this machine's cores
  (:func:`fourrrr.determinism.single_thread_pool`); of one worker (``--workers 1``,
  ``$FOURRRR_WORKERS=1``, or a study of one job to run), the jobs run in this process instead.
- ``dask``: a ``dask.distributed`` cluster. With an address (``tcp://HOST:PORT``) it connects to a
  running scheduler (a ``dask scheduler``, a dask-jobqueue ``SLURMCluster``, ...); without one it
  starts a ``LocalCluster`` on this machine, bound to 127.0.0.1, with no dashboard. Each job is
  submitted with ``retries=`` :data:`RETRIES`; a worker that dies mid-job has its job rerun by the
  scheduler on another worker. Needs the ``[dask]`` extra, imported only when asked for.
- ``in-process``: one job after the other in this process (what a test that patches a registry needs).

Every engine runs :func:`run_job`, which runs the job on one thread (:func:`fourrrr.determinism.one_thread`)
and returns its result with the code version of the process that ran it; the driver refuses a result
of other code (:func:`check_code`). Jobs and their arguments are plain data and module-level
functions: they pickle, and nothing is read from the worker's disk but the installed code.
"""

from __future__ import annotations

import asyncio
import concurrent.futures as cf
import contextlib
import functools
import os
import re
import socket
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

from fourrrr.console import default_workers
from fourrrr.determinism import one_thread, single_thread_pool
from fourrrr.errors import ClusterError, InputError, JobError, MissingDependencyError
from fourrrr.studies.cache import code_version
from fourrrr.studies.schemas import one_line

#: The engines ``fourrrr report --engine`` offers (the first is the default).
CLI_ENGINES = ("local", "dask")
#: How long a connection to a Dask scheduler may take before the study gives up [s].
CONNECT_TIMEOUT_S = 10.0
CONNECT_GRACE_S = 5.0  # past CONNECT_TIMEOUT_S, the most a connection attempt may take, whatever answers [s]
_ADDRESS = re.compile(r"tcp://([^\s/:]+|\[[0-9A-Fa-f:.]+\]):([0-9]{1,5})")  # tcp://HOST:PORT, IPv6 in brackets
#: Reruns of a Dask job that raised (a worker that died is handled by the scheduler, which moves
#: the job to another worker up to ``distributed.scheduler.allowed-failures`` times).
RETRIES = 2
#: Workers of the ``LocalCluster`` that ``--engine dask`` without ``--address`` starts.
LOCAL_CLUSTER_WORKERS = 2
#: The only interface a cluster started here listens on.
LOOPBACK = "127.0.0.1"
#: How long each worker of a LocalCluster started here may take to exit when the study ends [s].
#: distributed's own close gives it 0.8 x 5 s, then kills it with the warning "Worker process still
#: alive after 4.0 seconds, killing", which a loaded machine's teardown of a torch worker can reach.
WORKER_CLOSE_TIMEOUT_S = 30.0


@dataclass
class Engine:
    """An open engine: submit jobs with ``executor.submit(run_job, fn, args)`` and wait on the
    futures with ``concurrent.futures.as_completed`` (an :class:`InProcess` executor runs each job as
    it is submitted: submit them one at a time, as ``runner._finished`` does)."""

    name: str
    executor: cf.Executor
    workers: int  # worker processes (a Dask cluster's at the time it was opened)
    where: str  # for the log line: "2 local worker processes", "dask scheduler tcp://..."
    address: str | None = None  # the Dask scheduler's


# --- what runs in the worker ----------------------------------------------------------------------


@functools.cache
def worker_code_version() -> str:
    """:func:`fourrrr.studies.cache.code_version` of this process, computed once (the code it
    imported, not what is on disk later)."""
    return code_version()


def run_job(fn: Callable[..., dict], args: tuple) -> dict:
    """Run one job in a worker on one BLAS / OpenMP / torch thread: ``{"code_version", "worker",
    "result"}``. An exception becomes a :class:`JobError` carrying its traceback as text (some
    exceptions do not pickle)."""
    code = worker_code_version()  # before the job: the code as this process imported it
    try:
        with one_thread():
            result = fn(*args)
    except Exception:  # noqa: BLE001
        import traceback

        raise JobError(traceback.format_exc()) from None
    return {
        "code_version": code,
        "worker": f"{socket.gethostname()} pid {os.getpid()}",
        "result": result,
    }


def check_code(job_name: str, envelope: dict, driver_code: str) -> dict:
    """The result of ``envelope`` when the worker ran the driver's code; else one line naming the job,
    the worker and both versions."""
    got = envelope.get("code_version")
    if got != driver_code:
        raise ClusterError(
            f"study job {job_name} ran on {envelope.get('worker', 'a worker')} with fourrrr code {got!r}, "
            f"this driver runs {driver_code!r}: install the same fourrrr on every worker and restart them"
        )
    return envelope["result"]


# --- the engines ----------------------------------------------------------------------------------


class InProcess(cf.Executor):
    """Runs each job at once in this process: what a registry patched here (a test's) needs, since
    the pool's spawned workers import the registry afresh."""

    def submit(self, fn, /, *args, **kwargs) -> cf.Future:
        f: cf.Future = cf.Future()
        try:
            f.set_result(fn(*args, **kwargs))
        except BaseException as exc:  # noqa: BLE001 - re-raised by f.result(), as a pool would
            f.set_exception(exc)
        return f


@contextlib.contextmanager
def _in_process(workers: int | None, address: str | None, n_jobs: int) -> Iterator[Engine]:
    yield Engine("in-process", InProcess(), 1, "this process")


@contextlib.contextmanager
def _local(workers: int | None, address: str | None, n_jobs: int) -> Iterator[Engine]:
    n = max(1, min(workers or default_workers(), max(1, n_jobs)))
    if n == 1:  # a pool of one process runs nothing beside this one: its jobs run here, without the
        # ~5 s of imports a spawned worker pays (as the RL study's seeds do), on one thread (run_job)
        yield Engine("local", InProcess(), 1, "this process (one worker)")
        return
    with single_thread_pool(n) as ex:
        yield Engine("local", ex, n, f"{n} local worker process(es)")


def _distributed():
    try:
        import distributed
    except ImportError:
        raise MissingDependencyError("--engine dask needs dask.distributed: pip install 'fourrrr[dask]'") from None
    return distributed


def check_address(address: str) -> str:
    """``address`` if it is a Dask scheduler's TCP address ``tcp://HOST:PORT`` (port 1..65535), else one
    line: another scheme (``http://``, ``tls://``, ``inproc://``, ...) is refused before any connection."""
    m = _ADDRESS.fullmatch(address)
    if m is None or not 1 <= int(m.group(2)) <= 65535:
        raise InputError(
            f"--address {address!r}: expected a Dask scheduler's TCP address tcp://HOST:PORT (port 1..65535)"
        )
    return address


def _connect(distributed, address: str):
    """A client of the scheduler at ``address``, or one line naming it, within ``CONNECT_TIMEOUT_S`` +
    ``CONNECT_GRACE_S`` whatever answers there: the client is made in a daemon thread, since a server that accepts the TCP
    connection but speaks no Dask (an HTTP server) left ``Client()`` waiting without end."""
    import threading

    import dask

    check_address(address)
    made: dict = {}

    def connect() -> None:
        try:
            with dask.config.set({"distributed.comm.timeouts.connect": f"{CONNECT_TIMEOUT_S}s"}):
                made["client"] = distributed.Client(address, timeout=CONNECT_TIMEOUT_S, set_as_default=False)
        except BaseException as exc:  # noqa: BLE001 - handed to the caller's thread
            made["error"] = exc

    t = threading.Thread(target=connect, name="fourrrr-dask-connect", daemon=True)
    t.start()
    t.join(CONNECT_TIMEOUT_S + CONNECT_GRACE_S)
    exc = made.get("error")
    if "client" in made:
        return made["client"]
    why = "no answer" if exc is None else one_line(f"{type(exc).__name__}: {exc}", 120)
    raise ClusterError(
        f"--address {address}: no Dask scheduler answered within {CONNECT_TIMEOUT_S:g} s ({why})"
    ) from None


def _close_workers(cluster: Any) -> None:
    """Close the cluster's workers, giving each :data:`WORKER_CLOSE_TIMEOUT_S` to exit on its own."""

    async def close_all() -> None:
        await asyncio.gather(*(w.close(timeout=WORKER_CLOSE_TIMEOUT_S) for w in list(cluster.workers.values())))

    cluster.sync(close_all)


@contextlib.contextmanager
def _dask(workers: int | None, address: str | None, n_jobs: int) -> Iterator[Engine]:
    distributed = _distributed()
    with contextlib.ExitStack() as stack:
        if address is None:
            cluster = stack.enter_context(
                distributed.LocalCluster(
                    n_workers=workers or LOCAL_CLUSTER_WORKERS,
                    threads_per_worker=1,
                    processes=True,
                    host=LOOPBACK,
                    dashboard_address=None,  # no dashboard; the workers' HTTP servers on the host above
                    worker_dashboard_address=None,
                    # the scheduler's HTTP server (health, metrics) on loopback, any free port
                    scheduler_kwargs={"dashboard": False, "dashboard_address": f"{LOOPBACK}:0"},
                )
            )
            stack.callback(_close_workers, cluster)  # after the client below has closed, before the cluster
            client = stack.enter_context(distributed.Client(cluster, set_as_default=False))
            where = f"a dask LocalCluster at {cluster.scheduler_address}"
        else:
            client = stack.enter_context(_connect(distributed, address))
            where = f"dask scheduler {address}"
        n = len(client.scheduler_info(n_workers=-1)["workers"])
        ex = client.get_executor(pure=False, retries=RETRIES)
        stack.callback(ex.shutdown, wait=False)
        yield Engine("dask", ex, n, f"{n} worker(s) of {where}", client.scheduler.address)


#: Engine name -> a context manager ``(workers, address, n_jobs) -> Engine``.
ENGINES: dict[str, Callable[[int | None, str | None, int], contextlib.AbstractContextManager[Engine]]] = {
    "local": _local,
    "dask": _dask,
    "in-process": _in_process,
}


def engine_name(name: str | None, address: str | None) -> str:
    """``name``, or the default (``dask`` with an address, else ``local``); one line for an unknown
    name or an address given to another engine than Dask."""
    if name is None:
        name = "dask" if address is not None else CLI_ENGINES[0]
    if name not in ENGINES:
        raise InputError(f"--engine {name!r}: not one of {', '.join(CLI_ENGINES)}")
    if address is not None and name != "dask":
        raise InputError(f"--address {address} needs --engine dask, not --engine {name}")
    return name


def open_engine(
    name: str | None, *, workers: int | None = None, address: str | None = None, n_jobs: int = 1
) -> contextlib.AbstractContextManager[Engine]:
    """The engine ``name`` (None: ``dask`` with an address, else ``local``) for ``n_jobs`` jobs;
    ``workers``: the pool's processes, or the ``LocalCluster``'s."""
    name = engine_name(name, address)
    return ENGINES[name](workers, address, n_jobs)


def info(engine: Engine) -> dict[str, Any]:
    """What study.json's ``timing`` records of the engine."""
    return {"engine": engine.name, "workers": engine.workers, "address": engine.address}
