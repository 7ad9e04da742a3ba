"""The stable-baselines3 parts of the policy learner: a critic shaped like the reward, a replay
buffer that relabels each measurement with other targets (hindsight), and SAC / TD3 whose critic
is fitted to the measured error vector the reward is a norm of.

Imported by :mod:`fourrrr.rl` only when a policy is trained or loaded (it imports SB3 and torch).

Why. The env's reward is one number per tracker measurement, and the base compensator's remaining
bias (≈ 6 µm) is about the size of the robot's own scatter (≈ 4.6 µm). Regressing a generic
Q(s, a) network on such rewards learns the bias too slowly to be useful within a 20,000-measurement
budget (measured: SAC with SB3's MLP critic, −6 … +6 %; the same critic fitted offline to 80,000
random-action rewards, −19 %). Three facts of the problem fix that, none of which is the answer:

- **Hindsight** (:class:`HindsightReplayBuffer`). The robot responds to the *command*; it does not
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
- **A critic shaped like the reward** (:class:`ErrorModelCritic`). The reward is minus a weighted
  norm of the pose error, and a joint correction of a few µrad moves the pose linearly. So each
  critic is ``Q(s, a) = -h(e(s) + G(s) a) - c(s)``: an MLP gives the pose error e (3, in reward
  units), its response to the action G (3 × n, n the robot's chains) and a noise offset c ≥ 0; h is ``|x, y| + |φ|``
  (``reward_shape="linear"``), its square, or ``|e|²`` (``"quadratic"``).
- **Fitted to the error vector** (:class:`ErrorModelSAC`, :class:`ErrorModelTD3`). The reward is
  a norm of the measured error vector (the env's ``reward_error``: HER's achieved goal against the
  desired one), so the critic's predicted error ``e + G a`` is regressed on that vector, for every
  measurement and twin, rather than its norm on the scalar reward; c then takes what the reward
  leaves. The actor maximises the mean of the critics (less SAC's entropy term). Measured (seed 0,
  20,000 measurements, quadratic reward): the same critic fitted to the scalar reward +3.7 %
  (ReLU) / +6.5 % (tanh), to the vector +23.7 % (tanh).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, cast

import numpy as np
import numpy.typing as npt
import torch as th
from stable_baselines3 import SAC, TD3
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.policies import BaseModel, BasePolicy
from stable_baselines3.common.preprocessing import get_action_dim
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor, create_mlp
from stable_baselines3.common.utils import polyak_update
from stable_baselines3.sac.policies import SACPolicy
from stable_baselines3.td3.policies import TD3Policy
from torch import nn

from fourrrr.errors import InputError
from fourrrr.rl.spaces import REWARD_SHAPES, spaces_of

FloatArray = npt.NDArray[np.float64]
ERROR_DIMS = 3  # x, y, phi of the pose error [-]


class ErrorModelCritic(BaseModel):
    """``n_critics`` critics ``Q(s, a) = -h(e(s) + G(s) a) - softplus(c(s))`` (module doc), a drop-in
    for SB3's ``ContinuousCritic`` (same constructor, ``forward`` and ``q1_forward``)."""

    def __init__(
        self,
        observation_space,
        action_space,
        net_arch: list[int],
        features_extractor,
        features_dim: int,
        activation_fn: type[nn.Module] = nn.ReLU,
        normalize_images: bool = True,
        n_critics: int = 2,
        share_features_extractor: bool = True,
        reward_shape: str = "linear",
    ):
        super().__init__(
            observation_space, action_space, features_extractor=features_extractor, normalize_images=normalize_images
        )
        if reward_shape not in REWARD_SHAPES:
            raise InputError(f"reward_shape must be one of {', '.join(REWARD_SHAPES)}, got {reward_shape!r}")
        self.action_dim = get_action_dim(action_space)
        self.reward_shape = reward_shape
        self.share_features_extractor = share_features_extractor
        self.n_critics = n_critics
        self.q_networks: list[nn.Sequential] = []
        n_out = ERROR_DIMS + ERROR_DIMS * self.action_dim + 1
        for idx in range(n_critics):
            q_net = nn.Sequential(*create_mlp(features_dim, n_out, net_arch, activation_fn))
            self.add_module(f"qf{idx}", q_net)
            self.q_networks.append(q_net)

    def _extractor(self) -> BaseFeaturesExtractor:
        if self.features_extractor is None:
            raise RuntimeError("the critic has no features extractor: SB3 builds it with the critic")
        return self.features_extractor

    def _split(
        self, q_net: nn.Sequential, features: th.Tensor, actions: th.Tensor, detach_offset: bool = False
    ) -> tuple[th.Tensor, th.Tensor]:
        """The predicted pose error e + G a (B, 3) [reward units] and the raw offset (B, 1);
        ``detach_offset``: the offset from the hidden layers' output detached (a loss on it then
        trains only its own output row)."""
        hidden = q_net[:-1](features)
        out = q_net[-1](hidden)
        e = out[:, :ERROR_DIMS]
        g = out[:, ERROR_DIMS : ERROR_DIMS * (1 + self.action_dim)].reshape(-1, ERROR_DIMS, self.action_dim)
        last = cast(nn.Linear, q_net[-1])
        offset = (
            nn.functional.linear(hidden.detach(), last.weight[-1:], last.bias[-1:]) if detach_offset else out[:, -1:]
        )
        return e + th.bmm(g, actions.unsqueeze(2)).squeeze(2), offset

    def q_of(self, err: th.Tensor, offset: th.Tensor) -> th.Tensor:
        """Q (B, 1) of a predicted error (B, 3) and raw offset (B, 1): the env's reward of that error."""
        if self.reward_shape == "quadratic":
            h = th.sum(err * err, dim=1)
        else:
            # the env's |e_xy| + |e_φ| (e is in reward units: the 112 mm/rad and the scale live in it)
            norm = th.sqrt(err[:, 0] ** 2 + err[:, 1] ** 2 + 1e-12) + th.abs(err[:, 2])
            h = norm * norm if self.reward_shape == "squared" else norm
        return -h.unsqueeze(1) - nn.functional.softplus(offset)

    def _q(self, q_net: nn.Sequential, features: th.Tensor, actions: th.Tensor) -> th.Tensor:
        return self.q_of(*self._split(q_net, features, actions))

    def errors(self, obs: th.Tensor, actions: th.Tensor) -> tuple[tuple[th.Tensor, th.Tensor], ...]:
        """Per critic, (predicted error (B, 3), raw offset (B, 1) on detached hidden features): what
        :class:`ErrorModelSAC` fits."""
        with th.set_grad_enabled(not self.share_features_extractor):
            features = self.extract_features(obs, self._extractor())
        return tuple(self._split(q_net, features, actions, detach_offset=True) for q_net in self.q_networks)

    def forward(self, obs: th.Tensor, actions: th.Tensor) -> tuple[th.Tensor, ...]:
        # as SB3's ContinuousCritic: a shared features extractor learns from the actor's loss only
        with th.set_grad_enabled(not self.share_features_extractor):
            features = self.extract_features(obs, self._extractor())
        return tuple(self._q(q_net, features, actions) for q_net in self.q_networks)

    def q1_forward(self, obs: th.Tensor, actions: th.Tensor) -> th.Tensor:
        with th.no_grad():
            features = self.extract_features(obs, self._extractor())
        return self._q(self.q_networks[0], features, actions)


