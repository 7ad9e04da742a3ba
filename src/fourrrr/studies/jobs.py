"""The study's job bodies, run in worker processes (module level, so they pickle). Each returns
a plain dict (:mod:`fourrrr.studies.schemas` says its shape); :data:`fourrrr.studies.cache.JOB_MODULES`
hashes this module's import closure, so every module a job runs is in its cache key.

A job reads nothing from its worker's disk but the installed code: the robot description travels in
the job config as its numbers, and an RL policy as the bytes of every file it reads
(:func:`model_bundle`), rebuilt in a temporary folder in the worker (:func:`unpacked`)."""

from __future__ import annotations

import contextlib
import os
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path, PurePosixPath
from typing import Any

import numpy as np

from fourrrr.studies.config import JobConfig


def job_description(cfg: JobConfig):
    """The study's robot description (recorded in the job config as its numbers, so in the cache key)."""
    from fourrrr.model.description import robot_from_dict

    return robot_from_dict(cfg.robot)


def robot_of_job(cfg: JobConfig, robot_seed, seed: int):
    from fourrrr.robots.presets import make_robot

    return make_robot(cfg.preset, backend=cfg.backend, seed=seed, robot_seed=robot_seed, robot=job_description(cfg))


def _story(cfg: JobConfig, robot_seed, seed: int) -> dict:
    """``pipeline.run_story`` for one robot, exactly as ``train_residual.py`` calls it (no model saved)."""
    from fourrrr.studies import story as pipeline

    r = pipeline.run_story(
        robot=job_description(cfg),
        preset=cfg.preset,
        robot_seed=robot_seed,
        seed=seed,
        backend=cfg.backend,
        plan=cfg.plan,
        out="",
        progress=False,
        quiet=True,
        hp=cfg.training,
        instrument=cfg.instrument_description(),
        setup_seed=cfg.setup_seed,
    )
    if r.errors is None:
        raise RuntimeError("a simulated robot's story has no true errors: the simulator reports its true pose")
    stats = {k: metrics_dict(e) for k, e in r.errors.items()}
    return {
        "errors": r.errors,
        "measured_errors": r.measured_errors,
        "stats": stats,
        "uncertainty": r.uncertainty,
        "timings": r.timings,
        "table": r.table,
    }


def metrics_dict(errors) -> dict:
    from fourrrr.evaluation.metrics import error_stats

    return error_stats(np.asarray(errors)).to_dict()


def _iso(cfg: JobConfig, robot_seed, seed: int) -> dict:
    """ISO 9283 as ``fourrrr repeatability --robot-seed K --seed S`` runs it (Keyence sensor)."""
    from fourrrr.evaluation.repeatability import iso9283, keyence_sensor

    res = iso9283(
        robot_of_job(cfg, robot_seed, seed), keyence_sensor(seed=[seed, 1]), cycles=cfg.iso_cycles, progress=False
    )
    return {
        "names": list(res.names),
        "l_bar_mm": res.l_bar_mm,
        "three_s_mm": res.three_s_mm,
        "rp_phi_deg": res.rp_phi_deg,
        "cycles": res.cycles,
    }


def job_robot(cfg: JobConfig, robot_seed, seed: int) -> dict:
    """One robot: the story (every method on P1..P8) and its repeatability."""
    t = time.perf_counter()
    out = {
        "robot_seed": robot_seed,
        "seed": seed,
        "story": _story(cfg, robot_seed, seed),
        "iso9283": _iso(cfg, robot_seed, seed),
    }
    out["wall_s"] = time.perf_counter() - t
    return out


def _identification(ident, plan_null) -> dict:
    """The identification's figures; ``plan_null``: the null space (k, 7n) of the plan about the
    nominal model, where the unseen directions are exact (about the identified model, whose settled
    phi is not exactly 0, they are only nearly so, and every axis has a small component in them)."""
    idf = ident.identifiability
    null = np.asarray(plan_null)
    # a parameter is identifiable on its own when its axis has no component in the null space
    null_comp = np.linalg.norm(null, axis=0) if null.size else np.zeros(len(ident.errors))
    return {
        "method": ident.method,
        "errors": ident.errors,
        "std": idf.std,
        "rank": idf.rank,
        "condition_number": idf.condition_number,
        "singular_values": idf.singular_values,
        "null_combinations": idf.null_combinations(),
        "null_component": null_comp,
        "identifiable": null_comp < 1e-6,
        "iterations": ident.iterations,
        "residual_rms": ident.residual_rms,
    }


class _Fixed:
    """A compensator stand-in that replays precomputed commands (see :func:`evaluate_map`)."""

    kind = "fixed"

    def __init__(self, commands):
        self.commands = commands

    def command(self, points):
        return self.commands


