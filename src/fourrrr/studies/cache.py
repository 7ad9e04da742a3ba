"""The study's cache: job keys (a hash of what a job depends on, code included), results as
JSON, and the checksummed entries under ``<out>/cache/``."""

from __future__ import annotations

import hashlib
import json
import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from fourrrr.errors import InputError, PathError
from fourrrr.io.distribution import entry_points, own_packages
from fourrrr.io.files import read_input_bytes
from fourrrr.studies.config import STUDY_FORMAT
from fourrrr.studies.schemas import one_line, validate_result

# --- cache keys ---------------------------------------------------------------------------------

#: The modules whose code the study's numbers come from: the job bodies and everything they
#: import, followed to any depth (the report's formatting and the CLI are not reached from them).
JOB_MODULES = ("fourrrr.studies.jobs", "fourrrr.studies.rl_jobs")


def plugin_modules() -> list[str]:
    """The modules the package metadata plugs in (compensator kinds and methods, the envs): links an
    import statement does not show, read from the entry points, not listed here."""
    from fourrrr import ENV_PLUGIN_GROUP
    from fourrrr.compensation.registry import PLUGIN_GROUP

    return sorted({ep.module for g in (PLUGIN_GROUP, ENV_PLUGIN_GROUP) for ep in entry_points(g)})


def env_modules(*env_ids: str) -> list[str]:
    """The modules Gymnasium builds ``env_ids`` from (their registered entry points)."""
    import gymnasium as gym

    import fourrrr  # noqa: F401  registers the envs (fourrrr.register_env)

    points = [gym.spec(i).entry_point for i in env_ids]
    return sorted({p.split(":")[0] for p in points if isinstance(p, str)})


def _module_file(name: str) -> Path | None:
    """The source file of module ``name``, or None when it is not ours or not a module."""
    import importlib.util

    if name.split(".")[0] not in own_packages():
        return None
    try:
        spec = importlib.util.find_spec(name)
    except (ImportError, ValueError):
        return None
    return Path(spec.origin) if spec is not None and spec.origin and spec.origin.endswith(".py") else None


_IMPORTS: dict[bytes, list[str]] = {}  # a source file's imported names, by its bytes: parsed once per process