if TYPE_CHECKING:  # what the mixins are mixed into (typing only: at run time they stay plain mixins)
    _PolicyBase = BasePolicy
    _AlgorithmBase = OffPolicyAlgorithm
else:
    _PolicyBase = _AlgorithmBase = object


class _ErrorModelCritics(_PolicyBase):
    """Mixin for an SB3 actor-critic policy: :class:`ErrorModelCritic` critics, and ``reward_shape``
    among the ``policy_kwargs`` (kept by ``save``/``load``)."""

    critic_kwargs: dict[str, Any]  # set by SACPolicy's / TD3Policy's __init__

    def __init__(self, *args: Any, reward_shape: str = "linear", **kwargs: Any):
        self.reward_shape = reward_shape  # read by make_critic, which the parent's __init__ calls
        super().__init__(*args, **kwargs)

    def make_critic(self, features_extractor: BaseFeaturesExtractor | None = None) -> ErrorModelCritic:
        kwargs = self._update_features_extractor(self.critic_kwargs, features_extractor)
        return ErrorModelCritic(**kwargs, reward_shape=self.reward_shape).to(self.device)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        return {**super()._get_constructor_parameters(), "reward_shape": self.reward_shape}


class ErrorModelSACPolicy(_ErrorModelCritics, SACPolicy):  # type: ignore[misc]  # make_critic: an ErrorModelCritic, not SB3's ContinuousCritic
    """SB3's SAC policy with :class:`ErrorModelCritic` critics; ``policy_kwargs`` takes ``reward_shape``."""


