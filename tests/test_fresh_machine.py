"""The README's two commands on a fresh machine: the main job writes into the working directory,
never into the installed package, so the shipped models (and the RL policy bound to the shipped
base) are the same before and after it; and what is, and is not, bit-identical across machines."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("torch")

ROOT = Path(__file__).resolve().parents[1]
TINY = ["--backend", "analytic", "--epochs", "60", "--ensemble", "2", "--hidden", "4", "--no-progress"]


def _env(src: Path) -> dict[str, str]:
    # the clone's own code, not the installed one; Python's bytecode cache is the interpreter's
    # doing, not a command's, and would otherwise show up as ignored files under src/
    return dict(
        os.environ,
        PYTHONPATH=os.pathsep.join([str(src / "src"), str(src / "envs")]),
        PYTHONDONTWRITEBYTECODE="1",
        MPLBACKEND="Agg",
    )


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("git") is None or not (ROOT / ".git").exists(), reason="needs a git checkout")
def test_the_main_job_leaves_the_package_as_cloned(tmp_path):
    """A fresh clone, the main job with its default output: ``git status --ignored src envs`` stays
    empty, the model lands in ./runs/, and the shipped RL policy still loads its (shipped) base."""
    clone = tmp_path / "clone"
    subprocess.run(["git", "clone", "--quiet", "--no-hardlinks", str(ROOT), str(clone)], check=True, timeout=120)
    r = subprocess.run(
        [sys.executable, "training/train_residual.py", *TINY],
        cwd=clone,
        env=_env(clone),
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    assert "saved runs/residual_mlp.json" in r.stdout
    assert (clone / "runs" / "residual_mlp.json").is_file()
    status = subprocess.run(
        ["git", "status", "--porcelain", "--ignored", "src", "envs"], cwd=clone, capture_output=True, text=True
    )
    assert status.returncode == 0 and status.stdout == "", status.stdout
    check = subprocess.run(
        [
            sys.executable,
            "-c",
            "from fourrrr.compensation import load_compensator; print(load_compensator('models/rl_policy.json').kind)",
        ],
        cwd=clone,
        env=_env(clone),
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert check.returncode == 0 and check.stdout.strip() == "rl-policy", check.stderr[-2000:]


@pytest.mark.parametrize(
    "argv",
    [
        ["training/train_residual.py", "--out", "models/my-3rrr.json"],
        ["training/train_residual.py", "--out", "src/fourrrr/mine.json"],
        ["training/train_residual.py", "--learning-curve", "--curve-png", "models/curve.png"],
        ["training/train_rl.py", "--out", "models/policy.json"],
        ["-m", "fourrrr.cli", "measure", "--backend", "analytic", "-o", "models/m.csv"],
    ],
)
def test_an_output_inside_the_package_is_refused_before_any_work(argv):
    """``models/`` is a link into the package: writing there (or anywhere under it) is one line, exit
    2, nothing written."""
    before = sorted(p.name for p in (ROOT / "src" / "fourrrr" / "models").iterdir())
    r = subprocess.run([sys.executable, *argv], cwd=ROOT, capture_output=True, text=True, timeout=120, env=_env(ROOT))
    assert r.returncode == 2, (r.returncode, r.stderr[-2000:])
    line = r.stderr.strip().splitlines()
    assert len(line) == 1 and "inside the installed package" in line[0], r.stderr
    assert sorted(p.name for p in (ROOT / "src" / "fourrrr" / "models").iterdir()) == before


CAMPAIGN = """
import sys
import numpy as np
from fourrrr.measure import LaserTracker, plan, run_campaign
from fourrrr.robots.presets import make_robot
m = run_campaign(make_robot("paper", backend="pymunk", seed=0), LaserTracker(seed=[0, 1]), plan("paper48"),
                 progress=False)
np.save(sys.argv[1], m.measured_poses)
"""
# glibc picks its libm (sin, cos, atan2, exp: what pymunk's C code and Python's math call) by CPU
# feature; this tunable makes it take the SSE2 code a CPU without FMA / AVX2 runs
NO_FMA = "glibc.cpu.hwcaps=-AVX2,-FMA,-AVX512F,-FMA4"
# what two x86-64 machines may differ by: measured 1.2e-13 mm with the tunable above [mm]
CROSS_MACHINE_TOL_MM = 1e-9


@pytest.mark.slow
def test_a_campaign_on_another_cpus_libm_agrees_to_1e_9_mm(tmp_path):
    """The documented reproducibility: bit for bit on one machine; across CPUs the libm and BLAS code
    paths differ in the last bits, and the campaign agrees to far below the tracker's 1 µm."""
    out = {}
    for name, extra in (("a", {}), ("b", {}), ("nofma", {"GLIBC_TUNABLES": NO_FMA})):
        f = tmp_path / f"{name}.npy"
        env = dict(_env(ROOT), **extra)
        subprocess.run([sys.executable, "-c", CAMPAIGN, str(f)], check=True, env=env, timeout=300)
        out[name] = np.load(f)
    assert out["a"].tobytes() == out["b"].tobytes()  # same machine: bit-identical
    np.testing.assert_allclose(out["nofma"], out["a"], rtol=0, atol=CROSS_MACHINE_TOL_MM)