def evaluate_map(robot, comp, points, seed: int, lab: Any = None) -> np.ndarray:
    """True errors of ``comp`` at ``points`` (``pipeline.evaluate``; with ``lab``, a
    ``SimulatedLab``: its tool point's in its instrument's frame, ``comp`` one it framed); rows where
    the compensator's command is out of reach (a learned model extrapolating outside the square it was
    trained on) are NaN."""
    from fourrrr.model.kinematics import WorkspaceError
    from fourrrr.studies import story as pipeline

    pts = np.asarray(points, dtype=np.float64)
    if comp is None:
        return pipeline.evaluate(robot, None, pts, seed=seed, nominal_commands=True)["true"]
    try:
        cmds = np.asarray(comp.command(pts))
        ok = np.ones(len(pts), dtype=bool)
    except WorkspaceError:
        cmds = np.full((len(pts), robot.geometry.n_chains), np.nan)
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
            if lab is None:
                out[ok] = pipeline.evaluate(robot, _Fixed(cmds[ok]), pts[ok], seed=seed)["true"]
            else:
                out[ok] = lab.evaluate(robot, _Fixed(cmds[ok]), pts[ok], seed)["true"]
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


def job_maps(cfg: JobConfig, robot_seed, seed: int) -> dict:
    """Identification tables and dense true-error maps of every method on one robot.

    Repeats ``run_story``'s campaign and fits (same seeds, deterministic) to get the compensators;
    the held-out errors of this refit are returned for the check against ``run_story``.
    """
    from fourrrr.calibration.identification import IDENTIFICATION_METHODS, identify
    from fourrrr.calibration.pose_count import plan_identifiability
    from fourrrr.calibration.sensitivity import workspace_grid
    from fourrrr.compensation.residual_mlp import MLPTrainConfig
    from fourrrr.measure import LaserTracker, plan_approaches, run_campaign
    from fourrrr.measure import plan as named_plan
    from fourrrr.model.geometry import Geometry
    from fourrrr.studies import story as pipeline

    t = time.perf_counter()
    robot = robot_of_job(cfg, robot_seed, seed)
    desc = robot.geometry.robot
    lab = cfg.lab(robot_seed)  # a lab's instrument reads the campaign and scores the tool point in its frame
    targets = named_plan(cfg.plan, robot=desc)
    approach = plan_approaches(cfg.plan, robot=desc)
    if lab is None:
        m = run_campaign(robot, LaserTracker(seed=[seed, 1]), targets, progress=False, approach_from=approach)
    else:
        m, registration = lab.campaign(robot, targets, [seed, 1], approach_from=approach)
    comps = pipeline.fit_all(
        m,
        MLPTrainConfig.of(cfg.training, variant="structured", seed=seed),
        MLPTrainConfig.of(cfg.training, variant="pose", seed=seed),
        robot=desc,
    )
    if lab is not None:
        comps = {k: lab.framed(c, registration) for k, c in comps.items()}
    held = {}
    for k, comp in comps.items():
        held[k] = (
            pipeline.evaluate(robot, comp, seed=seed)["true"]
            if lab is None
            else lab.evaluate(robot, comp, None, seed)["true"]
        )
    grid = workspace_grid(cfg.map_grid, cfg.map_half_width_mm)
    maps = {}
    for k, comp in comps.items():
        maps[k] = evaluate_map(robot, comp, grid, seed, lab)
    nominal = Geometry.nominal(desc)
    plan_null = plan_identifiability(m.targets, desc).null_space
    idents = {
        k: _identification(identify(m.targets, m.alpha_cmd, m.measured_poses, k, nominal=nominal), plan_null)
        for k in IDENTIFICATION_METHODS
    }
    from fourrrr.robots.presets import robot_spec

    return {
        "robot_seed": robot_seed,
        "seed": seed,
        "held_out_refit": held,
        "grid": grid,
        "maps": maps,
        "calibration_targets": m.targets,
        "identification": idents,
        "true_errors": robot_spec(cfg.preset, robot_seed, robot=desc).geometry.errors,
        "wall_s": time.perf_counter() - t,
    }


def job_curve(cfg: JobConfig, budget: int) -> dict:
    """One budget of ``learning_curve.learning_curve`` (robots 0..curve_seeds-1)."""
    from fourrrr.studies.learning_curve import learning_curve

    t = time.perf_counter()
    r = learning_curve(
        (budget,),
        cfg.curve_seeds,
        None,
        robot=job_description(cfg),
        preset=cfg.preset,
        backend=cfg.backend,
        progress=False,
        quiet=True,
        hp=cfg.training,
        lab_of=None if cfg.instrument is None else cfg.lab,
    )
    return {"budget": budget, "rms_um": {k: v[:, 0] for k, v in r["rms_um"].items()}, "wall_s": time.perf_counter() - t}


