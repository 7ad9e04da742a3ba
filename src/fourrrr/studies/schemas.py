"""What each study job returns: the schema a cache entry's result must have."""

from __future__ import annotations

import functools
from dataclasses import fields
from typing import Any

from fourrrr.calibration import IDENTIFICATION_METHODS
from fourrrr.compensation.registry import fitted_methods
from fourrrr.studies.jobs import job_curve, job_maps, job_rl, job_robot
from fourrrr.studies.rl_jobs import RL_TRAINED_POLICY, job_rl_train

# One schema per job function, in JSON Schema (as the model files use): the keys, value types and
# row lengths of its result after ``jsonable`` (NaN written as null). Every fresh result is checked
# against it before it is cached (a job that changes what it returns without its schema stops the
# study at once, in the tests too), and every cached result before it is used, so a cached result
# that passes looks to ``assemble`` exactly like a fresh one. The repeated parts are derived, not
# copied: the statistics' keys from ``metrics.ErrorStats``, the methods from the registry (``fitted_methods``), the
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
def _result_validators(methods: tuple[str, ...]) -> dict:
    """Job function -> a jsonschema validator of its result."""
    import jsonschema

    from fourrrr.evaluation.metrics import ErrorStats
    from fourrrr.measure import TEST_POINTS

    stats = _fields({f.name: _INT if f.type in (int, "int") else _NUM_OR_NAN for f in fields(ErrorStats)})
    rows = _list(_list(_NUM_OR_NAN, POSE_DOF))  # errors over a grid (NaN rows: not reachable)
    held = _list(_list(_NUM_OR_NAN, POSE_DOF), len(TEST_POINTS))  # errors at P1..P8
    poses = _list(_list(_NUM, POSE_DOF))

    def per_method(schema: dict) -> dict:
        return _fields({m: schema for m in methods})

    story = _fields(
        {
            "errors": per_method(held),
            "measured_errors": per_method(held),
            "stats": per_method(stats),
            "uncertainty": _free(held),
            "timings": _free(_NUM),
            "table": _STR,
        }
    )
    iso = _fields(
        {
            "names": _list(_STR),
            "l_bar_mm": _list(_NUM_OR_NAN),
            "three_s_mm": _list(_NUM_OR_NAN),
            "rp_phi_deg": _list(_NUM_OR_NAN),
            "cycles": _INT,
        }
    )
    ident = _fields(
        {
            "method": _STR,
            "errors": _list(_NUM_OR_NAN),
            "std": _list(_NUM_OR_NAN),
            "rank": _INT,
            "condition_number": _NUM_OR_NAN,
            "singular_values": _list(_NUM_OR_NAN),
            "null_combinations": _list(_STR),
            "null_component": _list(_NUM_OR_NAN),
            "identifiable": _list(_BOOL),
            "iterations": _INT,
            "residual_rms": _list(_NUM_OR_NAN, POSE_DOF),
        }
    )
    rl_fields = {
        "policy": _STR,
        "robot_seed": _opt(_INT),
        "seed": _INT,
        "errors": _opt(held),
        "stats": _opt(stats),
        "map": _opt(rows),
        "map_error": _opt(_STR),
        "error": _opt(_STR),
        "wall_s": _NUM,
    }
    schemas = {
        job_robot: _fields({"robot_seed": _opt(_INT), "seed": _INT, "story": story, "iso9283": iso, "wall_s": _NUM}),
        job_maps: _fields(
            {
                "robot_seed": _opt(_INT),
                "seed": _INT,
                "held_out_refit": per_method(held),
                "grid": poses,
                "maps": per_method(rows),
                "calibration_targets": poses,
                "identification": _fields(dict.fromkeys(IDENTIFICATION_METHODS, ident)),
                "true_errors": _list(_NUM),
                "wall_s": _NUM,
            }
        ),
        job_curve: _fields({"budget": _INT, "rms_um": _free(_list(_NUM_OR_NAN)), "wall_s": _NUM}),
        job_rl: _fields(rl_fields),
        job_rl_train: _fields({**rl_fields, "measurements": _INT, "train_s": _NUM}),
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
    elif fn is job_rl_train:
        ident = {"policy": RL_TRAINED_POLICY, "robot_seed": args[1], "seed": args[2]}
    else:
        ident = {"policy": args[1]["path"], "robot_seed": args[2], "seed": args[3]}
    for k, want in ident.items():
        if r[k] != want:
            return f"field {k} is {r[k]!r}, this job's is {want!r}"
    lengths = []  # (field, its length, the length it must have)
    n_map = c.map_grid**2  # workspace_grid: n_grid x n_grid poses
    if fn is job_robot:
        iso = r["iso9283"]
        lengths += [(f"iso9283.{k}", len(iso[k]), len(iso["names"])) for k in ("l_bar_mm", "three_s_mm", "rp_phi_deg")]
    elif fn is job_maps:
        lengths += [("grid", len(r["grid"]), n_map)]
        lengths += [(f"maps.{m}", len(e), n_map) for m, e in r["maps"].items()]
        n_par = len(r["true_errors"])
        for m, d in r["identification"].items():
            lengths += [
                (f"identification.{m}.{k}", len(d[k]), n_par)
                for k in ("errors", "std", "null_component", "identifiable")
            ]
    elif fn is job_curve:
        lengths += [(f"rms_um.{m}", len(v), c.curve_seeds) for m, v in r["rms_um"].items()]
    elif r["map"] is not None:
        lengths += [("map", len(r["map"]), n_map)]
    for where, n, want in lengths:
        if n != want:
            return f"field {where} has {n} entries, not {want}"
    return None


def validate_result(job, result: Any) -> str | None:
    """Why ``result`` (JSON-native, as cached) is not what ``job`` produces, or None when it is."""
    import jsonschema

    validator = _result_validators(fitted_methods()).get(job.fn)
    if validator is None:
        return f"no result schema for job function {getattr(job.fn, '__name__', job.fn)!r}"
    error = jsonschema.exceptions.best_match(validator.iter_errors(result))
    if error is not None:
        where = "".join(f"[{p}]" if isinstance(p, int) else f".{p}" for p in error.absolute_path).lstrip(".")
        return one_line(f"field {where or '(top level)'}: {error.message}")
    return _agreement(job.fn, job.args, result)


def one_line(text: str, limit: int = 200) -> str:
    text = " ".join(str(text).split())
    return text if len(text) <= limit else text[:limit] + " …"


def job_failure(result: dict) -> str | None:
    """The error a job recorded in its result (an RL policy that did not load or whose map failed),
    or None. Such a result is reported but not cached: the next run tries again."""
    return result.get("error") or result.get("map_error") if isinstance(result, dict) else None