class ErrorModelTD3Policy(_ErrorModelCritics, TD3Policy):  # type: ignore[misc]  # make_critic: as above
    """SB3's TD3 policy with :class:`ErrorModelCritic` critics; ``policy_kwargs`` takes ``reward_shape``."""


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


# --- the learners ------------------------------------------------------------------------------


def _fit_critic(model: Any, replay: Any, errors: th.Tensor) -> float:
    """One critic step: each critic's predicted error regressed on the measured error vector (the
    achieved goal the reward is computed from); the offset c, a linear read-out of the *detached*
    hidden features, on the rest of the reward (the noise), so that Q stays the expected reward.
    Regressing c through the shared hidden layers would swamp the error's gradient with the
    heavy-tailed rewards' (measured, seed 0, batch 256: +10.7 % instead of +23.2 %)."""
    loss = th.zeros(())
    for err, offset in model.critic.errors(replay.observations, replay.actions):
        q = model.critic.q_of(err.detach(), offset)
        loss = loss + nn.functional.mse_loss(err, errors) + nn.functional.mse_loss(q, replay.rewards)
    model.critic.optimizer.zero_grad()
    loss.backward()
    model.critic.optimizer.step()
    return float(loss.item())


def _check_bandit(model: Any) -> None:
    """Refuse a setting the vector fit cannot serve."""
    name = type(model).__name__
    if model.gamma != 0:
        raise InputError(f"{name} fits a one-step error model: gamma must be 0, got {model.gamma}")
    if (
        not isinstance(model.critic, ErrorModelCritic)
        or not isinstance(model.replay_buffer, HindsightReplayBuffer)
        or model.replay_buffer.hindsight is None
        or model.replay_buffer.hindsight.error_for is None
    ):
        raise InputError(f"{name} needs an ErrorModel policy and a HindsightReplayBuffer whose Hindsight has error_for")
    env_shape = getattr(getattr(model.replay_buffer.hindsight.reward_for, "__self__", None), "reward_shape", None)
    if env_shape is not None and env_shape != model.critic.reward_shape:
        # the offset c is fitted to the env's rewards through the critic's h: the two must agree
        raise InputError(
            f"{name}: the critic's reward_shape {model.critic.reward_shape!r} is not the env's {env_shape!r}"
        )
    if model._vec_normalize_env is not None:
        raise InputError(f"{name} does not work with VecNormalize (the stored error vectors are not normalised)")


class _BanditSetup(_AlgorithmBase):
    """Mixin: run :func:`_check_bandit` when learning starts, before the first measurement (not at
    construction: ``load`` builds the model without the buffer's hindsight, which predicting
    does not need)."""

    def learn(self, *args: Any, **kwargs: Any):
        _check_bandit(self)
        return super().learn(*args, **kwargs)


