"""The stable-baselines3 parts of the policy learner: a critic shaped like the reward, and a replay
buffer that relabels each measurement with other targets (hindsight).

Imported by :mod:`fourrrr.rl` only when a policy is trained or loaded (it imports SB3 and torch).

Why. The env's reward is one number per tracker measurement, and the base compensator's remaining
bias (≈ 6 µm) is about the size of the robot's own scatter (≈ 4.6 µm). Regressing a generic
Q(s, a) network on such rewards learns the bias too slowly to be useful within a 20,000-measurement
budget (measured: SAC with SB3's MLP critic, −6 … +6 %; the same critic fitted offline to 80,000
random-action rewards, −19 %). Two facts of the problem fix that, neither of which is the answer:

- **Hindsight** (:class:`HindsightReplayBuffer`). The robot responds to the *command*; it does not
  know what target the command was meant for. A measurement of the pose ``m`` reached by command
  ``c`` is therefore also a measurement of the reward ``c`` would have earned for any other target
  ``g``: that of ``m`` against ``g``, with the action that gives ``c`` from ``g``'s base command,
  ``a' = (c - base(g)) / action_scale``. Each stored transition gets ``copies`` relabelled twins,
  ``g = t + δ`` about the transition's own target t, δ ~ N(0, σ) (σ in x, y; σ / 112 mm in φ),
  whose rewards come from the env's own :meth:`~fourrrr_env.env.FourRRREnv.reward_for`. Each twin
  is exact, not modelled: the same command, the same measured pose, the base's real command for
  ``g``. They cost no measurement. The twin targets are drawn about t, not about the measured pose
  m: targets drawn about m would depend on this move's noise and over-represent the moves that
  happened to land near their target, shrinking the error the critic sees by σ² / (σ² + s²)
  (s: the scatter; HER's bias on noisy systems).
  This is HER's goal relabelling (Andrychowicz et al., NeurIPS 2017) for an action that is a
  correction *relative to* a goal-dependent base command, which SB3's ``HerReplayBuffer`` (it keeps
  the action as stored) cannot do. Twins whose action would leave [-1, 1] are dropped.
- **A critic shaped like the reward** (:class:`ErrorModelCritic`). The reward is minus a weighted
  norm of the pose error, and a joint correction of a few µrad moves the pose linearly. So each
  critic is ``Q(s, a) = -h(e(s) + G(s) a) - c(s)``: an MLP gives the pose error e (3, in reward
  units), its response to the action G (3 × 4) and a noise offset c ≥ 0; h is ``|x, y| + |φ|``
  (``reward_shape="linear"``) or its square. The critic learns the error and its response from the
  rewards; the actor (SAC's, unchanged) learns to cancel it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

import numpy as np
import numpy.typing as npt
import torch as th
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.policies import BaseModel
from stable_baselines3.common.preprocessing import get_action_dim
from stable_baselines3.common.torch_layers import create_mlp
from stable_baselines3.sac.policies import SACPolicy
from stable_baselines3.td3.policies import TD3Policy
from torch import nn

from fourrrr.geometry import N_CHAINS
from fourrrr_env.env import ORIENTATION_WEIGHT_MM_PER_RAD, REWARD_SHAPES

FloatArray = npt.NDArray[np.float64]
ERROR_DIMS = 3  # x, y, phi of the pose error [-]


class ErrorModelCritic(BaseModel):
    """``n_critics`` critics ``Q(s, a) = -h(e(s) + G(s) a) - softplus(c(s))`` (module doc), a drop-in
    for SB3's ``ContinuousCritic`` (same constructor, ``forward`` and ``q1_forward``)."""

    def __init__(self, observation_space, action_space, net_arch: list[int], features_extractor, features_dim: int,
                 activation_fn: type[nn.Module] = nn.ReLU, normalize_images: bool = True, n_critics: int = 2,
                 share_features_extractor: bool = True, reward_shape: str = "linear"):
        super().__init__(observation_space, action_space, features_extractor=features_extractor,
                         normalize_images=normalize_images)
        if reward_shape not in REWARD_SHAPES:
            raise ValueError(f"reward_shape must be one of {', '.join(REWARD_SHAPES)}, got {reward_shape!r}")
        self.action_dim = get_action_dim(action_space)
        self.reward_shape = reward_shape
        self.share_features_extractor = share_features_extractor
        self.n_critics = n_critics
        self.q_networks: list[nn.Module] = []
        n_out = ERROR_DIMS + ERROR_DIMS * self.action_dim + 1
        for idx in range(n_critics):
            q_net = nn.Sequential(*create_mlp(features_dim, n_out, net_arch, activation_fn))
            self.add_module(f"qf{idx}", q_net)
            self.q_networks.append(q_net)

    def _q(self, q_net: nn.Module, features: th.Tensor, actions: th.Tensor) -> th.Tensor:
        out = q_net(features)
        e = out[:, :ERROR_DIMS]
        g = out[:, ERROR_DIMS:ERROR_DIMS * (1 + self.action_dim)].reshape(-1, ERROR_DIMS, self.action_dim)
        err = e + th.bmm(g, actions.unsqueeze(2)).squeeze(2)
        # the env's weighted norm |δxy| + 112 |δφ|: the 112 and the reward scale live in e and G's units
        norm = th.sqrt(err[:, 0] ** 2 + err[:, 1] ** 2 + 1e-12) + th.abs(err[:, 2])
        h = norm * norm if self.reward_shape == "squared" else norm
        return -h.unsqueeze(1) - nn.functional.softplus(out[:, -1:])

    def forward(self, obs: th.Tensor, actions: th.Tensor) -> tuple[th.Tensor, ...]:
        # as SB3's ContinuousCritic: a shared features extractor learns from the actor's loss only
        with th.set_grad_enabled(not self.share_features_extractor):
            features = self.extract_features(obs, self.features_extractor)
        return tuple(self._q(q_net, features, actions) for q_net in self.q_networks)

    def q1_forward(self, obs: th.Tensor, actions: th.Tensor) -> th.Tensor:
        with th.no_grad():
            features = self.extract_features(obs, self.features_extractor)
        return self._q(self.q_networks[0], features, actions)


