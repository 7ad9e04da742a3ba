"""The study on every engine (:mod:`fourrrr.studies.engines`): the local pool, a Dask ``LocalCluster``
and a separately started ``dask scheduler`` with two ``dask worker`` processes give the same
study.json numbers; a worker killed mid-job has its job rerun; every cluster listens on 127.0.0.1
only, with no dashboard; the workers run in an empty folder, so a job reads nothing from their disk;
an unreachable scheduler and a worker running other code are refused in one line.

One quick study (2 drawn robots, one learning-curve budget, a 5 x 5 map, the shipped RL policy found
through the relative path ``models/``) is run once per engine; the clusters live for the module."""

from __future__ import annotations

import json
import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

pytest.importorskip("torch")
distributed = pytest.importorskip("distributed")
psutil = pytest.importorskip("psutil")

from study_numbers import CLOCK_KEYS, without_clock  # noqa: E402

from fourrrr.errors import ClusterError, FourrrrError  # noqa: E402
from fourrrr.studies import engines  # noqa: E402
from fourrrr.studies import runner as study  # noqa: E402

# its module fixtures are built once: the whole file runs on one pytest-xdist worker
pytestmark = pytest.mark.xdist_group("test_study_engines")

LOOPBACK = "127.0.0.1"
START_S = 90  # the most a scheduler or worker may take to start on a busy machine [s]
# the shipped policy's robot, so that the study has its RL job (a policy is one of the preset it was trained on)
CFG = study.StudyConfig.quick_config(
    "paper-no-backlash", robots=2, curve_budgets=(24,), map_grid=5, models_dir="models"
)
N_JOBS = 1 + 2 + 1 + 1 + 1  # the featured robot, 2 drawn ones, the maps, one curve budget, the policy


def _numbers(x):
    """study.json without the wall-clock figures, nor the code version a job reports."""
    return without_clock(x, CLOCK_KEYS | {"code_version"})


@pytest.fixture(scope="module")
def study_dir(tmp_path_factory) -> Path:
    """The driver's working folder: ``models/`` with the shipped policy and its base (a relative path
    that means nothing in a worker's empty folder)."""
    from fourrrr.io.shipped import shipped_model

    d = tmp_path_factory.mktemp("driver")
    src = shipped_model("rl_policy.json").parent
    (d / "models").mkdir()
    for p in [*src.glob("rl_policy*"), *src.glob("residual_mlp.json"), *src.glob("residual_mlp-*.pt")]:
        (d / "models" / p.name).write_bytes(p.read_bytes())  # the policy and its base: not the 3RRR's model
    return d


def _run(study_dir: Path, name: str, log=lambda *a: None, **kw) -> dict:
    with pytest.MonkeyPatch.context() as mp:
        mp.chdir(study_dir)
        return study.run_study(CFG, study_dir / name, progress=False, log=log, **kw)


def _listening(pids: list[int]) -> list[tuple[str, int]]:
    """(ip, port) of every listening TCP socket of these processes and their children."""
    procs = [psutil.Process(p) for p in pids]
    procs += [c for p in procs for c in p.children(recursive=True)]
    return [(c.laddr.ip, c.laddr.port) for p in procs for c in p.net_connections("inet") if c.status == "LISTEN"]


def _addresses(info: dict) -> list[str]:
    """Every address a scheduler reports: its own, and each worker's and its nanny's."""
    out = [info["address"]]
    for addr, w in info["workers"].items():
        out += [addr, w["host"]] + ([w["nanny"]] if w.get("nanny") else [])
    return out


@pytest.fixture(scope="module")
def local(study_dir) -> dict:
    return _run(study_dir, "local", workers=2)


@pytest.fixture(scope="module")
def local_cluster(study_dir) -> tuple[dict, dict]:
    """The study on ``--engine dask`` (a LocalCluster of 2 workers), and what was seen while it ran:
    the scheduler's report and the sockets this process and its children listened on."""
    seen: dict = {}

    def log(line: str) -> None:
        m = re.search(r"LocalCluster at (tcp://\S+)", line)
        if m and not seen:
            with distributed.Client(m.group(1), set_as_default=False, timeout=30) as c:
                seen["info"] = c.scheduler_info(n_workers=-1)
            seen["listening"] = _listening([os.getpid()])

    got = _run(study_dir, "local-cluster", log=log, engine="dask", workers=2)
    return got, seen


