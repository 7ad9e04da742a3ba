"""The multi-robot study behind ``fourrrr report``: every method on many robots, cached, in parallel.

What it computes (all through the library code that ``training/train_residual.py`` runs, so the
numbers are the same for the same robot and seed):

- **featured robot**: the preset's embedded robot (``robot_seed=None``, noise seed
  ``featured_seed``): :func:`fourrrr.studies.story.run_story` (Table V on P1..P8 for every method),
  the ISO 9283 repeatability test (Table III), the identification of the paper's method and ours
  with standard deviations and identifiability (Table IV), and the true error maps of every method
  on a dense grid over the 160 mm square (Figs. 13–15). The maps need the compensators, which
  ``run_story`` does not return, so that job repeats the same campaign and
  :func:`fourrrr.studies.story.fit_all` (deterministic), checks that its held-out errors equal
  ``run_story``'s, and records the largest difference.
- **drawn robots** ``#0 .. #N-1`` (``robot_seed=k``, noise seed ``k``): ``run_story`` and ISO 9283 each.
  ``python training/train_residual.py --robot-seed k --seed k`` prints the same Table V.
- **learning curve**: :func:`fourrrr.studies.story.learning_curve`, one job per budget.
- **RL**: every ``models/*.json`` of kind ``"rl-policy"`` is evaluated (P1..P8 and the maps) on the
  robot it was trained for (its ``source`` metadata; none given: the embedded robot).
- **GESI** (Figs. 5–6) of the nominal geometry, the paper's Je.

Cache: one JSON per job under ``<out>/cache/`` (``robot-3-<key>.json``, ...), written atomically,
keyed by a hash of what that job depends on (preset, backend, plan, training budgets, code version =
a hash of the library's sources). Each entry records its key, the result and a SHA-256 of the
result; a rerun loads every finished job whose entry checks out (checksum, and the result has the
schema its job produces: :func:`validate_result`), says on one stderr line which entry it does not
trust and why, and computes only the rest, in a ``ProcessPoolExecutor`` over the CPU cores, with a
tqdm bar. A job that failed is not cached. The whole study, with the summary
statistics (mean ± std over robots, paired comparison against the paper's method), is saved as
``<out>/study.json``; the report writer reads only that file.
"""

from __future__ import annotations

import concurrent.futures as cf
import functools
import hashlib
import json
import math
import os
import sys
import time
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from fourrrr.determinism import single_thread_pool
from fourrrr.compensation.residual_mlp import DEFAULTS as HP
from fourrrr.errors import InputError, JobError

STUDY_FORMAT = 1
#: Methods of ``pipeline.run_story``, in table order ("before" = nominal inverse kinematics).
STORY_METHODS = ("before", "paper", "geometric", "geometric+idw", "mlp-structured", "mlp-pose")
RL_METHOD = "rl"
METHOD_LABELS = {
    "before": "nominal (before)",
    "paper": "paper: linear + IDW",
    "geometric": "ours: geometric",
    "geometric+idw": "ours: geometric + IDW",
    "mlp-structured": "ours: MLP structured",
    "mlp-pose": "ours: MLP pose-space",
    RL_METHOD: "ours: RL policy",
}
REFERENCE = "paper"  # the paired comparison is against this method

#: The paper's Table IV as printed (rows in its order; its units), chains 1..4.
PAPER_TABLE_IV = {
    "dalpha": ("mrad", (0.0029, -0.0014, -0.0055, -0.0012)),
    "dL1": ("µm", (0.1426, 0.3109, -0.4371, -0.2113)),
    "dL2": ("µm", (-0.0037, 0.0008, 0.0106, 0.0023)),
    "dL3": ("µm", (0.2472, -0.1441, -0.2861, -0.0728)),
    "dbeta": ("mrad", (0.1748, 0.0807, 0.2024, -0.0515)),
    "dXO": ("µm", (0.1748, 0.0087, 0.2022, 0.0515)),
    "dYO": ("µm", (0.1219, -0.0707, -0.1332, -0.0199)),
}


@dataclass(frozen=True)
class StudyConfig:
    """Everything the study's numbers depend on (besides the code)."""

    preset: str = "paper"
    robots: int = 3
    backend: str = "pymunk"
    plan: str = "paper48"
    featured_seed: int = 0
    epochs: int = HP.epochs
    ensemble: int = HP.ensemble
    hidden: int = HP.hidden
    harmonics: int = HP.harmonics
    lr: float = HP.lr
    weight_decay: float = HP.weight_decay
    map_grid: int = 33
    map_half_width_mm: float = 80.0
    curve_budgets: tuple[int, ...] = (24, 48, 100, 200)
    curve_seeds: int = 3
    iso_cycles: int = 30
    gesi_grid: int = 41
    models_dir: str = "models"
    quick: bool = False

    @classmethod
    def quick_config(cls, preset: str = "paper", robots: int = 1, **kw) -> "StudyConfig":
        """Tiny budgets for tests: few epochs, coarse grids (the same ones as ``test_train_residual``)."""
        base = dict(preset=preset, robots=robots, epochs=60, ensemble=2, hidden=4, harmonics=6, map_grid=9,
                    curve_budgets=(24, 48), curve_seeds=1, iso_cycles=5, gesi_grid=11, quick=True)
        base.update(kw)
        return cls(**base)

    def training(self) -> dict:
        return {k: getattr(self, k) for k in ("epochs", "ensemble", "hidden", "harmonics", "lr", "weight_decay")}

    def to_dict(self) -> dict:
        d = asdict(self)
        d["curve_budgets"] = list(self.curve_budgets)
        return d


