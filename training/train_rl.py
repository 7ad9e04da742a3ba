"""RL fine-tuning of the residual model on the 4RRR (the settings and what it does:
``fourrrr.rl.train_cli``; ``python training/train_rl.py --help`` lists them).

    python training/train_rl.py                                  # 3 seeds, saves runs/rl_policy.json (+ files beside)
    python training/train_rl.py --total-timesteps 5000 --seeds 0 --out /tmp/p.json
"""

from fourrrr.rl.train_cli import Args, cli

__all__ = ["Args", "cli"]

if __name__ == "__main__":
    raise SystemExit(cli(prog="train_rl.py"))
