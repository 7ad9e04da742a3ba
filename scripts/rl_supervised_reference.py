#!/usr/bin/env python
"""What the RL policy's measurement budget could buy with plain regression: the reference for
the RL figures (is the base at the repeatability floor, or is the learner the limit?).

    python scripts/rl_supervised_reference.py [--steps 20000] [--seed 0]

Drives ``FourRRR-v0`` (the RL training env: same base compensator, targets and noise) with zero
corrections for ``--steps`` measurements, fits an MLP from the observation (target and previous
target) to the measured pose error, and commands the base compensator at ``target - predicted
error``. Then the RL study's held-out test (``fourrrr.rl.evaluate_approaches``: P1..P8, 20
approaches each from random previous targets, open loop) for the base and this reference.
Not a product feature: a diagnostic for the RL notes.
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np
import torch

import fourrrr  # noqa: F401  registers FourRRR-v0
from fourrrr import rl
from fourrrr.compensation import load_compensator
from fourrrr.rl.spaces import normalise_observation

ERROR_SCALE = np.array([1e3, 1e3, 1e3 * 112.0])  # fit in µm, phi as the arc at L3 [µm/mm, µm/mm, µm/rad]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=20_000, help="tracker measurements to learn from")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--base", default=rl.DEFAULT_BASE)
    args = ap.parse_args()

    base = load_compensator(args.base)
    env = gym.make(
        "FourRRR-v0",
        base_compensator=base,
        workspace_half_width_mm=rl.WORKSPACE_HALF_WIDTH_MM,
        episode_length=rl.EPISODE_LENGTH,
    )
    obs, errs = [], []
    o, _ = env.reset(seed=args.seed)
    for _ in range(args.steps):
        o2, _, _, truncated, info = env.step(np.zeros(4, np.float32))
        obs.append(o[:6])  # target and previous target (normalised)
        errs.append(
            [info["measured_error_x_mm"], info["measured_error_y_mm"], np.radians(info["measured_error_phi_deg"])]
        )
        o = env.reset()[0] if truncated else o2
    x = torch.tensor(np.array(obs), dtype=torch.float64)
    y = torch.tensor(np.array(errs) * ERROR_SCALE)
    torch.manual_seed(args.seed)
    net = torch.nn.Sequential(
        torch.nn.Linear(6, 64), torch.nn.Tanh(), torch.nn.Linear(64, 64), torch.nn.Tanh(), torch.nn.Linear(64, 3)
    ).double()
    opt = torch.optim.Adam(net.parameters(), 3e-3)
    for _ in range(3000):
        opt.zero_grad()
        loss = ((net(x) - y) ** 2).mean()
        loss.backward()
        opt.step()

    class Reference:
        kind = "supervised-reference"

        def command(self, seq):
            seq = np.asarray(seq, dtype=np.float64).reshape(-1, 3)
            prev = np.vstack([np.zeros((1, 3)), seq[:-1]])
            inp = normalise_observation(seq, prev, base.command(seq))[:, :6].astype(np.float64)
            with torch.no_grad():
                e = net(torch.tensor(inp)).numpy() / ERROR_SCALE
            return base.command(seq - e)

    ev = rl.evaluate_approaches({"base": base, "reference": Reference()}, seed=args.seed)
    s = {k: rl.rms_stats(v["true"]) for k, v in ev.items()}
    print(f"{args.steps} measurements (zero corrections), MLP fit residual {loss.item() ** 0.5:.2f} µm (weighted)")
    for k, v in s.items():
        print(f"{k:<10} held-out RMS |δxy| {v['pos_rms_um']:.2f} µm, RMS δφ {v['phi_rms_deg']:.5f}°")
    print(
        f"reference improves on the base by {100 * (1 - s['reference']['pos_rms_um'] / s['base']['pos_rms_um']):.1f} %"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
