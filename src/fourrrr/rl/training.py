"""Training a policy in ``FourRRR-v0`` (the paper's robot) or ``PlanarRRR-v0`` (any other robot) on
top of a base compensator of that robot (:func:`train`)."""

from __future__ import annotations

import os
import sys
import time
from typing import Any

import numpy as np

from fourrrr.compensation import Compensator, load_compensator
from fourrrr.errors import InputError, MissingDependencyError
from fourrrr.model.description import DEFAULT_ROBOT
from fourrrr.rl.algos import algorithm_class, has_parameter, is_off_policy
from fourrrr.rl.config import ACTIVATIONS, CRITICS, ENV_ID, PLANAR_ENV_ID, RLTrainConfig

__all__ = ["make_env", "train"]


class _Progress:
    """An SB3 callback factory showing a tqdm bar over the env steps (measurements)."""

    @staticmethod
    def make(total: int, desc: str, disable: bool):
        from stable_baselines3.common.callbacks import BaseCallback
        from tqdm import tqdm

        class Bar(BaseCallback):
            def _on_training_start(self) -> None:
                self.bar = tqdm(
                    total=total,
                    desc=desc,
                    unit="meas",
                    file=sys.stderr,
                    disable=True if disable else None,
                    leave=False,
                    mininterval=1.0,
                )

            def _on_step(self) -> bool:
                self.bar.update(self.training_env.num_envs)
                rewards = (
                    [ep["r"] / ep["l"] for ep in list(self.model.ep_info_buffer)[-5:]]
                    if self.model.ep_info_buffer
                    else []
                )
                if rewards and self.n_calls % 500 == 0:
                    # mean reward per step of the last episodes
                    self.bar.set_postfix(reward=f"{np.mean(rewards):.3f}")
                return True

            def _on_training_end(self) -> None:
                self.bar.close()

        return Bar()


def make_env(base: Compensator, cfg: RLTrainConfig, seed: int):
    """The env on ``base`` with the config's options, counting measurements, Monitor-wrapped, seeded:
    ``FourRRR-v0`` for the paper's robot, else ``PlanarRRR-v0`` of ``cfg.robot``."""
    import gymnasium as gym
    from stable_baselines3.common.monitor import Monitor

    import fourrrr  # noqa: F401  registers FourRRR-v0 and PlanarRRR-v0 (by their entry-point strings)

    class CountMeasurements(gym.Wrapper):
        """Counts env steps and resets: each is one tracker measurement."""

        def __init__(self, env):
            super().__init__(env)
            self.measurement_counts = {"steps": 0, "resets": 0}

        def reset(self, **kwargs):
            self.measurement_counts["resets"] += 1
            return self.env.reset(**kwargs)

        def step(self, action):
            self.measurement_counts["steps"] += 1
            return self.env.step(action)

    extra: dict[str, Any] = {}
    if cfg.robot_seed is not None:  # a drawn robot: its own geometry and non-geometric errors
        from fourrrr.measure import simulated_cell

        extra["cell"] = simulated_cell(cfg.preset, cfg.backend, robot_seed=cfg.robot_seed, robot=cfg.robot)
    extra.update(cfg.instrument_options())  # a lab's instrument: the env reads with it, in its frame
    if cfg.robot == DEFAULT_ROBOT:
        env = gym.make(ENV_ID, base_compensator=base, **cfg.env_options(), **extra)
    else:
        env = gym.make(PLANAR_ENV_ID, robot=cfg.robot, base_compensator=base, **cfg.env_options(), **extra)
    env = Monitor(CountMeasurements(env))
    env.reset(seed=seed)
    env.action_space.seed(seed)
    return env


def _choices(names: tuple[str, ...]) -> str:
    return ", ".join(f"'{n}'" for n in names[:-1]) + f" or '{names[-1]}'"


def silent_logger() -> Any:
    """An SB3 logger with no outputs: SB3's default makes a folder SB3-<date> in the temp dir per run."""
    from stable_baselines3.common.logger import Logger

    return Logger(folder=None, output_formats=[])


def _checked(cfg: RLTrainConfig) -> tuple[Any, tuple[Any, Any] | None]:
    """The algorithm class of ``cfg`` and, for an error-model critic, its (algorithm, policy) classes;
    refuses (one line, before any env is built) settings that cannot train together."""
    algo = algorithm_class(cfg.algorithm)
    if cfg.critic not in CRITICS:
        raise InputError(f"critic must be {_choices(CRITICS)}, got {cfg.critic!r}")
    if cfg.activation not in ACTIVATIONS:
        raise InputError(f"activation must be {_choices(ACTIVATIONS)}, got {cfg.activation!r}")
    if cfg.hindsight_copies < 0:
        raise InputError(f"hindsight_copies must be >= 0, got {cfg.hindsight_copies}")
    off_policy = is_off_policy(algo)
    error_model = None
    if off_policy and cfg.critic != "mlp":
        from fourrrr.rl import parts

        error_model = parts.error_model_classes(algo)
        if error_model is None:
            raise InputError(
                f"critic={cfg.critic!r} needs a SAC or TD3 family algorithm, {cfg.algorithm} is "
                f"{algo.__name__}; use --critic mlp"
            )
    if off_policy and (cfg.critic != "mlp" or cfg.hindsight_copies > 0) and cfg.gamma != 0:
        # the error-model critic is a one-step reward model, and a twin's successor is the real one
        raise InputError(
            f"gamma must be 0 with critic={cfg.critic!r} or hindsight twins (got gamma={cfg.gamma}); "
            "use --critic mlp --hindsight-copies 0 for gamma > 0"
        )
    if cfg.tensorboard:
        try:
            import tensorboard  # noqa: F401
        except ImportError:
            raise MissingDependencyError(
                '--tensorboard needs the tensorboard package (pip install -e ".[tensorboard]")'
            ) from None
    return algo, error_model


