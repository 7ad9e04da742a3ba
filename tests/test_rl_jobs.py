"""``fourrrr report --rl``: a policy trained for every robot of the study, as jobs of the study
(seeded, cached, resumable), and the multi-robot table's RL row filled like every other method's."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from fourrrr.rl.plugin import RL_METHOD
from fourrrr.studies.config import QUICK_RL_STEPS
from fourrrr.studies.rl_jobs import RL_TRAINED_POLICY

# its module fixtures are built once: the whole file runs on one pytest-xdist worker
pytestmark = pytest.mark.xdist_group("test_rl_jobs")

ROOT = Path(__file__).resolve().parents[1]
ROBOTS = 2


def _report(out: Path) -> subprocess.CompletedProcess:
    r = subprocess.run(
        [sys.executable, "-m", "fourrrr.studies.report", "--quick", "--rl", "--robots", str(ROBOTS)]
        + ["--out", str(out), "--no-progress"],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=600,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    return r


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    out = tmp_path_factory.mktemp("rl") / "r"
    first = _report(out)
    return out, first, json.loads((out / "study.json").read_text())


def test_every_robot_has_its_policy(study):
    out, _, s = study
    res = s["rl"]["results"]
    assert sorted(res) == ["rl-trained-0", "rl-trained-1", "rl-trained-featured"]
    for name, r in res.items():
        assert r["policy"] == RL_TRAINED_POLICY and r["error"] is None
        want = None if name.endswith("featured") else int(name.rsplit("-", 1)[1])
        assert r["robot_seed"] == want
        assert r["seed"] == (0 if want is None else want)  # the robot's own noise seed
    # the multi-robot row: mean and sample std of the per-robot figures, paired against the paper's method
    vals = [r["rl_stats"]["pos_rms_mm"] for r in s["robots"]]
    summ = s["summary"]["pos_rms_mm"][RL_METHOD]
    assert summ["mean"] == pytest.approx(np.mean(vals), rel=1e-12)
    assert summ["std"] == pytest.approx(np.std(vals, ddof=1), rel=1e-12)
    assert RL_METHOD in s["paired_pos_rms"]
    md = (out / "report.md").read_text()
    row = next(line for line in md.splitlines() if line.startswith(f"| {s['labels'][RL_METHOD]} |"))
    assert f"{summ['mean'] * 1e3:.1f} ± {summ['std'] * 1e3:.1f}" in row
    assert f"{QUICK_RL_STEPS} env steps" in md


def test_the_policy_trained_on_its_own_robot(study):
    """Each policy's training measured only its robot: env steps plus one home measurement per episode."""
    out, _, s = study
    for name in ("rl-trained-0", "rl-trained-1"):
        cached = next((out / "cache").glob(f"{name}-*.json"))
        r = json.loads(cached.read_text())
        r = r.get("result", r)
        assert QUICK_RL_STEPS < r["measurements"] <= 2 * QUICK_RL_STEPS
    # two robots, two policies: their held-out errors differ (robot k's errors are its own)
    e0, e1 = (np.asarray(s["rl"]["results"][f"rl-trained-{k}"]["stats"]["pos_rms_mm"]) for k in (0, 1))
    assert e0 != e1


def test_an_rl_study_resumes_from_its_cache(study):
    out, _, s = study
    again = _report(out)
    assert "0 to run" in again.stdout + again.stderr
    s2 = json.loads((out / "study.json").read_text())
    assert s2["summary"]["pos_rms_mm"][RL_METHOD] == s["summary"]["pos_rms_mm"][RL_METHOD]
