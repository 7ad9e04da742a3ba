"""What a refactoring must leave bit-identical, as one JSON of digests: run it before and after and diff.

    python scripts/behaviour_snapshot.py > before.json   # on the old tree
    python scripts/behaviour_snapshot.py > after.json    # on the new one
    diff before.json after.json                          # empty: behaviour unchanged

It records the main job's printed tables (Table V, wall times blanked), the shipped model's commands on
P1..P8 and a 25 x 25 grid of the calibration square, a seeded FourRRR-v0 rollout (observations,
rewards, flags) and the quick study's numbers (study.json without its clock figures). Digests are
SHA-256 of the exact float64 bytes or canonical JSON: one changed bit shows.
"""

from __future__ import annotations

import hashlib
import json
import re
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
CLOCK = re.compile(r"[0-9]+(\.[0-9]+)? s\b")  # wall times in printed text
VERSION = re.compile(r"\+[0-9a-f]{12}")  # the code version's commit part
GRID_SIDE = 25  # targets per side of the square the shipped model commands
ROLLOUT_STEPS = 60


def _sha(b: bytes) -> str:
    return hashlib.sha256(b).hexdigest()[:16]


def _arr(a: Any) -> str:
    return _sha(np.ascontiguousarray(np.asarray(a, dtype=np.float64)).tobytes())


def main_job() -> dict[str, str]:
    r = subprocess.run(
        [sys.executable, str(ROOT / "training" / "train_residual.py"), "--out", "", "--no-progress"],
        capture_output=True,
        text=True,
        check=True,
    )
    text = VERSION.sub("+<commit>", CLOCK.sub("<t>", r.stdout))
    table = text[text.index("True pose errors") :] if "True pose errors" in text else text
    return {"stdout": _sha(text.encode()), "table_v": _sha(table.encode())}


def shipped_commands() -> dict[str, str]:
    from fourrrr.compensation import load_compensator
    from fourrrr.measure import test_points

    comp = load_compensator("models/residual_mlp.json")
    held = test_points()
    half = 60.0  # [mm] the paper robot's calibration square is 120 mm
    g = np.linspace(-half, half, GRID_SIDE)
    xx, yy = np.meshgrid(g, g)
    grid = np.column_stack([xx.ravel(), yy.ravel(), np.zeros(xx.size)])
    return {"p1_p8": _arr(comp.command(held)), "grid_25x25": _arr(comp.command(grid))}


def rollout() -> dict[str, str]:
    import gymnasium as gym

    import fourrrr  # noqa: F401  registers FourRRR-v0

    env = gym.make("FourRRR-v0")
    obs, _ = env.reset(seed=0)
    env.action_space.seed(0)
    seen, rewards, flags = [obs], [], []
    for _ in range(ROLLOUT_STEPS):
        obs, rew, term, trunc, _ = env.step(env.action_space.sample())
        seen.append(obs)
        rewards.append(rew)
        flags.append((term, trunc))
        if term or trunc:
            obs, _ = env.reset()
            seen.append(obs)
    return {"obs": _arr(seen), "rewards": _arr(rewards), "flags": _sha(json.dumps(flags).encode())}


def quick_study() -> dict[str, str]:
    sys.path.insert(0, str(ROOT / "tests"))
    from study_numbers import without_clock

    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "r"  # the study's numbers do not name their folder
        subprocess.run(
            ["fourrrr", "report", "--quick", "--robots", "1", "--out", str(out), "--no-progress"],
            capture_output=True,
            check=True,
        )
        study = json.loads((out / "study.json").read_text())
    numbers = without_clock(study, frozenset({"timing", "timings", "wall_s", "code_version"}))
    text = VERSION.sub("+<commit>", json.dumps(numbers, sort_keys=True))
    return {"study_json": _sha(text.encode()), "folder_named": str(tmp in text)}


def main() -> int:
    snap = {
        "main_job": main_job(),
        "shipped_model": shipped_commands(),
        "rollout": rollout(),
        "quick_study": quick_study(),
    }
    print(json.dumps(snap, indent=1, sort_keys=True))
    return 0


if __name__ == "__main__":
    sys.exit(main())
