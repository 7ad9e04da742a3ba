"""The examples (issue 26 item 5): CleanRL's single-file PPO on the vector env runs a few hundred
measurements, reproducibly, and reports the base and the policy on the same seeded episodes."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def _example(name: str):
    spec = importlib.util.spec_from_file_location(name, ROOT / "examples" / f"{name}.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod  # dataclasses look their module up there
    spec.loader.exec_module(mod)
    return mod


def test_ppo_on_the_vector_env_is_seeded_and_honest(tmp_path):
    ppo = _example("ppo_vector")
    kw = {"total_timesteps": 256, "num_envs": 8, "num_steps": 16, "eval_episodes": 1}
    first = ppo.main(ppo.Args(**kw, json=str(tmp_path / "a.json")))
    again = ppo.main(ppo.Args(**kw))
    assert first["history"] == again["history"] and first["policy_um"] == again["policy_um"]  # bit for bit
    assert [h["measurements"] for h in first["history"]] == [128, 256]  # the budget, in measurements
    assert json.loads((tmp_path / "a.json").read_text())["policy_um"] == first["policy_um"]
    # the base's true error on the seeded episodes is the shipped model's few microns (docs/rl.md: ~5 µm)
    assert 1.0 < first["base_um"] < 10.0 and np.isfinite(first["policy_um"])
    # 256 measurements move the policy little: within 2 µm of its base either way (a correction of
    # at most 0.3 mrad, clamped to the action box, cannot do more harm at this scale)
    assert abs(first["policy_um"] - first["base_um"]) < 2.0
