"""Residual policy learning on the 4RRR, CleanRL style: one dataclass of arguments, read by tyro.

A policy (SAC by default; TD3 / PPO selectable) adds a joint-space correction to the base
compensator (the residual MLP of ``models/``), trained in ``FourRRR-v0`` from measured errors;
then every policy and its base alone are tested on P1..P8, each approached from random
previous targets, open loop, and compared over the training seeds with the measurement budget
and the repeatability floor. SAC / TD3 learn with hindsight twins of every measurement and a
critic shaped like the reward, fitted to the measured error vector (``fourrrr.rl.parts``;
``--critic mlp --hindsight-copies 0 --activation relu`` is plain SB3).

    python training/train_rl.py                                  # 3 seeds, saves models/rl_policy.json (+ files beside)
    python training/train_rl.py --total-timesteps 5000 --seeds 0 --out /tmp/p.json
    python training/train_rl.py --algorithm TD3 --tensorboard runs/   # needs pip install -e ".[tensorboard]"

All logic lives in ``fourrrr.rl``; the training settings are ``fourrrr.rl.TrainConfig``'s fields.
The saved policy is ``PATH.json`` with, beside it, the actor's weights as plain tensors (what
``fourrrr compensate`` loads, nothing unpickled) and SB3's zip, kept only to resume training
(``fourrrr.rl.load_sb3_for_training(PATH, trust=True)``: it unpickles, so only for your own files).
"""

from fourrrr.rl.train_cli import Args, cli

__all__ = ["Args", "cli"]

if __name__ == "__main__":
    raise SystemExit(cli(prog="train_rl.py"))