class _ErrorModelCritics:
    """Mixin for an SB3 actor-critic policy: :class:`ErrorModelCritic` critics, and ``reward_shape``
    among the ``policy_kwargs`` (kept by ``save``/``load``)."""

    def __init__(self, *args: Any, reward_shape: str = "linear", **kwargs: Any):
        self.reward_shape = reward_shape  # read by make_critic, which the parent's __init__ calls
        super().__init__(*args, **kwargs)

    def make_critic(self, features_extractor=None) -> ErrorModelCritic:
        kwargs = self._update_features_extractor(self.critic_kwargs, features_extractor)
        return ErrorModelCritic(**kwargs, reward_shape=self.reward_shape).to(self.device)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        return {**super()._get_constructor_parameters(), "reward_shape": self.reward_shape}


class ErrorModelSACPolicy(_ErrorModelCritics, SACPolicy):
    """SB3's SAC policy with :class:`ErrorModelCritic` critics; ``policy_kwargs`` takes ``reward_shape``."""


class ErrorModelTD3Policy(_ErrorModelCritics, TD3Policy):
    """SB3's TD3 policy with :class:`ErrorModelCritic` critics; ``policy_kwargs`` takes ``reward_shape``."""


@dataclass
class Hindsight:
    """What :class:`HindsightReplayBuffer` needs to relabel a measurement with other targets.

    ``base_command``: the base compensator's commands (n, 4) [rad] for targets (n, 3);
    ``reward_for(measured (k, 3), targets (k, 3), info) -> (k,)``: the env's reward;
    ``normalise(targets (n, 3), previous (n, 3), base_cmds (n, 4)) -> (n, 10)``: the env's observation.
    """

    base_command: Callable[[FloatArray], FloatArray]
    reward_for: Callable[[FloatArray, FloatArray, dict], FloatArray]
    normalise: Callable[[FloatArray, FloatArray, FloatArray], npt.NDArray[np.float32]]
    action_scale_rad: float
    copies: int = 4
    sigma_mm: float = 0.015
    phi_weight_mm_per_rad: float = ORIENTATION_WEIGHT_MM_PER_RAD  # phi spread = sigma / this [mm/rad]
    seed: int = 0
    batch: int = 256  # measurements relabelled per base_command call (one call per step would cost ~15 ms)

    def __post_init__(self) -> None:
        if self.copies < 1:
            raise ValueError(f"hindsight copies must be >= 1, got {self.copies}")
        if not self.sigma_mm > 0:
            raise ValueError(f"hindsight sigma must be > 0 mm, got {self.sigma_mm}")
        self.rng = np.random.default_rng([self.seed, 7])


