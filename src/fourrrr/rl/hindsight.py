"""The replay buffer of the policy learner that relabels each measurement with other targets
(hindsight), and what it needs of the env (:class:`Hindsight`).

Imported by :mod:`fourrrr.rl.parts` and the trainer only when a policy is trained (it imports SB3).

**Hindsight** (:class:`HindsightReplayBuffer`). The robot responds to the *command*; it does not
know what target the command was meant for. A measurement of the pose ``m`` reached by command
``c`` is therefore also a measurement of the reward ``c`` would have earned for any other target
``g``: that of ``m`` against ``g``, with the action that gives ``c`` from ``g``'s base command,
``a' = (c - base(g)) / action_scale``. Each stored transition gets ``copies`` relabelled twins,
``g = t + δ`` about the transition's own target t, δ ~ N(0, σ) (σ in x, y; σ / w in φ, w the
robot's orientation weight, 112 mm for the paper's), whose rewards come from the env's own
``reward_for`` (``FourRRR-v0``, ``PlanarRRR-v0``). Each twin
is exact, not modelled: the same command, the same measured pose, the base's real command for
``g``. They cost no measurement. The twin targets are drawn about t, not about the measured pose
m: targets drawn about m would depend on this move's noise and over-represent the moves that
happened to land near their target, shrinking the error the critic sees by σ² / (σ² + s²)
(s: the scatter; HER's bias on noisy systems).
This is HER's goal relabelling (Andrychowicz et al., NeurIPS 2017) for an action that is a
correction *relative to* a goal-dependent base command, which SB3's ``HerReplayBuffer`` (it keeps
the action as stored) cannot do. Twins whose action would leave [-1, 1] are dropped.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt
import torch as th
from stable_baselines3.common.buffers import ReplayBuffer

from fourrrr.errors import InputError
from fourrrr.rl.spaces import spaces_of

FloatArray = npt.NDArray[np.float64]
ERROR_DIMS = 3  # x, y, phi of the pose error [-]


@dataclass
class Hindsight:
    """What :class:`HindsightReplayBuffer` needs to relabel a measurement with other targets.

    ``base_command``: the base compensator's commands (n, n_chains) [rad] for targets (n, 3);
    ``reward_for(measured (k, 3), targets (k, 3), info) -> (k,)``: the env's reward;
    ``normalise(targets (n, 3), previous (n, 3), base_cmds (n, n_chains)) -> (n, 6 + n_chains)``: the
    env's observation; ``phi_weight_mm_per_rad``: the env's orientation weight (default the paper
    robot's, 112 mm/rad);
    ``error_for(measured (k, 3), targets (k, 3)) -> (k, 3)``: the env's ``reward_error``, the error
    vector the reward is a norm of, stored beside every row for :class:`ErrorModelSAC` (None: not stored).
    ``copies = 0``: no twins (only the error vectors are stored).
    ``reward_frame(targets (n, 3)) -> (n, 3)``: where the env's reward reads base-frame targets (a lab's
    instrument: its frame, ``env.instrument_view.targets``; the steps' infos then carry the base-frame
    ``base_target_pose`` and ``base_previous_target_pose`` the policy observes); None: the base frame.
    """

    base_command: Callable[[FloatArray], FloatArray]
    reward_for: Callable[[FloatArray, FloatArray, dict], FloatArray]
    normalise: Callable[[FloatArray, FloatArray, FloatArray], npt.NDArray[np.float32]]
    action_scale_rad: float
    error_for: Callable[[FloatArray, FloatArray], FloatArray] | None = None
    copies: int = 4
    sigma_mm: float = 0.015
    phi_weight_mm_per_rad: float = spaces_of().orientation_weight_mm_per_rad  # phi spread = sigma / this [mm/rad]
    seed: int = 0
    batch: int = 256  # measurements relabelled per base_command call (one call per step would cost ~15 ms)
    reward_frame: Callable[[FloatArray], FloatArray] | None = None

    def __post_init__(self) -> None:
        if self.copies < 0:
            raise InputError(f"hindsight copies must be >= 0, got {self.copies}")
        if not self.sigma_mm > 0:
            raise InputError(f"hindsight sigma must be > 0 mm, got {self.sigma_mm}")
        self.rng = np.random.default_rng([self.seed, 7])


class HindsightReplayBuffer(ReplayBuffer):
    """SB3's ``ReplayBuffer`` that also stores ``hindsight.copies`` relabelled twins of every
    transition (module doc). Twins are made ``hindsight.batch`` measurements at a time, so the
    newest few hundred measurements wait for theirs. ``relabelled`` and ``dropped`` count them.

    A twin keeps the real transition's successor and ``done``: exact for ``gamma = 0`` (the RL
    study's setting, a contextual bandit); with ``gamma > 0`` the successor's previous-target slot
    is the original target, ~15 µm from the twin's.

    Needs each step's info keys ``previous_target_pose``, ``alpha_cmd_rad`` and ``measured_pose``
    (``FourRRR-v0`` provides them); an env with ``observe_error`` also gives ``error_slots``, the
    reading the step observed, which its twins observe too. Without ``hindsight`` it is a plain ``ReplayBuffer`` (what a
    loaded model gets: the buffer is not part of a saved policy).
    """

    def __init__(self, *args: Any, hindsight: Hindsight | None = None, **kwargs: Any):
        super().__init__(*args, **kwargs)
        if hindsight is not None and self.n_envs != 1:
            # twins are added one row at a time, which SB3's buffer takes only from a single env
            raise InputError(f"HindsightReplayBuffer relabels a single env's transitions, got n_envs={self.n_envs}")
        if hindsight is not None and self.optimize_memory_usage:
            # that mode keeps each next observation in the following slot, which a twin would overwrite
            raise InputError("HindsightReplayBuffer does not work with optimize_memory_usage=True")
        self.hindsight = hindsight
        # the error vector (reward units) each row's reward is a norm of, where hindsight.error_for is given
        stores_errors = hindsight is not None and hindsight.error_for is not None
        self.errors = np.zeros((self.buffer_size if stores_errors else 0, self.n_envs, ERROR_DIMS), dtype=np.float32)
        self._pending: list[tuple[Any, ...]] = []
        self.relabelled = 0
        self.dropped = 0

    def add(self, obs, next_obs, action, reward, done, infos: list[dict[str, Any]]) -> None:
        super().add(obs, next_obs, action, reward, done, infos)
        if self.hindsight is None:
            return
        if self.hindsight.error_for is not None:
            self.errors[(self.pos - 1) % self.buffer_size, 0] = self.hindsight.error_for(
                np.asarray(infos[0]["measured_pose"]), np.asarray(infos[0]["target_pose"])
            )
        if self.hindsight.copies == 0:
            return
        for j, info in enumerate(infos):
            self._pending.append((np.array(next_obs[j]), np.array(done[j]), info))
        if len(self._pending) >= self.hindsight.batch:
            self.flush()

    def flush(self) -> None:
        """Relabel the pending measurements now."""
        h, pending = self.hindsight, self._pending
        if h is None or not pending:
            return
        self._pending = []
        n, k = len(pending), h.copies

        def column(key: str) -> FloatArray:
            return np.array([info[key] for _, _, info in pending], dtype=np.float64)

        framed = h.reward_frame is not None  # the observed poses are the base frame's, the reward's another
        prev = column("base_previous_target_pose" if framed else "previous_target_pose")
        target = column("base_target_pose" if framed else "target_pose")
        cmd, measured = column("alpha_cmd_rad"), column("measured_pose")
        scale = np.array([1.0, 1.0, 1.0 / h.phi_weight_mm_per_rad]) * h.sigma_mm
        targets = target[:, None, :] + h.rng.normal(0.0, 1.0, (n, k, 3)) * scale
        base = np.asarray(h.base_command(targets.reshape(-1, 3)), dtype=np.float64).reshape(n, k, cmd.shape[1])
        actions = (cmd[:, None, :] - base) / h.action_scale_rad
        keep = np.all(np.abs(actions) <= 1.0, axis=2)
        obs = h.normalise(targets, np.repeat(prev[:, None, :], k, axis=1), base)
        if "error_slots" in pending[0][2]:  # an env that observes the last reading: the twin saw the same
            slots = np.repeat(column("error_slots")[:, None, :], k, axis=1).astype(np.float32)
            obs = np.concatenate([obs, slots], axis=2)
        if h.reward_frame is not None:  # the twins' targets where the reward reads them
            targets = h.reward_frame(targets.reshape(-1, 3)).reshape(n, k, 3)
        for i in range(n):
            rows = np.flatnonzero(keep[i])
            if rows.size == 0:
                continue
            next_obs, done, info = pending[i]
            rewards = np.asarray(h.reward_for(measured[i][None, :], targets[i, rows], info), dtype=np.float64)
            # a twin ends its episode as the real step did (a time limit is not a termination)
            twin_info = [{"TimeLimit.truncated": bool(info.get("TimeLimit.truncated", False))}]
            errors = None if h.error_for is None else np.asarray(h.error_for(measured[i][None, :], targets[i, rows]))
            for j, (r, row) in enumerate(zip(rewards.reshape(-1), rows, strict=False)):
                super().add(
                    obs[i, row][None],
                    next_obs[None],
                    actions[i, row][None].astype(np.float32),
                    np.array([r], dtype=np.float32),
                    done.reshape(1),
                    twin_info,
                )
                if errors is not None:
                    self.errors[(self.pos - 1) % self.buffer_size, 0] = errors[j]
        self.relabelled += int(keep.sum())
        self.dropped += int(keep.size - keep.sum())

    def sample_with_errors(self, batch_size: int, env=None) -> tuple[Any, th.Tensor]:
        """A minibatch as ``sample`` gives it, and its rows' error vectors (batch, 3) [reward units]."""
        upper = self.buffer_size if self.full else self.pos
        inds = np.random.randint(0, upper, size=batch_size)
        return self._get_samples(inds, env=env), self.to_torch(self.errors[inds, 0])
