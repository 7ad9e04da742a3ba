"""Train the residual-MLP compensator and tell the whole story (campaign -> calibrate -> train ->
evaluate on P1..P8 -> Table V), CleanRL style: one dataclass of arguments, read by tyro.

    python training/train_residual.py                       # the embedded "paper" robot, pymunk, 48 poses
    python training/train_residual.py --measurements lab.csv --out models/lab.json
    python training/train_residual.py --learning-curve      # budget study, ~3-5 min, writes a PNG

All logic lives in ``fourrrr.studies.story``.
"""

from fourrrr.studies.train_residual import Args, cli

__all__ = ["Args", "cli"]

if __name__ == "__main__":
    raise SystemExit(cli(prog="train_residual.py"))
