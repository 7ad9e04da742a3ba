#!/usr/bin/env python
"""PPO on the vector env, in one file as CleanRL writes its algorithms (``ppo_continuous_action.py``):
N robots of ``FourRRR-v0`` (``gym.make_vec(..., vectorization_mode="vector_entry_point")``, the analytic
robots batched) learn a joint correction on top of the shipped residual model.

    python examples/ppo_vector.py                                   # 64 robots, 20,480 measurements
    python examples/ppo_vector.py --total-timesteps 512 --num-envs 16 --num-steps 16 --json out.json

Each env step is one tracker measurement of one robot, so ``total_timesteps`` is the measurement budget.
The task is a contextual bandit (a move's error depends on that move alone), hence ``gamma = 0`` by
default: the advantage is the reward less the critic's value of the observation. Every step is a real
transition: the vector env autoresets in ``SAME_STEP`` mode, and a truncation ends the (one-step) return.
At the end the deterministic policy (the action mean) and the zero correction (the base alone) are
evaluated on the same seeded episodes; both true mean |δxy| are printed and, with ``--json``, written.
Seeded: the same arguments give the same numbers, bit for bit (torch on the CPU, one thread).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import tempfile
import time
from dataclasses import dataclass

import gymnasium as gym
import numpy as np
import torch
from torch import nn

import fourrrr  # noqa: F401  (registers FourRRR-v0 and its vector entry point)
from fourrrr.console import add_config_options
from fourrrr.io.shipped import SHIPPED_RESIDUAL


@dataclass
class Args:
    env_id: str = "FourRRR-v0"
    """the env id (``PlanarRRR-v0`` takes ``--robot``)"""
    robot: str | None = None
    """``PlanarRRR-v0``'s robot: a shipped name or a robot file (None: the paper's)"""
    base_compensator: str = str(SHIPPED_RESIDUAL)
    """the base compensator the policy corrects (a model file, or none)"""
    num_envs: int = 64
    """robots stepped as one batch"""
    total_timesteps: int = 20_480
    """robot steps = tracker measurements, in all"""
    num_steps: int = 32
    """steps per robot per rollout"""
    learning_rate: float = 3e-4
    """Adam's step size"""
    gamma: float = 0.0
    """discount (0: a contextual bandit, each move's error depends on that move alone)"""
    gae_lambda: float = 0.95
    """GAE's lambda (moot at gamma 0)"""
    num_minibatches: int = 4
    """minibatches per epoch"""
    update_epochs: int = 4
    """epochs over each rollout"""
    clip_coef: float = 0.2
    """PPO's ratio clip"""
    ent_coef: float = 0.0
    """entropy bonus"""
    vf_coef: float = 0.5
    """value loss weight"""
    max_grad_norm: float = 0.5
    """gradient norm clip"""
    action_scale_rad: float = 3e-4
    """joint correction at |action| = 1 [rad] (the project's RL default)"""
    reward_scale_mm: float = 0.01
    """reward -1 per this much weighted measured error [mm]"""
    reward_shape: str = "quadratic"
    """the env's reward_shape"""
    eval_episodes: int = 4
    """seeded evaluation episodes per robot at the end"""
    seed: int = 0
    """seed of the robots' episodes and of torch"""
    json: str | None = None
    """write the run's figures here (JSON)"""


class Agent(nn.Module):
    """A Gaussian policy (state-independent log std, as CleanRL's) and a critic, 64-64 tanh MLPs."""

    def __init__(self, obs_size: int, act_size: int):
        super().__init__()

        def mlp(out: int, std: float) -> nn.Sequential:
            layers = [nn.Linear(obs_size, 64), nn.Tanh(), nn.Linear(64, 64), nn.Tanh(), nn.Linear(64, out)]
            for layer in layers:
                if isinstance(layer, nn.Linear):
                    nn.init.orthogonal_(layer.weight, np.sqrt(2))
                    nn.init.zeros_(layer.bias)
            nn.init.orthogonal_(layers[-1].weight, std)
            return nn.Sequential(*layers)

        self.critic = mlp(1, 1.0)
        self.actor_mean = mlp(act_size, 0.01)
        self.actor_logstd = nn.Parameter(torch.full((1, act_size), -0.5))

    def value(self, x: torch.Tensor) -> torch.Tensor:
        return self.critic(x)

    def action_and_value(self, x: torch.Tensor, action: torch.Tensor | None = None):
        mean = self.actor_mean(x)
        dist = torch.distributions.Normal(mean, self.actor_logstd.expand_as(mean).exp())
        if action is None:
            action = dist.sample()
        return action, dist.log_prob(action).sum(1), dist.entropy().sum(1), self.critic(x)


def make_envs(args: Args, num_envs: int) -> gym.vector.VectorEnv:
    kwargs = {
        "backend": "analytic",
        "base_compensator": args.base_compensator,
        "action_scale_rad": args.action_scale_rad,
        "reward_scale_mm": args.reward_scale_mm,
        "reward_shape": args.reward_shape,
        "autoreset_mode": "SameStep",  # gymnasium.vector.AutoresetMode.SAME_STEP (gymnasium >= 1.1)
    }
    if args.robot is not None:
        kwargs["robot"] = args.robot
    return gym.make_vec(args.env_id, num_envs=num_envs, vectorization_mode="vector_entry_point", **kwargs)


