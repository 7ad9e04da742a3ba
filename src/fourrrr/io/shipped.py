"""The trained models shipped inside the package (``fourrrr/models/``), found with
``importlib.resources``, so that the defaults work from a wheel installed anywhere."""

from __future__ import annotations

import os
from importlib import resources
from pathlib import Path

SHIPPED_PACKAGE = "fourrrr.models"
#: The default residual model a command falls back to when no path is given [file name].
DEFAULT_RESIDUAL_MODEL = "residual_mlp.json"
#: The default RL policy [file name].
DEFAULT_RL_POLICY = "rl_policy.json"
#: Where the training commands write by default: a folder of the working directory, never the
#: installed package (whose shipped models every command reads, and which a retrain on another
#: machine would change in the last bits).
RUNS_DIR = "runs"
#: ``python training/train_residual.py``'s model file by default [path, relative to the working directory].
DEFAULT_RESIDUAL_OUT = f"{RUNS_DIR}/{DEFAULT_RESIDUAL_MODEL}"
#: ``python training/train_rl.py``'s policy file by default [path, relative to the working directory].
DEFAULT_RL_OUT = f"{RUNS_DIR}/{DEFAULT_RL_POLICY}"
#: ``--learning-curve``'s figure by default [path, relative to the working directory].
DEFAULT_CURVE_PNG = f"{RUNS_DIR}/learning_curve.png"
#: The shipped residual model, as the commands name it (``models/<name>`` resolves to the shipped file).
SHIPPED_RESIDUAL = f"models/{DEFAULT_RESIDUAL_MODEL}"
#: The shipped structured residual model of each shipped robot, as the commands name it: the paper's 4RRR's
#: above; the 3RRR's is ``python training/train_residual.py --robot 3rrr-120 --preset paper-no-backlash``
#: (that preset's 3RRR, pymunk, seed 0, its 48-pose plan), the base of ``ThreeRRR-v0``'s reference results.
#: Both were trained on the robot without the reducers' dead band (``robots.NO_BACKLASH_PRESET``).
SHIPPED_RESIDUALS = {"paper-4rrr": SHIPPED_RESIDUAL, "3rrr-120": "models/residual_mlp_3rrr-120.json"}


def shipped_model(name: str) -> Path:
    """The path of the shipped model file ``name`` (e.g. ``"residual_mlp.json"``)."""
    return Path(str(resources.files(SHIPPED_PACKAGE) / name))


def model_or_shipped(path: str | os.PathLike) -> Path:
    """``path`` when it exists; otherwise, for a path of the form ``models/<name>`` (the repository's
    defaults) the shipped model of that name; otherwise ``path`` (its reader names it as missing)."""
    p = Path(path)
    if p.exists():
        return p
    if p.parent == Path("models") and (shipped_model(p.name)).exists():
        return shipped_model(p.name)
    return p