class HindsightReplayBuffer(ReplayBuffer):
    """SB3's ``ReplayBuffer`` that also stores ``hindsight.copies`` relabelled twins of every
    transition (module doc). Twins are made ``hindsight.batch`` measurements at a time, so the
    newest few hundred measurements wait for theirs. ``relabelled`` and ``dropped`` count them.

    A twin keeps the real transition's successor and ``done``: exact for ``gamma = 0`` (the RL
    study's setting, a contextual bandit); with ``gamma > 0`` the successor's previous-target slot
    is the original target, ~15 µm from the twin's.

    Needs each step's info keys ``previous_target_pose``, ``alpha_cmd_rad`` and ``measured_pose``
    (``FourRRR-v0`` provides them). Without ``hindsight`` it is a plain ``ReplayBuffer`` (what a
    loaded model gets: the buffer is not part of a saved policy).
    """

    def __init__(self, *args: Any, hindsight: Hindsight | None = None, **kwargs: Any):
        super().__init__(*args, **kwargs)
        if hindsight is not None and self.n_envs != 1:
            # twins are added one row at a time, which SB3's buffer takes only from a single env
            raise ValueError(f"HindsightReplayBuffer relabels a single env's transitions, got n_envs={self.n_envs}")
        if hindsight is not None and self.optimize_memory_usage:
            # that mode keeps each next observation in the following slot, which a twin would overwrite
            raise ValueError("HindsightReplayBuffer does not work with optimize_memory_usage=True")
        self.hindsight = hindsight
        self._pending: list[tuple[Any, ...]] = []
        self.relabelled = 0
        self.dropped = 0

    def add(self, obs, next_obs, action, reward, done, infos: list[dict[str, Any]]) -> None:
        super().add(obs, next_obs, action, reward, done, infos)
        if self.hindsight is None:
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

        prev, target = column("previous_target_pose"), column("target_pose")
        cmd, measured = column("alpha_cmd_rad"), column("measured_pose")
        scale = np.array([1.0, 1.0, 1.0 / h.phi_weight_mm_per_rad]) * h.sigma_mm
        targets = target[:, None, :] + h.rng.normal(0.0, 1.0, (n, k, 3)) * scale
        base = np.asarray(h.base_command(targets.reshape(-1, 3)), dtype=np.float64).reshape(n, k, N_CHAINS)
        actions = (cmd[:, None, :] - base) / h.action_scale_rad
        keep = np.all(np.abs(actions) <= 1.0, axis=2)
        obs = h.normalise(targets, np.repeat(prev[:, None, :], k, axis=1), base)
        for i in range(n):
            rows = np.flatnonzero(keep[i])
            if rows.size == 0:
                continue
            next_obs, done, info = pending[i]
            rewards = np.asarray(h.reward_for(measured[i][None, :], targets[i, rows], info), dtype=np.float64)
            # a twin ends its episode as the real step did (a time limit is not a termination)
            twin_info = [{"TimeLimit.truncated": bool(info.get("TimeLimit.truncated", False))}]
            for r, row in zip(rewards.reshape(-1), rows):
                super().add(obs[i, row][None], next_obs[None], actions[i, row][None].astype(np.float32),
                            np.array([r], dtype=np.float32), done.reshape(1), twin_info)
        self.relabelled += int(keep.sum())
        self.dropped += int(keep.size - keep.sum())