# --- cache keys ---------------------------------------------------------------------------------

#: The modules whose code the study's numbers come from: the job bodies here and everything they
#: import, followed to any depth (the report's formatting and the CLI are not reached from them).
JOB_MODULES = ("fourrrr.studies.runner",)
RL_JOB_MODULES = ("fourrrr.rl", "fourrrr_env.env")


def _module_file(name: str) -> Path | None:
    """The source file of module ``name``, or None when it is not ours or not a module."""
    import importlib.util

    if not (name == "fourrrr" or name.startswith(("fourrrr.", "fourrrr_env"))):
        return None
    try:
        spec = importlib.util.find_spec(name)
    except (ImportError, ValueError):
        return None
    return Path(spec.origin) if spec is not None and spec.origin and spec.origin.endswith(".py") else None


def source_closure(*modules: str) -> list[Path]:
    """The source files of ``modules`` and of every fourrrr / fourrrr_env module they import, at any
    depth, imports inside functions included (read from the code, nothing is imported), sorted."""
    import ast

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
        for node in ast.walk(ast.parse(path.read_bytes())):
            if isinstance(node, ast.Import):
                todo += [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                todo.append(node.module)
                todo += [f"{node.module}.{a.name}" for a in node.names]  # submodules imported by name
    return sorted(set(seen.values()))


def _hash_files(paths: list[Path]) -> str:
    h = hashlib.sha256()
    for p in paths:
        h.update(f"{p.parent.name}/{p.name}".encode())
        h.update(p.read_bytes())
    return h.hexdigest()[:12]


def rl_code_version() -> str:
    """A hash of the sources the RL jobs depend on beyond :func:`code_version`'s."""
    return _hash_files(source_closure(*RL_JOB_MODULES))


def code_version() -> str:
    """fourrrr's version plus a hash of every source file the study's jobs depend on (the import
    closure of :data:`JOB_MODULES`)."""
    import fourrrr

    return f"{fourrrr.__version__}+{_hash_files(source_closure(*JOB_MODULES))}"


def _key(kind: str, params: dict, code: str) -> str:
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


# --- jobs (run in worker processes; module-level so they pickle) --------------------------------

def _robot(cfg: dict, robot_seed, seed: int):
    from fourrrr.robots.presets import make_robot

    return make_robot(cfg["preset"], backend=cfg["backend"], seed=seed, robot_seed=robot_seed)


def _story(cfg: dict, robot_seed, seed: int) -> dict:
    """``pipeline.run_story`` for one robot, exactly as ``train_residual.py`` calls it (no model saved)."""
    from fourrrr.studies import story as pipeline

    r = pipeline.run_story(preset=cfg["preset"], robot_seed=robot_seed, seed=seed, backend=cfg["backend"],
                           plan=cfg["plan"], out="", progress=False, quiet=True, **cfg["training"])
    stats = {k: metrics_dict(e) for k, e in r.errors.items()}
    return {"errors": r.errors, "measured_errors": r.measured_errors, "stats": stats,
            "uncertainty": r.uncertainty, "timings": r.timings, "table": r.table}


def metrics_dict(errors) -> dict:
    from fourrrr.evaluation.metrics import error_stats

    return error_stats(np.asarray(errors)).to_dict()


def _iso(cfg: dict, robot_seed, seed: int) -> dict:
    """ISO 9283 as ``fourrrr repeatability --robot-seed K --seed S`` runs it (Keyence sensor)."""
    from fourrrr.evaluation.repeatability import iso9283, keyence_sensor

    res = iso9283(_robot(cfg, robot_seed, seed), keyence_sensor(seed=[seed, 1]), cycles=cfg["iso_cycles"],
                  progress=False)
    return {"names": list(res.names), "l_bar_mm": res.l_bar_mm, "three_s_mm": res.three_s_mm,
            "rp_phi_deg": res.rp_phi_deg, "cycles": res.cycles}


def job_robot(cfg: dict, robot_seed, seed: int) -> dict:
    """One robot: the story (every method on P1..P8) and its repeatability."""
    t = time.perf_counter()
    out = {"robot_seed": robot_seed, "seed": seed, "story": _story(cfg, robot_seed, seed),
           "iso9283": _iso(cfg, robot_seed, seed)}
    out["wall_s"] = time.perf_counter() - t
    return out


def _identification(ident) -> dict:
    idf = ident.identifiability
    null = np.asarray(idf.null_space)
    # a parameter is identifiable on its own when its axis has no component in the null space
    null_comp = np.linalg.norm(null, axis=0) if null.size else np.zeros(len(ident.errors))
    return {"method": ident.method, "errors": ident.errors, "std": idf.std, "rank": idf.rank,
            "condition_number": idf.condition_number, "singular_values": idf.singular_values,
            "null_combinations": idf.null_combinations(), "null_component": null_comp,
            "identifiable": null_comp < 1e-6, "iterations": ident.iterations, "residual_rms": ident.residual_rms}


class _Fixed:
    """A compensator stand-in that replays precomputed commands (see :func:`evaluate_map`)."""

    kind = "fixed"

    def __init__(self, commands):
        self.commands = commands

    def command(self, points):
        return self.commands


def evaluate_map(robot, comp, points, seed: int) -> np.ndarray:
    """True errors of ``comp`` at ``points`` (``pipeline.evaluate``); rows where the compensator's
    command is out of reach (a learned model extrapolating outside the square it was trained on) are NaN."""
    from fourrrr.studies import story as pipeline
    from fourrrr.model.kinematics import WorkspaceError

    pts = np.asarray(points, dtype=np.float64)
    if comp is None:
        return pipeline.evaluate(robot, None, pts, seed=seed, nominal_commands=True)["true"]
    try:
        cmds = np.asarray(comp.command(pts))
        ok = np.ones(len(pts), dtype=bool)
    except WorkspaceError:
        cmds = np.full((len(pts), 4), np.nan)
        ok = np.zeros(len(pts), dtype=bool)
        for i, p in enumerate(pts):
            try:
                cmds[i] = comp.command(p[None])[0]
                ok[i] = True
            except WorkspaceError:
                pass
    out = np.full((len(pts), 3), np.nan)
    if ok.any():
        try:
            out[ok] = pipeline.evaluate(robot, _Fixed(cmds[ok]), pts[ok], seed=seed)["true"]
        except WorkspaceError:
            pass
    return out


def finite_stats(errors) -> dict:
    """error_stats over the finite rows, plus ``n_failed`` (rows that could not be commanded)."""
    e = np.asarray(errors, dtype=np.float64)
    ok = np.all(np.isfinite(e), axis=1)
    d = metrics_dict(e[ok]) if ok.any() else {}
    d["n_failed"] = int((~ok).sum())
    return d


def job_maps(cfg: dict, robot_seed, seed: int) -> dict:
    """Identification tables and dense true-error maps of every method on one robot.

    Repeats ``run_story``'s campaign and fits (same seeds, deterministic) to get the compensators;
    the held-out errors of this refit are returned for the check against ``run_story``.
    """
    from fourrrr.studies import story as pipeline
    from fourrrr.calibration.identification import identify
    from fourrrr.compensation.residual_mlp import TrainConfig
    from fourrrr.measure import LaserTracker, plan as named_plan, run_campaign
    from fourrrr.calibration.sensitivity import workspace_grid

    t = time.perf_counter()
    robot = _robot(cfg, robot_seed, seed)
    m = run_campaign(robot, LaserTracker(seed=[seed, 1]), named_plan(cfg["plan"]), progress=False)
    base = dict(cfg["training"], seed=seed, progress=False)
    comps = pipeline.fit_all(m, TrainConfig(variant="structured", **base), TrainConfig(variant="pose", **base))
    held = {"before": pipeline.evaluate(robot, None, seed=seed, nominal_commands=True)["true"]}
    for k, comp in comps.items():
        held[k] = pipeline.evaluate(robot, comp, seed=seed)["true"]
    grid = workspace_grid(cfg["map_grid"], cfg["map_half_width_mm"])
    maps = {"before": evaluate_map(robot, None, grid, seed)}
    for k, comp in comps.items():
        maps[k] = evaluate_map(robot, comp, grid, seed)
    idents = {k: _identification(identify(m.targets, m.alpha_cmd, m.measured_poses, k)) for k in ("paper", "ours")}
    from fourrrr.robots.presets import robot_spec

    return {"robot_seed": robot_seed, "seed": seed, "held_out_refit": held, "grid": grid, "maps": maps,
            "calibration_targets": m.targets, "identification": idents,
            "true_errors": robot_spec(cfg["preset"], robot_seed).geometry.errors,
            "wall_s": time.perf_counter() - t}


def job_curve(cfg: dict, budget: int) -> dict:
    """One budget of ``pipeline.learning_curve`` (robots 0..curve_seeds-1)."""
    from fourrrr.studies import story as pipeline

    t = time.perf_counter()
    r = pipeline.learning_curve((budget,), cfg["curve_seeds"], None, preset=cfg["preset"], backend=cfg["backend"],
                                progress=False, quiet=True, **cfg["training"])
    return {"budget": budget, "rms_um": {k: v[:, 0] for k, v in r["rms_um"].items()},
            "wall_s": time.perf_counter() - t}


class _FromHome:
    """An RL policy commanding each target as approached from home (how ``pipeline.evaluate`` moves)."""

    def __init__(self, policy):
        self.policy = policy
        self.kind = policy.kind

    def command(self, targets):
        t = np.asarray(targets, dtype=np.float64).reshape(-1, 3)
        return self.policy.command_from(t, np.zeros_like(t))


def job_rl(cfg: dict, policy_path: str, robot_seed, seed: int) -> dict:
    """An RL policy (``compensation.load``) on P1..P8 and on the map grid of its robot."""
    from fourrrr.studies import story as pipeline
    from fourrrr.compensation import load
    from fourrrr.calibration.sensitivity import workspace_grid

    t = time.perf_counter()
    try:
        policy = load(policy_path)
        # pipeline.evaluate returns home before every pose, so that is the approach the policy is told
        comp = _FromHome(policy) if hasattr(policy, "command_from") else policy
        robot = _robot(cfg, robot_seed, seed)
        held = pipeline.evaluate(robot, comp, seed=seed)["true"]
        grid = workspace_grid(cfg["map_grid"], cfg["map_half_width_mm"])
        try:
            mp = evaluate_map(robot, comp, grid, seed)
        except Exception as exc:  # noqa: BLE001 - a policy may not cover the whole 160 mm square
            mp = None
            map_error = f"{type(exc).__name__}: {exc}"
        else:
            map_error = None
        return {"policy": policy_path, "robot_seed": robot_seed, "seed": seed, "errors": held,
                "stats": metrics_dict(held), "map": mp, "map_error": map_error, "error": None,
                "wall_s": time.perf_counter() - t}
    except Exception as exc:  # noqa: BLE001 - a broken policy file is reported, not fatal
        return {"policy": policy_path, "robot_seed": robot_seed, "seed": seed, "errors": None, "stats": None,
                "map": None, "map_error": None, "error": f"{type(exc).__name__}: {exc}",
                "wall_s": time.perf_counter() - t}


# --- what each job returns: the schema a cache entry's result must have ------------------------
#
# One schema per job function, in JSON Schema (as the model files use): the keys, value types and
# row lengths of its result after ``jsonable`` (NaN written as null). Every fresh result is checked
# against it before it is cached (a job that changes what it returns without its schema stops the
# study at once, in the tests too), and every cached result before it is used, so a cached result
# that passes looks to ``assemble`` exactly like a fresh one. The repeated parts are derived, not
# copied: the statistics' keys from ``metrics.ErrorStats``, the methods from ``STORY_METHODS``, the
# held-out rows from ``measurement.TEST_POINTS``.

POSE_DOF = 3  # a pose error row: (dx mm, dy mm, dphi rad)
_NUM = {"type": "number"}  # finite by construction (wall times, grid and target poses, true errors)
_NUM_OR_NAN = {"type": ["number", "null"]}  # a computed figure; jsonable writes NaN / inf as null
_INT = {"type": "integer"}
_STR = {"type": "string"}
_BOOL = {"type": "boolean"}


def _list(items: dict, n: int | None = None) -> dict:
    return {"type": "array", "items": items, **({} if n is None else {"minItems": n, "maxItems": n})}


def _fields(props: dict) -> dict:
    """An object with exactly these keys."""
    return {"type": "object", "properties": props, "required": list(props), "additionalProperties": False}


def _free(values: dict) -> dict:
    """An object with any keys (timings, per-method curves), each value of ``values``' schema."""
    return {"type": "object", "additionalProperties": values}


def _opt(schema: dict) -> dict:
    return {"anyOf": [{"type": "null"}, schema]}


@functools.cache
def _result_validators() -> dict:
    """Job function -> a jsonschema validator of its result."""
    import jsonschema

    from fourrrr.measure import TEST_POINTS
    from fourrrr.evaluation.metrics import ErrorStats

    stats = _fields({f.name: _INT if f.type in (int, "int") else _NUM_OR_NAN for f in fields(ErrorStats)})
    rows = _list(_list(_NUM_OR_NAN, POSE_DOF))  # errors over a grid (NaN rows: not reachable)
    held = _list(_list(_NUM_OR_NAN, POSE_DOF), len(TEST_POINTS))  # errors at P1..P8
    poses = _list(_list(_NUM, POSE_DOF))

    def per_method(schema: dict) -> dict:
        return _fields({m: schema for m in STORY_METHODS})

    story = _fields({"errors": per_method(held), "measured_errors": per_method(held), "stats": per_method(stats),
                     "uncertainty": _free(held), "timings": _free(_NUM), "table": _STR})
    iso = _fields({"names": _list(_STR), "l_bar_mm": _list(_NUM_OR_NAN), "three_s_mm": _list(_NUM_OR_NAN),
                   "rp_phi_deg": _list(_NUM_OR_NAN), "cycles": _INT})
    ident = _fields({"method": _STR, "errors": _list(_NUM_OR_NAN), "std": _list(_NUM_OR_NAN), "rank": _INT,
                     "condition_number": _NUM_OR_NAN, "singular_values": _list(_NUM_OR_NAN),
                     "null_combinations": _list(_STR), "null_component": _list(_NUM_OR_NAN),
                     "identifiable": _list(_BOOL), "iterations": _INT, "residual_rms": _list(_NUM_OR_NAN, POSE_DOF)})
    schemas = {
        job_robot: _fields({"robot_seed": _opt(_INT), "seed": _INT, "story": story, "iso9283": iso, "wall_s": _NUM}),
        job_maps: _fields({"robot_seed": _opt(_INT), "seed": _INT, "held_out_refit": per_method(held), "grid": poses,
                           "maps": per_method(rows), "calibration_targets": poses,
                           "identification": _fields({"paper": ident, "ours": ident}),
                           "true_errors": _list(_NUM), "wall_s": _NUM}),
        job_curve: _fields({"budget": _INT, "rms_um": _free(_list(_NUM_OR_NAN)), "wall_s": _NUM}),
        job_rl: _fields({"policy": _STR, "robot_seed": _opt(_INT), "seed": _INT, "errors": _opt(held),
                         "stats": _opt(stats), "map": _opt(rows), "map_error": _opt(_STR), "error": _opt(_STR),
                         "wall_s": _NUM}),
    }
    return {fn: jsonschema.Draft202012Validator(s) for fn, s in schemas.items()}


def _agreement(fn, args: tuple, r: dict) -> str | None:
    """What a schema cannot say: the result is of this job (its robot, seed, budget, policy) and its
    lists that are read side by side have the same length."""
    c = args[0]
    if fn in (job_robot, job_maps):
        ident = {"robot_seed": args[1], "seed": args[2]}
    elif fn is job_curve:
        ident = {"budget": args[1]}
    else:
        ident = {"policy": args[1], "robot_seed": args[2], "seed": args[3]}
    for k, want in ident.items():
        if r[k] != want:
            return f"field {k} is {r[k]!r}, this job's is {want!r}"
    lengths = []  # (field, its length, the length it must have)
    n_map = c["map_grid"] ** 2  # workspace_grid: n_grid x n_grid poses
    if fn is job_robot:
        iso = r["iso9283"]
        lengths += [(f"iso9283.{k}", len(iso[k]), len(iso["names"])) for k in ("l_bar_mm", "three_s_mm", "rp_phi_deg")]
    elif fn is job_maps:
        lengths += [("grid", len(r["grid"]), n_map)]
        lengths += [(f"maps.{m}", len(e), n_map) for m, e in r["maps"].items()]
        n_par = len(r["true_errors"])
        for m, d in r["identification"].items():
            lengths += [(f"identification.{m}.{k}", len(d[k]), n_par)
                        for k in ("errors", "std", "null_component", "identifiable")]
    elif fn is job_curve:
        lengths += [(f"rms_um.{m}", len(v), c["curve_seeds"]) for m, v in r["rms_um"].items()]
    elif r["map"] is not None:
        lengths += [("map", len(r["map"]), n_map)]
    for where, n, want in lengths:
        if n != want:
            return f"field {where} has {n} entries, not {want}"
    return None


def validate_result(job: _Job, result: Any) -> str | None:
    """Why ``result`` (JSON-native, as cached) is not what ``job`` produces, or None when it is."""
    import jsonschema

    validator = _result_validators().get(job.fn)
    if validator is None:
        return f"no result schema for job function {getattr(job.fn, '__name__', job.fn)!r}"
    error = jsonschema.exceptions.best_match(validator.iter_errors(result))
    if error is not None:
        where = "".join(f"[{p}]" if isinstance(p, int) else f".{p}" for p in error.absolute_path).lstrip(".")
        return _one_line(f"field {where or '(top level)'}: {error.message}")
    return _agreement(job.fn, job.args, result)


def _one_line(text: str, limit: int = 200) -> str:
    text = " ".join(str(text).split())
    return text if len(text) <= limit else text[:limit] + " …"


def job_failure(result: dict) -> str | None:
    """The error a job recorded in its result (an RL policy that did not load or whose map failed),
    or None. Such a result is reported but not cached: the next run tries again."""
    return result.get("error") or result.get("map_error") if isinstance(result, dict) else None


# --- RL policies on disk --------------------------------------------------------------------------

def find_policies(models_dir: str | os.PathLike, preset: str) -> list[dict]:
    """``models/*.json`` files of kind ``rl-policy``: path, SHA-256 of the file (and of a weights file
    beside it of the same stem, if any), and the robot it is for (``source`` metadata, else the embedded)."""
    from fourrrr.compensation import ModelFileError, read_model_file

    out = []
    for p in sorted(Path(models_dir).glob("*.json")):
        try:
            kind, payload = read_model_file(p)
        except ModelFileError:
            continue
        if kind != "rl-policy":
            continue
        h = hashlib.sha256(p.read_bytes())
        for side in sorted(p.parent.glob(p.stem + ".*")):
            if side != p and side.is_file():
                h.update(side.read_bytes())
        src = payload.get("source") if isinstance(payload.get("source"), dict) else {}
        pol_preset = src.get("preset", preset)
        if pol_preset != preset:
            continue
        out.append({"path": str(p), "sha256": h.hexdigest(), "robot_seed": src.get("robot_seed"),
                    "seed": src.get("noise_seed", src.get("seed")), "source_given": bool(src)})
    return out


# --- the study ----------------------------------------------------------------------------------

@dataclass
class _Job:
    name: str
    fn: Any
    args: tuple
    key: str
    extra: dict = field(default_factory=dict)


def _robot_label(robot_seed) -> str:
    return "featured" if robot_seed is None else str(robot_seed)


def plan_jobs(cfg: StudyConfig, code: str | None = None) -> list[_Job]:
    code = code or code_version()
    c = {"preset": cfg.preset, "backend": cfg.backend, "plan": cfg.plan, "training": cfg.training(),
         "iso_cycles": cfg.iso_cycles, "map_grid": cfg.map_grid, "map_half_width_mm": cfg.map_half_width_mm,
         "curve_seeds": cfg.curve_seeds}
    story_p = {k: c[k] for k in ("preset", "backend", "plan", "training", "iso_cycles")}
    map_p = {k: c[k] for k in ("preset", "backend", "plan", "training", "map_grid", "map_half_width_mm")}
    curve_p = {k: c[k] for k in ("preset", "backend", "training", "curve_seeds")}
    jobs: list[_Job] = []
    robots = [(None, cfg.featured_seed)] + [(k, k) for k in range(cfg.robots)]
    for rs, seed in robots:
        jobs.append(_Job(f"robot-{_robot_label(rs)}", job_robot, (c, rs, seed),
                         _key("robot", {**story_p, "robot_seed": rs, "seed": seed}, code)))
    jobs.append(_Job("maps-featured", job_maps, (c, None, cfg.featured_seed),
                     _key("maps", {**map_p, "robot_seed": None, "seed": cfg.featured_seed}, code)))
    for b in cfg.curve_budgets:
        jobs.append(_Job(f"curve-{b}", job_curve, (c, int(b)), _key("curve", {**curve_p, "budget": int(b)}, code)))
    drawn = {None} | set(range(cfg.robots))
    for pol in find_policies(cfg.models_dir, cfg.preset):
        rs = pol["robot_seed"]
        if rs not in drawn:
            continue
        seed = cfg.featured_seed if rs is None else rs
        if pol["seed"] is not None:
            seed = int(pol["seed"])
        jobs.append(_Job(f"rl-{Path(pol['path']).stem}-{_robot_label(rs)}", job_rl, (c, pol["path"], rs, seed),
                         _key("rl", {**map_p, "robot_seed": rs, "seed": seed, "policy": pol["sha256"], "rl_code": rl_code_version()},
                              code),
                         {"policy": pol}))
    # longest first: keeps both cores busy to the end
    order = {"maps": 0, "curve": 1, "robot": 2, "rl": 3}
    jobs.sort(key=lambda j: (order[j.name.split("-")[0]], -int(j.name.split("-")[1]) if j.name.startswith("curve")
                             else 0))
    return jobs


def cache_path(out: Path, job: _Job) -> Path:
    return out / "cache" / f"{job.name}-{job.key[:12]}.json"


#: Cache entry layout. 2: {"format", "key", "job", "sha256", "result"}, the checksum over the result's
#: canonical JSON. Format 1 (no format field, no checksum) entries are recomputed.
CACHE_FORMAT = 2
_ENTRY_FIELDS = ("format", "key", "job", "sha256", "result")


def result_sha256(result: Any) -> str:
    """SHA-256 of the canonical JSON of a (JSON-native) result: sorted keys, no spaces."""
    return hashlib.sha256(json.dumps(result, sort_keys=True, separators=(",", ":"), allow_nan=False).encode()
                          ).hexdigest()


def cache_entry(job: _Job, result: Any) -> dict:
    """What the cache file of ``job`` holds: its key, the result and the result's checksum."""
    return {"format": CACHE_FORMAT, "key": job.key, "job": job.name, "sha256": result_sha256(result),
            "result": result}


def _refuse_constant(name: str):
    raise InputError(f"{name} is not JSON")  # json.loads would otherwise take NaN / Infinity


def _load_cached(path: Path, job: _Job) -> tuple[dict | None, str | None]:
    """(result, None) for a good entry, (None, None) for none, (None, why) for one not to be trusted:
    not JSON, a field missing, another job's, a checksum that does not match (an edited or damaged
    result), or a result unlike what the job produces (:func:`validate_result`)."""
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        return None, None
    except OSError as exc:
        return None, f"unreadable: {exc.strerror or exc}"
    try:
        doc = json.loads(data, parse_constant=_refuse_constant)
    except (ValueError, RecursionError) as exc:  # JSONDecodeError and UnicodeDecodeError are ValueErrors
        return None, _one_line(f"not JSON: {exc}")
    if not isinstance(doc, dict):
        return None, "not a JSON object"
    if "format" not in doc and "sha256" not in doc:
        return None, "no checksum: written by an older fourrrr"
    missing = [f for f in _ENTRY_FIELDS if f not in doc]
    if missing:
        return None, f"no {missing[0]!r} field"
    if doc["format"] != CACHE_FORMAT:
        return None, _one_line(f"cache format {doc['format']!r}, this fourrrr reads {CACHE_FORMAT}")
    if doc["key"] != job.key or doc["job"] != job.name:
        return None, _one_line(f"the entry of another job ({doc['job']!r}, key {str(doc['key'])[:12]!r})")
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


def _warn(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)



def _run_job(fn, args):
    try:
        return fn(*args)
    except Exception:  # noqa: BLE001
        import traceback

        raise JobError(traceback.format_exc()) from None


def run_study(cfg: StudyConfig, out_dir: str | os.PathLike, *, workers: int | None = None, progress: bool = True,
              log=print) -> dict:
    """Run (or resume) the study, write ``<out>/study.json`` and return its content."""
    from tqdm import tqdm

    out = Path(out_dir)
    (out / "cache").mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    code = code_version()
    jobs = plan_jobs(cfg, code)
    results: dict[str, dict] = {}
    todo: list[_Job] = []
    for j in jobs:
        r, why = _load_cached(cache_path(out, j), j)
        if why is not None:
            _warn(f"cache entry {cache_path(out, j)} is invalid ({why}); recomputing")
        if r is None:
            todo.append(j)
        else:
            results[j.name] = r
    workers = max(1, min(workers or os.cpu_count() or 1, max(1, len(todo))))
    log(f"study: {len(jobs)} jobs ({cfg.robots} drawn robots + the embedded one, {len(cfg.curve_budgets)} "
        f"learning-curve budgets), {len(results)} cached, {len(todo)} to run on {workers} worker(s)")
    job_wall: dict[str, float] = {}
    if todo:
        with single_thread_pool(workers) as ex:
            futs = {ex.submit(_run_job, j.fn, j.args): j for j in todo}
            bar = tqdm(total=len(jobs), initial=len(results), desc="study", unit="job", file=sys.stderr,
                       disable=not progress)
            try:
                for f in cf.as_completed(futs):
                    j = futs[f]
                    r = jsonable(f.result())
                    why = validate_result(j, r)
                    if why is not None:  # a bug: the job and its schema disagree (see _result_validators)
                        raise JobError(f"study job {j.name} returned a result unlike its schema ({why})")
                    failure = job_failure(r)
                    if failure is None:
                        atomic_write_json(cache_path(out, j), cache_entry(j, r))
                    else:
                        log(f"study: {j.name} failed ({_one_line(failure)}); not cached, tried again next run")
                    results[j.name] = r
                    job_wall[j.name] = float(r.get("wall_s") or 0.0)
                    bar.set_postfix_str(j.name)
                    bar.update(1)
            except BaseException:
                for f in futs:
                    f.cancel()
                raise
            finally:
                bar.close()
    # reload through JSON so the study sees exactly what the cache holds
    results = json.loads(json.dumps(jsonable(results)))
    study = assemble(cfg, jobs, results, code)
    study["timing"] = {"wall_s": time.perf_counter() - t0, "workers": workers, "cpu_count": os.cpu_count(),
                       "jobs_total": len(jobs), "jobs_cached": len(jobs) - len(todo), "jobs_run": len(todo),
                       "job_wall_s": job_wall}
    atomic_write_json(out / "study.json", study)
    log(f"study: done in {study['timing']['wall_s']:.1f} s ({len(todo)} jobs run, "
        f"{len(jobs) - len(todo)} from cache) -> {out / 'study.json'}")
    return json.loads((out / "study.json").read_text())


# --- summary statistics -------------------------------------------------------------------------

def _mean_std(v: list[float]) -> dict:
    a = np.asarray([x for x in v if x is not None], dtype=np.float64)
    if a.size == 0:
        return {"n": 0, "mean": None, "std": None, "min": None, "max": None}
    return {"n": int(a.size), "mean": float(a.mean()), "std": float(a.std(ddof=1)) if a.size > 1 else None,
            "min": float(a.min()), "max": float(a.max())}


def paired(values: dict[str, list[float]], reference: str = REFERENCE) -> dict:
    """Per method: differences to ``reference`` robot by robot (mean ± std), robots where the method
    is lower (better), a paired t-test and a Wilcoxon signed-rank p-value (two-sided)."""
    from scipy import stats

    ref = np.asarray(values[reference], dtype=np.float64)
    out = {}
    for k, v in values.items():
        a = np.asarray(v, dtype=np.float64)
        ok = np.isfinite(a) & np.isfinite(ref)
        d = a[ok] - ref[ok]
        res = {"n": int(d.size), **{f"diff_{s}": x for s, x in _mean_std(d.tolist()).items() if s != "n"},
               "wins": int(np.sum(d < 0)), "t_p": None, "wilcoxon_p": None}
        if k != reference and d.size >= 2 and np.any(d != 0):
            with np.errstate(all="ignore"):
                t = stats.ttest_rel(a[ok], ref[ok])
            res["t_p"] = float(t.pvalue) if np.isfinite(t.pvalue) else None
            try:
                res["wilcoxon_p"] = float(stats.wilcoxon(d).pvalue)
            except ValueError:
                pass
        out[k] = res
    return out


SUMMARY_FIELDS = ("pos_rms_mm", "pos_max_mm", "dx_range_mm", "dy_range_mm", "dphi_abs_max_deg", "dphi_rms_deg")


def assemble(cfg: StudyConfig, jobs: list[_Job], results: dict[str, dict], code: str) -> dict:
    """Everything the report shows, from the job results: per-robot tables and the summaries."""
    from fourrrr.evaluation.metrics import reduction_pct
    from fourrrr.calibration.sensitivity import FIG5_SETTINGS, FIG6_SETTINGS, gesi
    from fourrrr.model.geometry import Geometry, PARAM_NAMES

    featured = results["robot-featured"]
    drawn = [results[f"robot-{k}"] for k in range(cfg.robots)]
    maps = results["maps-featured"]
    rl_jobs = [(j, results[j.name]) for j in jobs if j.name.startswith("rl-")]

    # featured Table V: held-out P1..P8 (run_story) and the dense 120 mm square of the maps
    feat_stats = dict(featured["story"]["stats"])
    grid = np.asarray(maps["grid"])
    inner = (np.abs(grid[:, 0]) <= 60.0 + 1e-9) & (np.abs(grid[:, 1]) <= 60.0 + 1e-9)
    dense_stats, full_stats = {}, {}
    for k, e in maps["maps"].items():
        e = array_from_json(e)
        dense_stats[k] = finite_stats(e[inner])
        full_stats[k] = finite_stats(e)
    rl_featured = None
    for j, r in rl_jobs:
        if r.get("robot_seed") is None and r.get("stats") is not None and rl_featured is None:
            rl_featured = r
            feat_stats[RL_METHOD] = r["stats"]
            if r.get("map") is not None:
                e = array_from_json(r["map"])
                dense_stats[RL_METHOD] = finite_stats(e[inner])
                full_stats[RL_METHOD] = finite_stats(e)

    def reductions(stats: dict) -> dict:
        from fourrrr.evaluation.metrics import ErrorStats

        fields = set(ErrorStats.__dataclass_fields__)
        b = ErrorStats(**{f: v for f, v in stats["before"].items() if f in fields})
        return {k: reduction_pct(b, ErrorStats(**{f: v for f, v in s.items() if f in fields}))
                for k, s in stats.items() if k != "before" and s.get("n")}

    refit_diff = max(float(np.max(np.abs(np.asarray(maps["held_out_refit"][k]) -
                                         np.asarray(featured["story"]["errors"][k])))) for k in STORY_METHODS)

    # multi-robot summary over the drawn robots
    methods = list(STORY_METHODS)
    rl_by_robot = {r.get("robot_seed"): r for _, r in rl_jobs if r.get("stats") is not None}
    if any(k in rl_by_robot for k in range(cfg.robots)):
        methods.append(RL_METHOD)
    per_robot: dict[str, dict[str, list]] = {f: {m: [] for m in methods} for f in SUMMARY_FIELDS}
    for k, r in enumerate(drawn):
        for m in methods:
            s = r["story"]["stats"].get(m) if m != RL_METHOD else (rl_by_robot.get(k) or {}).get("stats")
            for f in SUMMARY_FIELDS:
                per_robot[f][m].append(None if s is None else s[f])
    summary = {f: {m: _mean_std(v) for m, v in per_robot[f].items()} for f in SUMMARY_FIELDS}
    pr = {m: [np.nan if x is None else x for x in v] for m, v in per_robot["pos_rms_mm"].items()}
    paired_rms = paired(pr) if cfg.robots else {}

    iso_rows = np.array([r["iso9283"]["l_bar_mm"] for r in drawn]) if drawn else np.zeros((0, 6))
    iso3 = np.array([r["iso9283"]["three_s_mm"] for r in drawn]) if drawn else np.zeros((0, 6))
    iso_summary = {"l_bar_mm": [_mean_std(iso_rows[:, j].tolist()) for j in range(iso_rows.shape[1])],
                   "three_s_mm": [_mean_std(iso3[:, j].tolist()) for j in range(iso3.shape[1])]}

    curve = {"budgets": [], "rms_um": {}}
    for b in cfg.curve_budgets:
        r = results[f"curve-{b}"]
        curve["budgets"].append(int(b))
        for m, v in r["rms_um"].items():
            curve["rms_um"].setdefault(m, []).append(v)
    curve["summary"] = {m: [_mean_std(v) for v in vs] for m, vs in curve["rms_um"].items()}

    gesi_out = {}
    for key, (deg, mm) in (("fig5", FIG5_SETTINGS), ("fig6", FIG6_SETTINGS)):
        g = gesi(Geometry.nominal(), np.radians(deg), mm, n_grid=cfg.gesi_grid)
        gesi_out[key] = {"values": g.values, "angle_error_deg": deg, "length_error_mm": mm, "n_grid": g.n_grid,
                         "half_width_mm": g.half_width_mm, "weighted": g.weighted,
                         "dalpha_share": [g.dalpha_share(i) for i in range(3)],
                         "dominant_chains": [list(g.dominant_chains(i)) for i in range(3)],
                         "top_sources": [g.top_sources(i) for i in range(3)]}

    rl_info = {"policies": [j.extra["policy"] for j, _ in rl_jobs],
               "results": {j.name: {k: r.get(k) for k in ("policy", "robot_seed", "seed", "stats", "error",
                                                          "map_error")} for j, r in rl_jobs}}
    from fourrrr.measure import TEST_POINTS
    from fourrrr.evaluation.metrics import PAPER_TABLE_V
    from fourrrr.evaluation.repeatability import PAPER_TABLE_III

    return jsonable({
        "paper_reference": {"table_iii": PAPER_TABLE_III, "table_iv": PAPER_TABLE_IV, "table_v": PAPER_TABLE_V},
        "format": STUDY_FORMAT, "config": cfg.to_dict(), "code_version": code, "labels": METHOD_LABELS,
        "param_names": list(PARAM_NAMES), "test_points": TEST_POINTS,
        "featured": {"robot": f"{cfg.preset} (embedded)", "seed": cfg.featured_seed,
                     "held_out": {"stats": feat_stats, "reduction_pct": reductions(feat_stats),
                                  "errors": {**featured["story"]["errors"],
                                             **({RL_METHOD: rl_featured["errors"]} if rl_featured else {})},
                                  "uncertainty": featured["story"]["uncertainty"]},
                     "dense120": {"stats": dense_stats, "reduction_pct": reductions(dense_stats)},
                     "full160": {"stats": full_stats, "reduction_pct": reductions(full_stats)},
                     "maps": {"grid": maps["grid"], "n_grid": cfg.map_grid, "half_width_mm": cfg.map_half_width_mm,
                              "errors": {**maps["maps"], **({RL_METHOD: rl_featured["map"]}
                                                           if rl_featured and rl_featured.get("map") else {})},
                              "calibration_targets": maps["calibration_targets"]},
                     "refit_max_diff_mm": refit_diff,
                     "identification": maps["identification"], "true_errors": maps["true_errors"],
                     "iso9283": featured["iso9283"], "story_table": featured["story"]["table"],
                     "timings": featured["story"]["timings"]},
        "robots": [{"robot_seed": r["robot_seed"], "seed": r["seed"], "stats": r["story"]["stats"],
                    "rl_stats": (rl_by_robot.get(k) or {}).get("stats"), "iso9283": r["iso9283"],
                    "timings": r["story"]["timings"]} for k, r in enumerate(drawn)],
        "methods": methods,
        "summary": summary, "paired_pos_rms": paired_rms, "iso_summary": iso_summary,
        "learning_curve": curve, "gesi": gesi_out, "rl": rl_info,
    })


def with_robots(cfg: StudyConfig, n: int) -> StudyConfig:
    return replace(cfg, robots=int(n))