def _imported_names(source: bytes) -> list[str]:
    """Every module name a source imports by absolute import, submodules imported by name included."""
    import ast

    if source not in _IMPORTS:
        names: list[str] = []
        for node in ast.walk(ast.parse(source)):
            if isinstance(node, ast.Import):
                names += [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                names.append(node.module)
                names += [f"{node.module}.{a.name}" for a in node.names]  # submodules imported by name
        _IMPORTS[source] = names
    return _IMPORTS[source]


def source_closure(*modules: str) -> list[Path]:
    """The source files of ``modules`` and of every module of this distribution they import, at any
    depth, imports inside functions included (read from the code, nothing is imported), sorted. A
    file is parsed once per process for each content it has (a study asks several times)."""
    seen: dict[str, Path] = {}
    todo = list(modules)
    while todo:
        name = todo.pop()
        path = _module_file(name)
        if path is None or name in seen:
            continue
        seen[name] = path
        parts = name.split(".")
        for pkg in (".".join(parts[:i]) for i in range(1, len(parts))):
            todo.append(pkg)  # a package's __init__ runs before its module
        todo += _imported_names(path.read_bytes())
    return sorted(set(seen.values()))


def hash_files(paths: list[Path]) -> str:
    h = hashlib.sha256()
    for p in paths:
        h.update(f"{p.parent.name}/{p.name}".encode())
        h.update(p.read_bytes())
    return h.hexdigest()[:12]


def rl_code_version() -> str:
    """A hash of the sources the RL jobs depend on beyond :func:`code_version`'s."""
    from fourrrr.rl.config import ENV_ID, PLANAR_ENV_ID

    return hash_files(source_closure("fourrrr.rl", *env_modules(ENV_ID, PLANAR_ENV_ID)))


def code_version() -> str:
    """fourrrr's version plus a hash of every source file the study's jobs depend on (the import
    closure of :data:`JOB_MODULES` and of the plug-ins, :func:`plugin_modules`)."""
    import fourrrr

    return f"{fourrrr.__version__}+{hash_files(source_closure(*JOB_MODULES, *plugin_modules()))}"


def job_key(kind: str, params: dict, code: str) -> str:
    blob = json.dumps({"format": STUDY_FORMAT, "kind": kind, "params": params, "code": code}, sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()


# --- JSON helpers -------------------------------------------------------------------------------


def array_from_json(x) -> np.ndarray:
    """JSON list (None = NaN) back to a float array."""
    return np.array([[np.nan if v is None else v for v in row] for row in x], dtype=np.float64)


def jsonable(x: Any) -> Any:
    """numpy and NaN to plain JSON (NaN/inf -> None)."""
    if isinstance(x, dict):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return jsonable(x.tolist())
    if isinstance(x, (np.floating, float)):
        v = float(x)
        return v if math.isfinite(v) else None
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    return x


def atomic_write_json(path: str | os.PathLike, obj: Any) -> None:
    from fourrrr.io.files import atomic_write_bytes

    atomic_write_bytes(path, json.dumps(jsonable(obj), indent=1, allow_nan=False).encode())


#: Cache entry layout. 2: {"format", "key", "job", "sha256", "result"}, the checksum over the result's
#: canonical JSON. Format 1 (no format field, no checksum) entries are recomputed.
CACHE_FORMAT = 2
_ENTRY_FIELDS = ("format", "key", "job", "sha256", "result")


def result_sha256(result: Any) -> str:
    """SHA-256 of the canonical JSON of a (JSON-native) result: sorted keys, no spaces."""
    return hashlib.sha256(
        json.dumps(result, sort_keys=True, separators=(",", ":"), allow_nan=False).encode()
    ).hexdigest()


def cache_entry(job, result: Any) -> dict:
    """What the cache file of ``job`` holds: its key, the result and the result's checksum."""
    return {"format": CACHE_FORMAT, "key": job.key, "job": job.name, "sha256": result_sha256(result), "result": result}


def _refuse_constant(name: str):
    raise InputError(f"{name} is not JSON")  # json.loads would otherwise take NaN / Infinity


MAX_CACHE_ENTRY_BYTES = (
    512 * 2**20
)  # one job's result; a quick study's largest is ~1 MB, a 10-robot one's maps ~20 MB [bytes]


def load_cached(path: Path, job) -> tuple[dict | None, str | None]:
    """(result, None) for a good entry, (None, None) for none, (None, why) for one not to be trusted:
    not JSON, a field missing, another job's, a checksum that does not match (an edited or damaged
    result), or a result unlike what the job produces (:func:`validate_result`)."""
    if not os.path.lexists(path):
        return None, None
    try:  # the bounded, regular-file reader: a FIFO would block, a link to /dev/zero read without end
        data = read_input_bytes(path, "cache entry", MAX_CACHE_ENTRY_BYTES)
    except PathError as exc:
        return None, one_line(str(exc).split(": ", 1)[-1])
    try:
        doc = json.loads(data, parse_constant=_refuse_constant)
    except (ValueError, RecursionError) as exc:  # JSONDecodeError and UnicodeDecodeError are ValueErrors
        return None, one_line(f"not JSON: {exc}")
    if not isinstance(doc, dict):
        return None, "not a JSON object"
    if "format" not in doc and "sha256" not in doc:
        return None, "no checksum: written by an older fourrrr"
    missing = [f for f in _ENTRY_FIELDS if f not in doc]
    if missing:
        return None, f"no {missing[0]!r} field"
    if doc["format"] != CACHE_FORMAT:
        return None, one_line(f"cache format {doc['format']!r}, this fourrrr reads {CACHE_FORMAT}")
    if doc["key"] != job.key or doc["job"] != job.name:
        return None, one_line(f"the entry of another job ({doc['job']!r}, key {str(doc['key'])[:12]!r})")
    try:
        digest = result_sha256(doc["result"])
    except RecursionError:  # nested deeper than json.dumps goes: no result of ours
        return None, "result nested too deep"
    if doc["sha256"] != digest:
        return None, "checksum mismatch: the result was edited or damaged"
    why = validate_result(job, doc["result"])
    if why is not None:
        return None, why
    return doc["result"], None
