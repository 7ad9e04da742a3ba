"""The main job: campaign -> calibrate -> train the residual MLP -> evaluate on P1..P8 -> Table V
(the settings and what it does: ``fourrrr.studies.train_residual``; ``--help`` lists them).

    python training/train_residual.py                       # the embedded "paper" robot, pymunk, 48 poses
    python training/train_residual.py --robot 3rrr-120      # another robot: a shipped name or a .toml file
    python training/train_residual.py --measurements lab.csv --out lab-model.json
    python training/train_residual.py --learning-curve      # budget study, ~3-5 min, writes a PNG
"""

from fourrrr.studies.train_residual import Args, cli

__all__ = ["Args", "cli"]

if __name__ == "__main__":
    raise SystemExit(cli(prog="train_residual.py"))