def _off_policy_settings(
    cfg: RLTrainConfig, algo: Any, error_model: tuple[Any, Any] | None, env: Any, base: Compensator, kwargs: dict
) -> tuple[Any, Any]:
    """SAC / TD3: the replay and exploration settings into ``kwargs``; returns the (algorithm, policy)
    to build: the error-model critic's where ``cfg.critic`` asks for it, with the hindsight buffer."""
    from fourrrr.rl import hindsight

    policy: Any = "MlpPolicy"
    copies = cfg.hindsight_copies
    view = env.unwrapped.instrument_view  # a lab's instrument: the reward reads in its frame
    kwargs.update(
        batch_size=cfg.batch_size,
        learning_starts=min(cfg.learning_starts, cfg.total_timesteps),
        train_freq=cfg.train_freq,
        gradient_steps=cfg.gradient_steps,
        buffer_size=max(cfg.total_timesteps, 1) * (1 + copies),
    )
    if has_parameter(algo, "ent_coef"):  # SAC-like: entropy-regularised exploration
        kwargs["ent_coef"] = cfg.ent_coef if cfg.ent_coef.startswith("auto") else float(cfg.ent_coef)
    else:
        from stable_baselines3.common.noise import NormalActionNoise

        n = env.action_space.shape[0]  # one servo per chain
        kwargs["action_noise"] = NormalActionNoise(np.zeros(n), np.full(n, cfg.action_noise_std))
    if error_model is not None:
        policy = error_model[1]
        kwargs["policy_kwargs"]["reward_shape"] = cfg.reward_shape
        if cfg.critic == "error-model":
            algo = error_model[0]
    if copies or cfg.critic == "error-model":
        kwargs["replay_buffer_class"] = hindsight.HindsightReplayBuffer
        kwargs["replay_buffer_kwargs"] = {
            "hindsight": hindsight.Hindsight(
                base_command=env.unwrapped.base_commands,  # what the env commands (through a framed base's frame)
                reward_for=env.unwrapped.reward_for,
                normalise=env.unwrapped.spaces.normalise,
                action_scale_rad=cfg.action_scale_rad,
                copies=copies,
                error_for=env.unwrapped.reward_error if cfg.critic == "error-model" else None,
                sigma_mm=cfg.hindsight_sigma_um * 1e-3,
                phi_weight_mm_per_rad=env.unwrapped.spaces.orientation_weight_mm_per_rad,
                seed=cfg.seed,
                reward_frame=None if view is None else view.targets,
            )
        }
    return algo, policy


def _learn(model: Any, env: Any, cfg: RLTrainConfig, callback: Any = None) -> dict:
    """Run the training (``callback``: an SB3 callback beside the progress bar), then count what it
    cost: every step measures once; every reset moves the robot home and measures it too."""
    if not cfg.tensorboard:
        model.set_logger(silent_logger())
    bar = _Progress.make(cfg.total_timesteps, f"{cfg.algorithm} seed {cfg.seed}", not cfg.progress)
    bar.reward_scale_mm = cfg.reward_scale_mm
    t0 = time.perf_counter()
    model.learn(
        total_timesteps=cfg.total_timesteps,
        callback=bar if callback is None else [bar, callback],
        tb_log_name=f"{cfg.algorithm.lower()}_seed{cfg.seed}",
    )
    train_s = time.perf_counter() - t0
    counter = env.get_wrapper_attr("measurement_counts")
    steps, resets = counter["steps"], counter["resets"]
    buffer = getattr(model, "replay_buffer", None)
    relabelled = int(getattr(buffer, "relabelled", 0))
    # the buffer (and its hindsight helper, which holds the base and the env) is not part of a policy
    if hasattr(model, "replay_buffer_kwargs"):
        model.replay_buffer_kwargs = {}
    return {
        "steps": steps,
        "measurements": steps + resets,
        "resets": resets,
        "relabelled_transitions": relabelled,
        "train_s": train_s,
    }


def train(base_file: str | os.PathLike, cfg: RLTrainConfig, callback: Any = None) -> tuple[Any, Compensator, dict]:
    """Train a policy on top of the compensator in ``base_file``. Returns (SB3 model, base, info).

    info: ``measurements`` (env steps = tracker measurements used), ``train_s``. ``callback``: an SB3
    callback run beside the progress bar (the benchmark's checkpoints, ``fourrrr.rl.reference``).
    """
    import torch

    algo, error_model = _checked(cfg)
    base = load_compensator(base_file, robot=cfg.robot, instrument=cfg.instrument)
    threads = torch.get_num_threads()
    torch.set_num_threads(max(1, int(cfg.threads)))
    try:
        env = make_env(base, cfg, cfg.seed)
        kwargs: dict[str, Any] = dict(
            seed=cfg.seed,
            device="cpu",
            verbose=0,
            learning_rate=cfg.learning_rate,
            gamma=cfg.gamma,
            tensorboard_log=cfg.tensorboard or None,
            policy_kwargs={
                "net_arch": list(cfg.net_arch),
                "activation_fn": {"tanh": torch.nn.Tanh, "relu": torch.nn.ReLU}[cfg.activation],
            },
        )
        policy: Any = "MlpPolicy"
        if is_off_policy(algo):
            algo, policy = _off_policy_settings(cfg, algo, error_model, env, base, kwargs)
        else:  # on-policy (PPO): no replay buffer, no Q critic
            kwargs.update(n_steps=min(1024, max(64, cfg.total_timesteps)), batch_size=64)
        model = algo(policy, env, **kwargs)
        info = _learn(model, env, cfg, callback)
        env.close()
    finally:
        torch.set_num_threads(threads)
    return model, base, info
