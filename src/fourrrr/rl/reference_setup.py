"""The reference runs' protocol (:mod:`fourrrr.rl.reference`): the tasks, seeds, measurement budgets
and simulator, the methods (:data:`RL_METHODS`, :data:`SUPERVISED_METHODS`, :data:`GEOMETRIC_METHODS`;
:func:`method_kind`), what a task is (:class:`Task`) with its base compensator (:func:`task_base`), and
how a method is scored (:func:`score_compensators`).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

from fourrrr.errors import InputError
from fourrrr.model.description import RobotDescription, load_robot
from fourrrr.rl.benchmark import normalised_score
from fourrrr.rl.config import ENV_ID, RLTrainConfig
from fourrrr.rl.evaluation import evaluate_approaches, rms_stats, task_floor
from fourrrr.rl.geometric import VARIANTS
from fourrrr.rl.supervised import INPUTS
from fourrrr.robots import NO_BACKLASH_PRESET

REFERENCE_BUDGETS = (1000, 2000, 5000, 10000, 20000)  # measurements at which every method is scored [-]
REFERENCE_SEEDS = (0, 1, 2)
REFERENCE_TASKS = (ENV_ID, "FourRRR-Backlash-v0", "FourRRR-Drift-v0", "ThreeRRR-v0")
REFERENCE_BACKEND = "analytic"  # the simulator of the reference runs: the same physics as pymunk's, 3x faster
MAX_BUDGET = 10**7  # measurements [-]
#: The RL methods: name -> the :class:`~fourrrr.rl.config.RLSettings` it changes ("SAC (ours)": ``train_rl.py``'s
#: error-model critic and hindsight twins, learning from measurement 256 so that the 1,000 and 2,000
#: budgets see a trained policy, not its random warm-up). Every method trains in
#: the project's RL env options (action scale 3e-4 rad, reward -1 per 10 µm, quadratic, 50-step
#: episodes); "SB3 defaults" are SB3's algorithm hyperparameters (TD3: rl-zoo's 0.1 action noise, SB3 has
#: none; PPO: n_steps 1024, batch 64, as ``train_rl.py`` runs it).
RL_METHODS: dict[str, dict[str, Any]] = {
    "SAC (ours)": {"learning_starts": 256},  # train_rl.py's tuned SAC, its random warm-up cut from 2,000 to 256
    "SAC (SB3 defaults)": {
        "critic": "mlp",
        "hindsight_copies": 0,
        "activation": "relu",
        "net_arch": (256, 256),
        "learning_rate": 3e-4,
        "learning_starts": 100,
        "gradient_steps": 1,
        "ent_coef": "auto",
        "gamma": 0.99,
    },
    "TD3 (SB3 defaults)": {
        "algorithm": "TD3",
        "critic": "mlp",
        "hindsight_copies": 0,
        "activation": "relu",
        "net_arch": (400, 300),
        "learning_rate": 1e-3,
        "learning_starts": 100,
        "gradient_steps": 1,
        "action_noise_std": 0.1,
        "gamma": 0.99,
    },
    "PPO (SB3 defaults)": {"algorithm": "PPO", "activation": "tanh", "learning_rate": 3e-4, "gamma": 0.99},
}
SUPERVISED_METHODS = tuple(f"supervised, {name}" for name in INPUTS)
#: The model-based methods of ours (:mod:`fourrrr.rl.geometric`): not RL, the mark an RL method of a task
#: can be held to; the tracking one reads the last measured error.
GEOMETRIC_METHODS = tuple(f"geometric, {name} (ours)" for name in VARIANTS)
#: The methods that read the last measured error, which only a drift task observes.
FEEDBACK_METHODS = ("supervised, feedback", "geometric, tracking (ours)")


def method_kind(method: str) -> str:
    """``"supervised"``, ``"model-based"`` or ``"RL"``: which kind of method ``method`` is."""
    if method in SUPERVISED_METHODS:
        return "supervised"
    return "model-based" if method in GEOMETRIC_METHODS else "RL"


@dataclass(frozen=True)
class Task:
    """A registered env id and what it is: its preset, robot and whether its robot drifts (and the
    last reading is observed), from the registry's options."""

    env_id: str
    preset: str
    robot: RobotDescription
    drift: bool = False

    @classmethod
    def of(cls, env_id: str) -> Task:
        import gymnasium as gym

        import fourrrr  # noqa: F401  (registers the envs and their tasks)

        if env_id not in gym.registry or not env_id.endswith("-v0") or "RRR" not in env_id:
            raise InputError(f"--tasks {env_id!r}: not a registered fourrrr task (e.g. {', '.join(REFERENCE_TASKS)})")
        kwargs = dict(gym.spec(env_id).kwargs)
        drift = kwargs.get("drift", "none") != "none"
        if drift != bool(kwargs.get("observe_error", False)):  # RLSettings.drift sets both
            raise InputError(
                f"--tasks {env_id!r}: a task whose robot drifts must observe the last reading, and only it"
            )
        return cls(env_id, str(kwargs.get("preset", NO_BACKLASH_PRESET)), load_robot(kwargs.get("robot")), drift)

    def methods(self, methods: tuple[str, ...]) -> list[str]:
        """Those of ``methods`` that apply: the feedback methods read what only a drift task observes."""
        return [m for m in methods if m not in FEEDBACK_METHODS or self.drift]