def _kill(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.kill()
    proc.wait(timeout=30)


@pytest.fixture(scope="module")
def external(tmp_path_factory):
    """``dask scheduler`` and two ``dask worker`` processes, every one bound to 127.0.0.1 with no
    dashboard, started in an empty folder."""
    cwd = tmp_path_factory.mktemp("empty-cwd")
    files = tmp_path_factory.mktemp("scheduler")
    sched_file = files / "scheduler.json"
    bind = ["--host", LOOPBACK, "--no-dashboard", "--dashboard-address", f"{LOOPBACK}:0"]
    procs: list[subprocess.Popen] = []

    def start(*args: str) -> subprocess.Popen:
        log = open(files / f"{len(procs)}.log", "w")  # noqa: SIM115 - closed with the process
        p = subprocess.Popen([sys.executable, "-m", *args], cwd=cwd, stdout=log, stderr=subprocess.STDOUT)
        procs.append(p)
        return p

    try:
        start("distributed.cli.dask_scheduler", *bind, "--port", "0", "--scheduler-file", str(sched_file))
        deadline = time.monotonic() + START_S
        while not sched_file.exists() and time.monotonic() < deadline:
            time.sleep(0.2)
        address = json.loads(sched_file.read_text())["address"]
        workers = [start("distributed.cli.dask_worker", address, *bind, "--nthreads", "1") for _ in range(2)]
        with distributed.Client(address, set_as_default=False, timeout=START_S) as client:
            client.wait_for_workers(2, timeout=START_S)
            yield {"address": address, "cwd": cwd, "scheduler": procs[0], "workers": workers, "client": client}
    finally:
        for p in reversed(procs):
            _kill(p)


@pytest.fixture(scope="module")
def external_run(study_dir, external) -> dict:
    return _run(study_dir, "external", address=external["address"])


def test_every_engine_gives_the_same_numbers(local, local_cluster, external_run):
    on_cluster, _ = local_cluster
    want = _numbers(local)
    assert want["rl"]["results"], "the study has an RL job"
    for got, engine, workers in ((local, "local", 2), (on_cluster, "dask", 2), (external_run, "dask", 2)):
        assert _numbers(got) == want
        assert (got["timing"]["engine"], got["timing"]["workers"]) == (engine, workers)
        assert got["timing"]["jobs_run"] == N_JOBS and got["timing"]["jobs_cached"] == 0
        (rl,) = got["rl"]["results"].values()
        assert rl["error"] is None and rl["policy"] == "models/rl_policy.json"
    assert external_run["timing"]["address"].startswith(f"tcp://{LOOPBACK}:")


def test_the_external_workers_ran_every_job_from_an_empty_folder(external, external_run):
    """Their working folder is empty (the policy's relative path means nothing there) and stays so."""
    pids = list(external["client"].run(os.getpid).values())
    assert len(pids) == 2
    for pid in pids:
        assert Path(psutil.Process(pid).cwd()) == external["cwd"]
    assert list(external["cwd"].iterdir()) == []
    (rl,) = external_run["rl"]["results"].values()
    assert rl["error"] is None and rl["stats"]["n"] == 8


def test_every_cluster_listens_on_loopback_only(local_cluster, external):
    _, seen = local_cluster
    info = external["client"].scheduler_info(n_workers=-1)
    for reported in (seen["info"], info):
        addrs = _addresses(reported)
        assert len(addrs) >= 5  # the scheduler and two workers, each with its nanny
        assert all(a.startswith(f"tcp://{LOOPBACK}:") or a == LOOPBACK for a in addrs), addrs
    # every listening socket: the LocalCluster's (in this process and its workers) and the external
    # scheduler's and workers' (nannies and their worker processes), their HTTP servers included
    ext = _listening([external["scheduler"].pid] + [p.pid for p in external["workers"]])
    # the scheduler's comm and HTTP server; per worker its nanny's comm, its own comm and HTTP server
    for sockets in (seen["listening"], ext):
        assert len(sockets) >= 2 + 2 * 3, sockets
        assert {ip for ip, _ in sockets} == {LOOPBACK}, sockets


def test_a_worker_killed_mid_job_has_its_job_rerun(study_dir, external, local):
    """SIGKILL the worker process of one of the external workers while a job of the study runs on it:
    the scheduler moves the job to another worker and the study ends with the same numbers."""
    client = external["client"]
    box: dict = {}

    def go():
        try:
            box["study"] = _run(study_dir, "fault", address=external["address"])
        except BaseException as exc:  # noqa: BLE001 - re-raised in the test's thread
            box["error"] = exc

    t = threading.Thread(target=go, daemon=True)
    t.start()
    killed = None
    deadline = time.monotonic() + 120
    while killed is None and t.is_alive() and time.monotonic() < deadline:
        busy = {w: keys for w, keys in client.processing().items() if keys}
        if busy:
            victim = sorted(busy)[0]
            pid = client.run(os.getpid, workers=[victim])[victim]
            os.kill(pid, signal.SIGKILL)
            killed = (victim, pid, busy[victim])
        time.sleep(0.02)
    t.join(timeout=240)
    assert killed is not None, "no job was seen running"
    assert not t.is_alive()
    assert "error" not in box, box.get("error")
    assert not psutil.pid_exists(killed[1]) or psutil.Process(killed[1]).status() == psutil.STATUS_ZOMBIE
    assert _numbers(box["study"]) == _numbers(local)
    assert box["study"]["timing"]["jobs_run"] == N_JOBS


def test_an_unreachable_scheduler_is_one_line_naming_it(tmp_path, monkeypatch, capsys):
    from fourrrr.cli import main

    monkeypatch.setattr(engines, "CONNECT_TIMEOUT_S", 2.0)
    with socket.socket() as s:
        s.bind((LOOPBACK, 0))  # bound, never listening: nothing answers on this port
        address = f"tcp://{LOOPBACK}:{s.getsockname()[1]}"
        t = time.perf_counter()
        rc = main(["report", "--quick", "--out", str(tmp_path / "r"), "--no-progress", "--address", address])
        took = time.perf_counter() - t
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2
    assert len(err) == 1 and address in err[0] and "within 2 s" in err[0], err
    assert took < 30
    assert not (tmp_path / "r").exists()  # a failed start leaves nothing (it left r/ and r/cache/)


def test_an_address_that_speaks_no_dask_or_another_scheme_is_one_line_within_its_deadline(
    tmp_path, monkeypatch, capsys
):
    """Issue 28, class 4: an HTTP server at the address held the report without end; http:// or tls://
    gave a traceback (or the line, then a 20 s wait and a TimeoutError traceback at exit)."""
    import http.server
    import threading

    from fourrrr.cli import main

    monkeypatch.setattr(engines, "CONNECT_TIMEOUT_S", 2.0)
    # threaded: the Dask client's half-open connection holds its handler, not the server's loop
    server = http.server.ThreadingHTTPServer((LOOPBACK, 0), http.server.SimpleHTTPRequestHandler)
    server.daemon_threads = True
    assert server.server_address[0] == LOOPBACK  # a test server binds the loopback only
    threading.Thread(target=server.serve_forever, daemon=True).start()
    port = server.server_address[1]
    try:
        for address, needle, limit_s in (
            (f"tcp://{LOOPBACK}:{port}", "no Dask scheduler answered within 2 s", 2.0 + engines.CONNECT_GRACE_S + 5),
            (f"http://{LOOPBACK}:{port}", "expected a Dask scheduler's TCP address", 5),
            (f"tls://{LOOPBACK}:{port}", "expected a Dask scheduler's TCP address", 5),
            ("tcp://host:99999", "port 1..65535", 5),
        ):
            t = time.perf_counter()
            rc = main(["report", "--quick", "--out", str(tmp_path / "r"), "--no-progress", "--address", address])
            took = time.perf_counter() - t
            err = capsys.readouterr().err.strip().splitlines()
            assert rc == 2 and len(err) == 1 and needle in err[0], (address, err)
            assert took < limit_s, (address, took)
            assert not (tmp_path / "r").exists()
    finally:
        server.shutdown()


def test_a_result_of_other_code_is_refused_and_not_cached(tmp_path, monkeypatch):
    monkeypatch.setattr(engines, "worker_code_version", lambda: "0.0.0+other")
    cfg = study.StudyConfig.quick_config(robots=0, curve_budgets=(24,), map_grid=5, models_dir=str(tmp_path / "x"))
    with pytest.raises(ClusterError) as exc:
        study.run_study(cfg, tmp_path / "out", progress=False, log=lambda *a: None, in_process=True)
    msg = str(exc.value)
    assert isinstance(exc.value, FourrrrError) and "\n" not in msg
    assert "'0.0.0+other'" in msg and repr(study.cache.code_version()) in msg and "study job " in msg
    assert list((tmp_path / "out" / "cache").iterdir()) == []


def test_a_job_runs_on_one_thread_on_a_dask_worker(external):
    """The worker started with the machine's thread counts; inside a job everything is on one thread."""
    from threadpoolctl import threadpool_info

    client = external["client"]
    pools = client.submit(engines.run_job, threadpool_info, (), pure=False).result()["result"]
    assert pools and all(p["num_threads"] == 1 for p in pools), pools
    env = client.submit(engines.run_job, os.environ.get, ("OPENBLAS_NUM_THREADS",), pure=False).result()
    assert env["result"] == "1" and env["code_version"] == study.cache.code_version()
    import torch

    assert client.submit(engines.run_job, torch.get_num_threads, (), pure=False).result()["result"] == 1


def test_a_policy_travels_as_bytes_and_commands_the_same(study_dir, tmp_path):
    """``model_bundle``: every file the policy reads, named under their common folder; unpacked in an
    empty folder it loads and commands exactly as the original."""
    import numpy as np

    from fourrrr.compensation import load_compensator
    from fourrrr.studies.jobs import model_bundle, unpacked

    src = study_dir / "models" / "rl_policy.json"
    bundle = model_bundle(src)
    assert bundle["main"] == "rl_policy.json" and Path(bundle["root"]) == src.parent.resolve()
    names = sorted(p.name for p in src.parent.iterdir())
    assert sorted(bundle["files"]) == names  # the JSON, its weights and zip, the base and its weights
    pts = np.array([[10.0, -20.0, 0.0], [-30.0, 5.0, 0.0]])
    want = load_compensator(src).command(pts)
    with unpacked(bundle) as tmp:
        assert not tmp.is_relative_to(study_dir)
        got = load_compensator(tmp / bundle["main"]).command(pts)
    np.testing.assert_array_equal(got, want)


def test_an_interrupted_distributed_study_resumes_from_the_drivers_cache(study_dir, external, external_run):
    """The cache is the driver's: with two results gone (as if the study had stopped before them), a
    rerun on the cluster computes exactly those two and reads the rest, with the same numbers."""
    cache = study_dir / "external" / "cache"
    gone = [next(cache.glob("robot-0-*.json")), next(cache.glob("curve-24-*.json"))]
    for p in gone:
        p.unlink()
    again = _run(study_dir, "external", address=external["address"])
    assert (again["timing"]["jobs_run"], again["timing"]["jobs_cached"]) == (2, N_JOBS - 2)
    assert all(p.exists() for p in gone)
    assert _numbers(again) == _numbers(external_run)


def test_a_worker_slow_to_exit_is_let_exit_not_killed(tmp_path):
    """distributed's own close kills a worker still alive after 4 s ("Worker process still alive after
    4.0 seconds, killing", two lines at the end of every --engine dask run on a loaded machine). A
    worker whose exit waits 5 s on a thread of its job must be let finish: no such line, and the
    thread's last act is done."""
    import logging

    done = tmp_path / "done"

    def slow_exit(path: str) -> int:
        import threading
        import time
        from pathlib import Path

        def finish() -> None:
            time.sleep(5.0)  # longer than distributed's 0.8 x 5 s
            Path(path).write_text("let exit")

        threading.Thread(target=finish, daemon=False).start()  # the process waits for it to exit
        return 1

    lines: list[str] = []
    handler = logging.Handler()
    handler.emit = lambda record: lines.append(record.getMessage())  # type: ignore[method-assign]
    nanny = logging.getLogger("distributed.nanny")
    nanny.addHandler(handler)
    try:
        with engines.open_engine("dask", workers=1, n_jobs=1) as eng:
            assert eng.executor.submit(slow_exit, str(done)).result(timeout=START_S) == 1
    finally:
        nanny.removeHandler(handler)
    assert not [m for m in lines if "still alive" in m], lines
    assert done.read_text() == "let exit"