class ErrorModelSAC(_BanditSetup, SAC):
    """SB3's SAC for ``gamma = 0`` whose critics are fitted to the measured error *vector*, not the
    scalar reward: each critic ``Q = -h(e(s) + G(s) a) - c(s)`` (:class:`ErrorModelCritic`) is the
    env's reward of a predicted pose error, and the prediction is regressed on the error the
    tracker measured (``Hindsight.error_for``, stored by :class:`HindsightReplayBuffer` for every
    row, twins included), the offset c on the rest of the reward. The actor maximises the *mean*
    of the critics less α log π (SAC takes their minimum, against the over-estimation of a
    bootstrapped target, which γ = 0 does not have); the entropy coefficient learns as in SAC.

    Why: the reward is a norm of that vector, so the vector carries all it says and more (its
    direction); at this noise level (6 µm of bias under 5 µm of scatter) regressing the norm
    learns the bias far more slowly (measured, seed 0: an offline fit of the same critic to 20,000
    random-action measurements and their twins, +4 % on the held-out test against +32 % for the
    vector fit; online, the default +24 % against +6.5 % fitted to the reward).
    It is HER's view of the reward as a function of the achieved goal, used for the critic's
    target. Needs ``policy=ErrorModelSACPolicy`` and the buffer with ``error_for``.
    """

    def train(self, gradient_steps: int, batch_size: int = 64) -> None:
        self.policy.set_training_mode(True)
        optimizers = [self.actor.optimizer, self.critic.optimizer]
        if self.ent_coef_optimizer is not None:
            optimizers += [self.ent_coef_optimizer]
        self._update_learning_rate(optimizers)
        ent_coefs, ent_coef_losses, actor_losses, critic_losses = [], [], [], []
        for _ in range(gradient_steps):
            replay, errors = cast(HindsightReplayBuffer, self.replay_buffer).sample_with_errors(
                batch_size, env=self._vec_normalize_env
            )
            if self.use_sde:
                self.actor.reset_noise()
            actions_pi, log_prob = self.actor.action_log_prob(replay.observations)
            log_prob = log_prob.reshape(-1, 1)
            if self.ent_coef_optimizer is not None and self.log_ent_coef is not None:
                ent_coef = th.exp(self.log_ent_coef.detach())
                ent_coef_loss = -(self.log_ent_coef * (log_prob + cast(float, self.target_entropy)).detach()).mean()
                ent_coef_losses.append(float(ent_coef_loss.item()))
                self.ent_coef_optimizer.zero_grad()
                ent_coef_loss.backward()
                self.ent_coef_optimizer.step()
            else:
                ent_coef = self.ent_coef_tensor
            ent_coefs.append(float(ent_coef.item()))
            critic_losses.append(_fit_critic(self, replay, errors))
            # the mean of the critics, not SAC's minimum: with gamma = 0 there is no bootstrapped
            # target to over-estimate, and the mean of the ensemble is the better error estimate
            q_pi = th.cat(self.critic(replay.observations, actions_pi), dim=1).mean(dim=1, keepdim=True)
            actor_loss = (ent_coef * log_prob - q_pi).mean()
            actor_losses.append(float(actor_loss.item()))
            self.actor.optimizer.zero_grad()
            actor_loss.backward()
            self.actor.optimizer.step()
        # γ = 0: the target critics are never read; kept equal so a saved model is consistent
        polyak_update(self.critic.parameters(), self.critic_target.parameters(), 1.0)
        self._n_updates += gradient_steps
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/ent_coef", np.mean(ent_coefs))
        if ent_coef_losses:
            self.logger.record("train/ent_coef_loss", np.mean(ent_coef_losses))
        self.logger.record("train/actor_loss", np.mean(actor_losses))
        self.logger.record("train/critic_loss", np.mean(critic_losses))


class ErrorModelTD3(_BanditSetup, TD3):
    """SB3's TD3 for ``gamma = 0`` with the critic fit of :class:`ErrorModelSAC` (the actor
    maximises the mean of the critics, not TD3's first one; delayed updates as in TD3). Needs
    ``policy=ErrorModelTD3Policy``."""

    def train(self, gradient_steps: int, batch_size: int = 100) -> None:
        self.policy.set_training_mode(True)
        self._update_learning_rate([self.actor.optimizer, self.critic.optimizer])
        actor_losses, critic_losses = [], []
        for _ in range(gradient_steps):
            self._n_updates += 1
            replay, errors = cast(HindsightReplayBuffer, self.replay_buffer).sample_with_errors(
                batch_size, env=self._vec_normalize_env
            )
            critic_losses.append(_fit_critic(self, replay, errors))
            if self._n_updates % self.policy_delay == 0:
                # the mean of the critics (ErrorModelSAC says why), not TD3's first critic
                actor_loss = -th.cat(self.critic(replay.observations, self.actor(replay.observations)), dim=1).mean()
                actor_losses.append(float(actor_loss.item()))
                self.actor.optimizer.zero_grad()
                actor_loss.backward()
                self.actor.optimizer.step()
                polyak_update(self.critic.parameters(), self.critic_target.parameters(), 1.0)
                polyak_update(self.actor.parameters(), self.actor_target.parameters(), 1.0)
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        if actor_losses:
            self.logger.record("train/actor_loss", np.mean(actor_losses))
        self.logger.record("train/critic_loss", np.mean(critic_losses))


def error_model_classes(cls: type) -> tuple[type, type] | None:
    """(the error-model algorithm, the policy with the reward-shaped critic) of a SAC or TD3 family
    class; None for any other algorithm (it trains with ``critic="mlp"`` only)."""
    if issubclass(cls, SAC):
        return ErrorModelSAC, ErrorModelSACPolicy
    if issubclass(cls, TD3):
        return ErrorModelTD3, ErrorModelTD3Policy
    return None
