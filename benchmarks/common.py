"""Helpers shared by the benchmark scripts (imported as ``common``: the scripts run from this folder)."""

from __future__ import annotations

import json
import os
import platform
import sys
from collections.abc import Callable


def machine(**settings: object) -> dict:
    """A benchmark's ``config`` record: its ``settings`` and the machine it ran on."""
    return {**settings, "python": platform.python_version(), "cpus": os.cpu_count(), "platform": sys.platform}


def pinned_cpus(cores: int) -> tuple[list[int] | None, Callable[[], None] | None]:
    """The first ``cores`` CPUs this process may use, and a ``preexec_fn`` pinning a child to them
    (None, None where the OS has no ``sched_setaffinity``)."""
    if not hasattr(os, "sched_getaffinity"):
        return None, None
    cpus = sorted(os.sched_getaffinity(0))[: max(1, cores)]
    return cpus, (lambda: os.sched_setaffinity(0, cpus))


def write_json(path: str | None, result: dict) -> None:
    """Write a benchmark's figures atomically (nothing when ``path`` is None)."""
    if path:
        from fourrrr.io.files import atomic_write_text

        atomic_write_text(path, json.dumps(result, indent=1))
        print(f"wrote {path}")