def model_bundle(path: str | os.PathLike) -> dict:
    """A saved model as plain data: ``{"path": path as given, "root": the folder the files are named
    from, "main": the JSON's name under it, "files": {name: bytes}}``, the files being every one the
    model reads (:func:`fourrrr.io.model_file.model_files`: the JSON, the sidecars it names, its base
    model's files) that exists, named by their POSIX path under their common folder, so that a base
    named by a relative path is found again where the bundle is unpacked."""
    from fourrrr.io.files import read_input_bytes
    from fourrrr.io.model_file import MAX_SIDECAR_BYTES, model_files

    found = [Path(p).resolve() for p in model_files(path)]
    root = Path(os.path.commonpath([p.parent for p in found]))
    return {
        "path": str(path),
        "root": str(root),
        "main": found[0].relative_to(root).as_posix(),
        "files": {  # bounded reads: a model's files are at most a sidecar's size
            p.relative_to(root).as_posix(): read_input_bytes(p, "model file", MAX_SIDECAR_BYTES)
            for p in found
            if p.is_file()
        },
    }


@contextlib.contextmanager
def unpacked(bundle: dict) -> Iterator[Path]:
    """The files of :func:`model_bundle`'s ``bundle`` written to a temporary folder, which is yielded
    (the model's JSON is ``folder / bundle["main"]``) and removed afterwards."""
    with tempfile.TemporaryDirectory(prefix="fourrrr-job-") as tmp:
        for name, data in bundle["files"].items():
            rel = PurePosixPath(name)
            if rel.is_absolute() or ".." in rel.parts:
                raise ValueError(f"model bundle file name {name!r} is not inside its folder")
            dest = Path(tmp, *rel.parts)
            dest.parent.mkdir(parents=True, exist_ok=True)
            dest.write_bytes(data)
        yield Path(tmp)


class FromHome:
    """An RL policy commanding each target as approached from home (how ``pipeline.evaluate`` moves)."""

    def __init__(self, policy):
        self.policy = policy
        self.kind = policy.kind

    def command(self, targets):
        t = np.asarray(targets, dtype=np.float64).reshape(-1, 3)
        return self.policy.command_from(t, np.zeros_like(t))


def job_rl(cfg: JobConfig, policy: dict, robot_seed, seed: int) -> dict:
    """An RL policy (``policy``: its :func:`model_bundle`) on P1..P8 and on the map grid of its robot;
    errors name the driver's files, not the worker's temporary copies."""
    t = time.perf_counter()
    with unpacked(policy) as tmp:
        r = _rl(cfg, policy["path"], tmp / policy["main"], robot_seed, seed)
    for k in ("error", "map_error"):
        if r[k] is not None:
            r[k] = r[k].replace(str(tmp), policy["root"])
    r["wall_s"] = time.perf_counter() - t
    return r


def _rl(cfg: JobConfig, policy_path: str, local: Path, robot_seed, seed: int) -> dict:
    from fourrrr.calibration.sensitivity import workspace_grid
    from fourrrr.compensation import load_compensator
    from fourrrr.studies import story as pipeline

    try:
        policy = load_compensator(local)
        # pipeline.evaluate returns home before every pose, so that is the approach the policy is told
        comp = FromHome(policy) if hasattr(policy, "command_from") else policy
        robot = robot_of_job(cfg, robot_seed, seed)
        held = pipeline.evaluate(robot, comp, seed=seed)["true"]
        grid = workspace_grid(cfg.map_grid, cfg.map_half_width_mm)
        map_error: str | None
        try:
            mp = evaluate_map(robot, comp, grid, seed)
        except Exception as exc:  # noqa: BLE001 - a policy may not cover the whole 160 mm square
            mp = None
            map_error = f"{type(exc).__name__}: {exc}"
        else:
            map_error = None
        return {
            "policy": policy_path,
            "robot_seed": robot_seed,
            "seed": seed,
            "errors": held,
            "stats": metrics_dict(held),
            "map": mp,
            "map_error": map_error,
            "error": None,
            "wall_s": 0.0,
        }
    except Exception as exc:  # noqa: BLE001 - a broken policy file is reported, not fatal
        return {
            "policy": policy_path,
            "robot_seed": robot_seed,
            "seed": seed,
            "errors": None,
            "stats": None,
            "map": None,
            "map_error": None,
            "error": f"{type(exc).__name__}: {exc}",
            "wall_s": 0.0,
        }