def evaluate(args: Args, agent: Agent | None) -> float:
    """Mean true |δxy| [µm] over ``eval_episodes`` seeded episodes of every robot; ``agent`` None: the base alone."""
    envs = make_envs(args, args.num_envs)
    obs, _ = envs.reset(seed=10_000 + args.seed)
    errors = []
    steps = args.eval_episodes * envs.unwrapped.limit
    for _ in range(steps):
        if agent is None:
            action = np.zeros(envs.action_space.shape)
        else:
            with torch.no_grad():
                action = agent.actor_mean(torch.as_tensor(obs, dtype=torch.float32)).clamp(-1, 1).numpy()
        obs, _, _, truncated, info = envs.step(action)
        moved = info.get("final_info", info) if truncated.any() else info
        errors.append(moved["true_error_mm"])
    return float(np.mean(errors) * 1e3)


def main(args: Args) -> dict:
    torch.manual_seed(args.seed)
    torch.set_num_threads(1)  # bit-identical reruns
    envs = make_envs(args, args.num_envs)
    obs_size, act_size = envs.single_observation_space.shape[0], envs.single_action_space.shape[0]
    agent = Agent(obs_size, act_size)
    optimizer = torch.optim.Adam(agent.parameters(), lr=args.learning_rate, eps=1e-5)
    n, t_len = args.num_envs, args.num_steps
    batch_size = n * t_len
    minibatch = max(1, batch_size // args.num_minibatches)
    updates = max(1, args.total_timesteps // batch_size)
    obs_buf = torch.zeros((t_len, n, obs_size))
    act_buf = torch.zeros((t_len, n, act_size))
    logp_buf, rew_buf, done_buf, val_buf = (torch.zeros((t_len, n)) for _ in range(4))
    next_obs = torch.as_tensor(envs.reset(seed=args.seed)[0])
    history, t0 = [], time.perf_counter()
    for update in range(1, updates + 1):
        for step in range(t_len):
            obs_buf[step] = next_obs
            with torch.no_grad():
                action, logp, _, value = agent.action_and_value(next_obs)
            act_buf[step], logp_buf[step], val_buf[step] = action, logp, value.flatten()
            obs, reward, terminated, truncated, _ = envs.step(action.clamp(-1, 1).numpy())
            rew_buf[step] = torch.as_tensor(reward, dtype=torch.float32)
            done_buf[step] = torch.as_tensor(terminated | truncated, dtype=torch.float32)
            next_obs = torch.as_tensor(obs)
        with torch.no_grad():  # GAE; a done step (truncated, then reset) does not bootstrap
            next_value = agent.value(next_obs).flatten()
            adv = torch.zeros_like(rew_buf)
            last = torch.zeros(n)
            for step in reversed(range(t_len)):
                nxt = next_value if step == t_len - 1 else val_buf[step + 1]
                live = 1.0 - done_buf[step]
                delta = rew_buf[step] + args.gamma * nxt * live - val_buf[step]
                last = delta + args.gamma * args.gae_lambda * live * last
                adv[step] = last
            ret = adv + val_buf
        b_obs, b_act = obs_buf.reshape(-1, obs_size), act_buf.reshape(-1, act_size)
        b_logp, b_adv, b_ret = logp_buf.reshape(-1), adv.reshape(-1), ret.reshape(-1)
        order = np.random.default_rng(args.seed + update).permutation(batch_size)
        for _ in range(args.update_epochs):
            for start in range(0, batch_size, minibatch):
                mb = torch.as_tensor(order[start : start + minibatch])
                _, logp, entropy, value = agent.action_and_value(b_obs[mb], b_act[mb])
                ratio = (logp - b_logp[mb]).exp()
                mb_adv = (b_adv[mb] - b_adv[mb].mean()) / (b_adv[mb].std() + 1e-8)
                pg_loss = torch.max(
                    -mb_adv * ratio, -mb_adv * ratio.clamp(1 - args.clip_coef, 1 + args.clip_coef)
                ).mean()
                v_loss = 0.5 * ((value.flatten() - b_ret[mb]) ** 2).mean()
                loss = pg_loss - args.ent_coef * entropy.mean() + args.vf_coef * v_loss
                optimizer.zero_grad()
                loss.backward()
                nn.utils.clip_grad_norm_(agent.parameters(), args.max_grad_norm)
                optimizer.step()
        measured = update * batch_size
        history.append({"measurements": measured, "mean_reward": float(rew_buf.mean()), "v_loss": v_loss.item()})
        print(
            f"update {update}/{updates}: {measured:,} measurements, mean reward {rew_buf.mean():.3f}, "
            f"value loss {v_loss:.4f}, {measured / (time.perf_counter() - t0):,.0f} steps/s",
            flush=True,
        )
    base_um, policy_um = evaluate(args, None), evaluate(args, agent)
    print(f"true mean |δxy| over the seeded evaluation: base {base_um:.3f} µm, base + PPO {policy_um:.3f} µm")
    result = {"args": dataclasses.asdict(args), "history": history, "base_um": base_um, "policy_um": policy_um}
    if args.json:
        directory = os.path.dirname(os.path.abspath(args.json))
        with tempfile.NamedTemporaryFile("w", dir=directory, delete=False, suffix=".tmp") as f:
            json.dump(result, f, indent=1)
        os.replace(f.name, args.json)  # atomically: a reader never sees half a file
    return result


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_config_options(parser, Args)
    main(Args(**vars(parser.parse_args())))
