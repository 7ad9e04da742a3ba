"""The jobs of the reference runs (:mod:`fourrrr.rl.reference`), each one process's work: an RL run to the
largest budget scored as it passes each (:func:`rl_job`), and one zero-correction collection with the
supervised (:func:`supervised_job`) or the geometric (:func:`geometric_job`) variants fitted on its first
m measurements and scored. Each returns its rows: task, method, seed, budget, measurements spent,
seconds, and the scores of :func:`fourrrr.rl.reference_setup.score_compensators`.
"""

from __future__ import annotations

from typing import Any

from fourrrr.rl.reference_setup import GEOMETRIC_METHODS, SUPERVISED_METHODS, Task, score_compensators, task_config
from fourrrr.rl.supervised import INPUTS, SupervisedCompensator, collect, fit_error_model

__all__ = ["geometric_job", "rl_job", "supervised_job"]


def rl_job(env_id: str, method: str, seed: int, budgets: tuple[int, ...], base_file: str) -> list[dict[str, Any]]:
    """One RL run to the largest budget, scored as it passes each budget (a worker process's job)."""
    import time

    from stable_baselines3.common.callbacks import BaseCallback

    from fourrrr.rl.policy import policy_compensator
    from fourrrr.rl.training import train

    task = Task.of(env_id)
    cfg = task_config(task, method, seed, max(budgets))
    rows: list[dict[str, Any]] = []
    pending = sorted(budgets)
    t0 = time.perf_counter()

    def checkpoint(model: Any, spent: int) -> None:
        from fourrrr.compensation import load_compensator

        base = load_compensator(base_file, robot=task.robot)
        comp = policy_compensator(model, base, cfg.action_scale_rad, {"env_options": cfg.env_options()})
        fig = score_compensators({"base": base, "policy": comp}, task, seed)["policy"]
        rows.append({"task": env_id, "method": method, "seed": int(seed), "measurements": pending.pop(0),
                     "spent": spent, "elapsed_s": time.perf_counter() - t0, **fig})  # fmt: skip

    class Checkpoints(BaseCallback):
        """Scores the live policy when the measurements spent (steps + episodes' home moves) pass a budget."""

        resets = 1  # the first reset's home move

        def _on_step(self) -> bool:
            self.resets += int(sum(self.locals.get("dones", [])))
            spent = self.num_timesteps + self.resets
            while pending and spent >= pending[0]:
                checkpoint(self.model, spent)
            return bool(pending)

    model, _, info = train(base_file, cfg, callback=Checkpoints())
    while pending:  # a budget the run's steps did not pass: its end
        checkpoint(model, int(info["measurements"]))
    return rows


def _collection_job(
    env_id: str, seed: int, budgets: tuple[int, ...], base_file: str, collect_all: Any, fit_all: Any
) -> list[dict[str, Any]]:
    """One zero-correction collection of the largest budget (``collect_all(task, base, options)``), and for
    each budget m the variants ``fit_all(task, base, collected, m)`` fits on its first m measurements
    (method -> (compensator, whether it fell back to the base)), scored."""
    import time

    from fourrrr.compensation import load_compensator

    task = Task.of(env_id)
    base = load_compensator(base_file, robot=task.robot)
    opts = task_config(task, "SAC (ours)", seed, max(budgets)).env_options()
    t0 = time.perf_counter()
    collected = collect_all(task, base, opts)
    rows: list[dict[str, Any]] = []
    for m in sorted(budgets):
        fitted = fit_all(task, base, collected, m)
        comps = {"base": base, **{method: comp for method, (comp, _) in fitted.items()}}
        for method, fig in score_compensators(comps, task, seed).items():
            rows.append({"task": env_id, "method": method, "seed": int(seed), "measurements": m, "spent": m,
                         "elapsed_s": time.perf_counter() - t0, "fell_back": fitted[method][1], **fig})  # fmt: skip
    return rows


def supervised_job(env_id: str, seed: int, budgets: tuple[int, ...], base_file: str) -> list[dict[str, Any]]:
    """One collection of the largest budget (``supervised.COLLECT_ENVS`` robots at once); each supervised
    variant fitted on its first m measurements and scored."""
    last = max(budgets)

    def collect_all(task: Task, base: Any, opts: dict[str, Any]) -> Any:
        return collect(env_id, last, int(seed), base=base, **opts)

    def fit_all(task: Task, base: Any, collected: Any, m: int) -> dict[str, tuple[Any, bool]]:
        obs, err, _ = collected
        k = int(round(m * (len(obs) / last)))  # the rest of the m measurements are home moves
        fitted = {}
        for name in INPUTS:
            method = f"supervised, {name}"
            if method in task.methods(SUPERVISED_METHODS):
                net, report = fit_error_model(obs[:k], err[:k], name, int(seed), task.robot)
                fitted[method] = (SupervisedCompensator(base, net, name, task.robot), report.fell_back)
        return fitted

    return _collection_job(env_id, seed, budgets, base_file, collect_all, fit_all)


def geometric_job(env_id: str, seed: int, budgets: tuple[int, ...], base_file: str) -> list[dict[str, Any]]:
    """One collection of the largest budget (``geometric.COLLECT_ROBOTS`` robots at once: long histories);
    each geometric variant fitted on its first m measurements and scored."""
    from fourrrr.rl.geometric import COLLECT_ROBOTS, GeometricCompensator, fit_geometric
    from fourrrr.rl.supervised import collect_moves

    last = max(budgets)

    def collect_all(task: Task, base: Any, opts: dict[str, Any]) -> Any:
        return collect_moves(env_id, last, int(seed), base=base, num_envs=COLLECT_ROBOTS, **opts)

    def fit_all(task: Task, base: Any, moves: Any, m: int) -> dict[str, tuple[Any, bool]]:
        part = moves.first(int(round(m * len(moves.err) / last)), m)
        fitted = {}
        for method in task.methods(GEOMETRIC_METHODS):
            variant = method.removeprefix("geometric, ").removesuffix(" (ours)")
            fit = fit_geometric(part, task.robot, variant, getattr(base, "features", None))
            fitted[method] = (GeometricCompensator(base, fit, variant), fit.fell_back)
        return fitted

    return _collection_job(env_id, seed, budgets, base_file, collect_all, fit_all)
