"""A policy's normalised score on the fixed protocol of ``FourRRR-v0`` / ``PlanarRRR-v0`` (issue 26, item 3).

    python -m fourrrr.rl.benchmark --policy models/rl_policy.json [--env FourRRR-v0] [--json PATH]

The protocol: the robot the policy was trained on (its file's preset, robot, backend), its P1..P8
approached ``approaches`` times each from random previous targets of its training square, on each
evaluation seed of :data:`BENCHMARK_SEEDS` (:func:`fourrrr.rl.evaluation.evaluate_approaches`:
the policy and its base see the same approach sequence and the same noise streams). Per seed, the
normalised score is ``100 (e_base - e_policy) / (e_base - e_floor)``, e the RMS true position error
at the held-out points [µm] and ``e_floor`` the base's target-only floor on that sequence (the scatter
about each point's mean: what a model of the target alone can at best reach). 0 is the base, 100 the
floor; above 100, a policy uses the approach. On a drift task (``FourRRR-Drift-v0``) the robot drifts
through the sequence, the policy commands move by move from the last reading, and ``e_floor`` is the
oracle-tracking floor (the target-only floor of the errors less what the drift did: a compensator
that knows the temperature). The score is the mean over seeds with its standard error. Beside it: the
measurements the policy was trained on and those the protocol spends.
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from fourrrr.console import MAX_TRAINING_SEED, OneLineParser, counting_int, run_reporting_errors
from fourrrr.errors import InputError
from fourrrr.rl.config import ENV_ID, PLANAR_ENV_ID
from fourrrr.rl.evaluation import APPROACHES, evaluate_approaches, rms_stats, task_floor
from fourrrr.robots import NO_BACKLASH_PRESET

BENCHMARK_SEEDS = (0, 1, 2)  # evaluation seeds of the fixed protocol [-]
MOVES_PER_APPROACH = 2  # a random previous target, then the held-out point: two measurements [-]


def normalised_score(base_um: float, method_um: float, floor_um: float) -> float:
    """The protocol's score: ``100 (base - method) / (base - floor)``, the figures RMS |δxy| [µm]; NaN
    where the base is already at its floor."""
    gap = base_um - floor_um
    return 100.0 * (base_um - method_um) / gap if gap > 0 else math.nan


@dataclass
class BenchmarkResult:
    """A policy's figures on the protocol; ``per_seed``: one dict per evaluation seed."""

    env_id: str
    robot: str
    score: float
    score_se: float
    base_um: float
    policy_um: float
    floor_um: float
    training_measurements: int | None
    protocol_measurements: int
    seeds: tuple[int, ...]
    approaches: int
    per_seed: list[dict[str, float]] = field(default_factory=list)
    floor: str = "target-only"  # "oracle-tracking" on a drift task

    def to_dict(self) -> dict[str, Any]:
        """As JSON takes it: a figure that is not a number (the SE of one seed, the score of a base already
        at its floor) is null."""

        def clean(x: Any) -> Any:
            if isinstance(x, float) and not math.isfinite(x):
                return None
            if isinstance(x, dict):
                return {k: clean(v) for k, v in x.items()}
            if isinstance(x, (list, tuple)):
                return [clean(v) for v in x]
            return x

        return clean(asdict(self))

    def text(self) -> str:
        trained = "unknown" if self.training_measurements is None else f"{self.training_measurements:,}"
        return (
            f"{self.env_id} ({self.robot}): normalised score {self.score:.1f} ± "
            f"{'n/a' if not math.isfinite(self.score_se) else format(self.score_se, '.1f')} "
            f"(0 = base, 100 = {self.floor} floor; {len(self.seeds)} seeds) | held-out RMS |δxy| base "
            f"{self.base_um:.2f} µm, policy {self.policy_um:.2f} µm, floor {self.floor_um:.2f} µm | "
            f"measurements: {trained} to train, {self.protocol_measurements:,} to score"
        )


def policy_task(policy: Any) -> dict[str, Any]:
    """The task a policy was trained on, from its file's record: env id (the registered task whose
    options are its own, else ``FourRRR-v0`` / ``PlanarRRR-v0``), preset, backend, robot, robot seed and
    whether its robot drifted."""
    meta = getattr(policy, "meta", {}) or {}
    env = meta.get("env_options", {})
    source = meta.get("source", {})
    robot = policy.robot
    from fourrrr.model.description import DEFAULT_ROBOT

    # a file without one is from before the presets were recorded: FourRRR-v0's robot
    preset = env.get("preset", source.get("preset", NO_BACKLASH_PRESET))
    drift = env.get("drift", "none") != "none"
    return {
        "env_id": registered_task(robot, preset, drift) or (ENV_ID if robot == DEFAULT_ROBOT else PLANAR_ENV_ID),
        "preset": preset,
        "backend": env.get("backend", source.get("backend", "pymunk")),
        "robot": robot,
        "robot_seed": source.get("robot_seed"),
        "drift": drift,
    }