def task_base(task: Task) -> str:
    """The base compensator file of ``task``: the shipped structured model of its robot
    (:data:`fourrrr.io.shipped.SHIPPED_RESIDUALS`: the paper's 4RRR's, and the 3RRR's that
    ``python training/train_residual.py --robot 3rrr-120 --preset paper-no-backlash`` trains); a robot
    without one is refused."""
    from fourrrr.io.shipped import SHIPPED_RESIDUALS, model_or_shipped

    if task.robot.name not in SHIPPED_RESIDUALS:
        raise InputError(
            f"--tasks {task.env_id}: no shipped model of robot {task.robot.name!r} to be the base "
            f"(shipped: {', '.join(SHIPPED_RESIDUALS)})"
        )
    base = model_or_shipped(SHIPPED_RESIDUALS[task.robot.name])
    from fourrrr.compensation import recorded_robot

    if recorded_robot(base) != task.robot:
        raise InputError(f"--tasks {task.env_id}: the shipped {base.name} is a model of another robot than its task's")
    return str(base)


def task_config(task: Task, method: str, seed: int, timesteps: int) -> RLTrainConfig:
    """The RL training configuration of ``method`` on ``task`` (its settings over the project's)."""
    return replace(
        RLTrainConfig(robot=task.robot, progress=False),
        **RL_METHODS[method],
        preset=task.preset,
        backend=REFERENCE_BACKEND,
        seed=int(seed),
        total_timesteps=int(timesteps),
        drift=task.drift,
    )


def score_compensators(comps: dict[str, Any], task: Task, seed: int) -> dict[str, dict[str, float]]:
    """Each compensator of ``comps`` (with ``"base"``) on the protocol at evaluation seed ``seed``; the floor
    of a drift task is the oracle's (it knows what the drift did), else the target-only floor."""
    ev = evaluate_approaches(
        comps, seed=int(seed), preset=task.preset, backend=REFERENCE_BACKEND, robot=task.robot, drift=task.drift
    )
    base = rms_stats(ev["base"]["true"])["pos_rms_um"]
    floor = task_floor(ev["base"])["pos_rms_um"]
    out = {}
    for name, e in ev.items():
        if name != "base":
            um = rms_stats(e["true"])["pos_rms_um"]
            out[name] = {"base_um": base, "um": um, "floor_um": floor, "score": normalised_score(base, um, floor)}
    return out
