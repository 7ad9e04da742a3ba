"""The stable-baselines3 parts of the policy learner: a critic shaped like the reward, and SAC / TD3
whose critic is fitted to the measured error vector the reward is a norm of, on the replay buffer
of :mod:`fourrrr.rl.hindsight`, which relabels each measurement with other targets.

Imported by :mod:`fourrrr.rl` only when a policy is trained or loaded (it imports SB3 and torch).

Why. The env's reward is one number per tracker measurement, and the base compensator's remaining
bias (≈ 6 µm) is about the size of the robot's own scatter (≈ 4.6 µm). Regressing a generic
Q(s, a) network on such rewards learns the bias too slowly to be useful within a 20,000-measurement
budget (measured: SAC with SB3's MLP critic, −6 … +6 %; the same critic fitted offline to 80,000
random-action rewards, −19 %). Three facts of the problem fix that, none of which is the answer:

- **Hindsight** (:mod:`fourrrr.rl.hindsight`): each measurement is stored again relabelled with
  other targets near its own, exact twins that cost no measurement.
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

from typing import TYPE_CHECKING, Any, cast

import numpy as np
import numpy.typing as npt
import torch as th
from stable_baselines3 import SAC, TD3
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.policies import BaseModel, BasePolicy
from stable_baselines3.common.preprocessing import get_action_dim
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor, create_mlp
from stable_baselines3.common.utils import polyak_update
from stable_baselines3.sac.policies import SACPolicy
from stable_baselines3.td3.policies import TD3Policy
from torch import nn

from fourrrr.errors import InputError
from fourrrr.rl.hindsight import ERROR_DIMS, HindsightReplayBuffer
from fourrrr.rl.spaces import REWARD_SHAPES

FloatArray = npt.NDArray[np.float64]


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