def registered_task(robot: Any, preset: str, drift: bool) -> str | None:
    """The registered task id (``fourrrr_env.TASKS``, read from Gymnasium's registry) of ``robot`` with
    ``preset`` and ``drift``; None where none is exactly that (then its env is the base id)."""
    import gymnasium as gym

    import fourrrr  # noqa: F401  (registers the envs and their tasks)
    from fourrrr.model.description import load_robot

    for env_id, spec in gym.registry.items():
        kw = spec.kwargs or {}
        if not str(spec.entry_point).startswith("fourrrr_env.") or not kw:
            continue  # the base ids and any other package's envs
        if kw.get("preset", NO_BACKLASH_PRESET) != preset or (kw.get("drift", "none") != "none") != drift:
            continue
        if load_robot(kw.get("robot")) == robot:
            return env_id
    return None


def score_policy(
    policy: Any,
    *,
    seeds: tuple[int, ...] = BENCHMARK_SEEDS,
    approaches: int = APPROACHES,
    backend: str | None = None,
) -> BenchmarkResult:
    """The protocol (module doc) for an :class:`~fourrrr.rl.policy.RLCompensator` ``policy``;
    ``backend``: the simulator (default the one it was trained on)."""
    from fourrrr.compensation.framed import FramedCompensator

    if isinstance(policy, FramedCompensator):
        raise InputError(
            "the benchmark's protocol reads with the paper's tracker in the base frame; a policy on a base "
            "calibrated with a lab's instrument is scored by train_rl.py's own evaluation (--instrument)"
        )
    if not seeds:
        raise InputError("seeds: at least one evaluation seed")
    task = policy_task(policy)
    rows = []
    for s in seeds:
        ev = evaluate_approaches(
            {"base": policy.base, "policy": policy},
            approaches=approaches,
            seed=int(s),
            preset=task["preset"],
            backend=backend or task["backend"],
            robot=task["robot"],
            robot_seed=task["robot_seed"],
            drift=task["drift"],
        )
        base = rms_stats(ev["base"]["true"])["pos_rms_um"]
        pol = rms_stats(ev["policy"]["true"])["pos_rms_um"]
        floor = task_floor(ev["base"])["pos_rms_um"]
        rows.append(
            {
                "seed": int(s),
                "base_um": base,
                "policy_um": pol,
                "floor_um": floor,
                "score": normalised_score(base, pol, floor),
            }
        )
    scores = np.array([r["score"] for r in rows])
    budget = (getattr(policy, "meta", {}) or {}).get("budget", {})
    n_points = len(ev["base"]["point"]) // approaches if approaches else 0
    return BenchmarkResult(
        env_id=task["env_id"],
        robot=task["robot"].name,
        score=float(scores.mean()),
        score_se=float(scores.std(ddof=1) / math.sqrt(len(scores))) if len(scores) > 1 else math.nan,
        base_um=float(np.mean([r["base_um"] for r in rows])),
        policy_um=float(np.mean([r["policy_um"] for r in rows])),
        floor_um=float(np.mean([r["floor_um"] for r in rows])),
        training_measurements=budget.get("measurements"),
        # base and policy; a drift run starts with a measured move home
        protocol_measurements=len(seeds) * 2 * (n_points * approaches * MOVES_PER_APPROACH + int(task["drift"])),
        seeds=tuple(int(s) for s in seeds),
        approaches=int(approaches),
        per_seed=rows,
        floor="oracle-tracking" if task["drift"] else "target-only",
    )


def _main(args: argparse.Namespace) -> int:
    from fourrrr.rl.policy_file import load_policy

    policy = load_policy(args.policy)
    task = policy_task(policy)
    if args.env is not None and args.env != task["env_id"]:
        raise InputError(f"--env {args.env}: {args.policy} is a policy of {task['env_id']} ({task['robot'].name})")
    result = score_policy(policy, seeds=tuple(args.seeds), approaches=args.approaches, backend=args.backend)
    print(result.text())
    if args.json:
        import json

        from fourrrr.io.files import atomic_write_text, check_output

        check_output(args.json, "benchmark figures", inputs=[args.policy])
        atomic_write_text(args.json, json.dumps(result.to_dict(), indent=1, allow_nan=False) + "\n")
        print(f"wrote {args.json}")
    return 0


def main(argv: list[str] | None = None) -> int:
    prog = "python -m fourrrr.rl.benchmark"
    parser = OneLineParser(prog=prog, description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--policy", required=True, help="an rl-policy file (train_rl.py's output)")
    parser.add_argument("--env", help="the policy's env id, a base id or a task (checked against its file)")
    parser.add_argument(
        "--seeds",
        nargs="+",
        type=counting_int(0, MAX_TRAINING_SEED),
        default=list(BENCHMARK_SEEDS),
        help="evaluation seeds",
    )
    parser.add_argument(
        "--approaches", type=counting_int(2, 10_000), default=APPROACHES, help="approaches of each held-out point"
    )
    parser.add_argument("--backend", choices=("pymunk", "analytic"), help="simulator (default: the policy's)")
    parser.add_argument("--json", help="also write the figures here (JSON)")
    return run_reporting_errors(prog, _main, parser.parse_args(argv))


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
