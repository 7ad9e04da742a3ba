"""Workers of ``single_thread_pool`` do not outlive their parent: after ``kill -9`` of the process
that opened the pool (``fourrrr report``, ``fourrrr.rl.run_study``), its busy workers are gone
within seconds instead of finishing their jobs as orphans of PID 1."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.skipif(os.name != "posix", reason="kill -9 and re-parenting are POSIX")

# a worker's job sleeps this long: far past the deadline, so a worker that is gone was killed
JOB_SLEEP_S = 120
# how long a worker may take to notice (the portable watch polls once a second)
GONE_WITHIN_S = 5.0
STARTUP_TIMEOUT_S = 30.0


def _alive(pid: int) -> bool:
    """Running (a zombie waiting for its new parent to reap it counts as gone)."""
    stat = Path(f"/proc/{pid}/stat")
    if stat.parent.parent.is_dir() and Path("/proc/self").exists():
        try:
            state = stat.read_text().rsplit(")", 1)[1].split()[0]
        except (FileNotFoundError, ProcessLookupError, IndexError):
            return False
        return state not in ("Z", "X")
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _start(script: str, tmp_path: Path, n_pids: int) -> tuple[subprocess.Popen, list[int]]:
    """Run ``script`` (which writes one ``pid-<n>`` file per busy worker into its folder argument)
    and wait until ``n_pids`` are there."""
    path = tmp_path / "parent.py"
    path.write_text(textwrap.dedent(script))
    parent = subprocess.Popen(
        [sys.executable, str(path), str(tmp_path)], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True
    )
    deadline = time.monotonic() + STARTUP_TIMEOUT_S
    while len(pids := sorted(int(p.name[4:]) for p in tmp_path.glob("pid-*"))) < n_pids:
        if parent.poll() is not None:
            pytest.fail(f"the parent exited early: {parent.stderr.read()[-2000:]}")
        if time.monotonic() > deadline:
            parent.kill()
            pytest.fail("the workers did not start")
        time.sleep(0.05)
    return parent, pids


def _kill_parent_and_wait(parent: subprocess.Popen, pids: list[int]) -> tuple[list[int], float]:
    """SIGKILL the parent; (pids still alive after GONE_WITHIN_S, seconds until the last was gone)."""
    try:
        assert all(_alive(p) for p in pids), "a worker is not running before the parent is killed"
        parent.send_signal(signal.SIGKILL)
        parent.wait(timeout=10)
        t0 = time.monotonic()
        while time.monotonic() - t0 < GONE_WITHIN_S and any(_alive(p) for p in pids):
            time.sleep(0.05)
        return [p for p in pids if _alive(p)], time.monotonic() - t0
    finally:
        for p in pids:  # a worker that failed the test: do not leave it sleeping
            if _alive(p):
                os.kill(p, signal.SIGKILL)


POOL_PARENT = f"""
    import os, sys, time
    from pathlib import Path
    from fourrrr.determinism import single_thread_pool

    def busy(folder):
        Path(folder, f"pid-{{os.getpid()}}").write_text("")
        time.sleep({JOB_SLEEP_S})

    if __name__ == "__main__":
        with single_thread_pool(2) as ex:
            futs = [ex.submit(busy, sys.argv[1]) for _ in range(2)]
            time.sleep({JOB_SLEEP_S})
"""


def test_busy_pool_workers_die_with_their_parent(tmp_path):
    parent, pids = _start(POOL_PARENT, tmp_path, 2)
    assert parent.pid not in pids and len(set(pids)) == 2
    left, _ = _kill_parent_and_wait(parent, pids)
    assert not left, f"workers {left} still alive {GONE_WITHIN_S} s after their parent was killed"


WATCH_PARENT = f"""
    import os, subprocess, sys, time

    # a grandchild that has only the portable watch (no prctl): it must notice its parent is gone
    child = subprocess.Popen([sys.executable, "-c", (
        "import os, sys, time; from pathlib import Path; from fourrrr.determinism import watch_parent; "
        f"watch_parent({{os.getpid()}}); Path(sys.argv[1], f'pid-{{{{os.getpid()}}}}').write_text(''); "
        "time.sleep({JOB_SLEEP_S})"), sys.argv[1]])
    time.sleep({JOB_SLEEP_S})
"""


def test_the_portable_parent_watch_ends_an_orphan(tmp_path):
    parent, pids = _start(WATCH_PARENT, tmp_path, 1)
    left, _ = _kill_parent_and_wait(parent, pids)
    assert not left, f"process {left} still alive {GONE_WITHIN_S} s after its parent was killed"


def test_a_worker_whose_parent_is_already_gone_exits_at_once(tmp_path):
    """The parent died between starting the worker and the worker arming its watch (``getppid`` is
    then not the pid it was given): the worker exits instead of waiting for a signal that never comes."""
    code = "from fourrrr.determinism import die_with_parent; import time; die_with_parent(1); time.sleep(60)"
    t0 = time.monotonic()
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=30)
    assert time.monotonic() - t0 < 20
    from fourrrr.determinism import ORPHAN_EXIT_STATUS

    assert r.returncode == ORPHAN_EXIT_STATUS and "Traceback" not in r.stderr, (r.returncode, r.stderr)
