"""The learned model on robots it was not designed on, with a dead band (issue 27, docs/accuracy.md).

Robots drawn apart from the presets: geometric errors at twice the paper preset's tolerances, a
reducer of another period (360°/N, N drawn from :data:`PERIOD_COUNTS`) with one to three harmonics
of 0.3–1.2 mrad, the paper preset's servo scatter, slips, clearance and encoder, and a dead band
of 0.005–0.01° per joint (the issue's case). Each is measured on the paper's 48 poses from home and
on the direction-varied plan; every registered method, the structured model and the fit floor (the
true model class, dead band included, fitted to the same data) are scored on P1..P8 (10 moves each)
and on the 13 x 13 grid, true errors [µm]. The table says where the learned model stands against
geometric + IDW and against its floor.

    python benchmarks/backlash_independent.py [N_ROBOTS] [OUT_JSON]   # default 5, docs/data/backlash-independent.json
"""

from __future__ import annotations

import json
import sys
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from fourrrr.compensation.residual_mlp import MLPTrainConfig
from fourrrr.evaluation.floor import dense_targets, fit_floor, noise_free_copy, score
from fourrrr.io.files import atomic_write_text
from fourrrr.measure import LaserTracker, plan, plan_approaches, run_campaign, test_points
from fourrrr.model.description import DEFAULT_ROBOT
from fourrrr.model.geometry import Geometry, random_errors
from fourrrr.robots.analytic import AnalyticRobot
from fourrrr.robots.presets import PAPER_ANGLE_SIGMA_RAD, PAPER_LENGTH_SIGMA_MM, PAPER_NONGEOMETRIC
from fourrrr.studies import story

PERIOD_COUNTS = (13, 17, 19, 29, 37)  # reducer periods 360°/N unlike the presets' N = 24 [-]
TOLERANCE_FACTOR = 2.0  # geometric tolerances, relative to the paper preset's [-]
AMP_RANGE_RAD = (0.3e-3, 1.2e-3)  # first harmonic's amplitude, drawn uniformly [rad]
BACKLASH_RANGE_DEG = (0.005, 0.01)  # dead band per joint, drawn uniformly [deg]
PLANS = ("paper48", "direction-varied")
REPEATS = 10  # moves per held-out point [-]
METHODS = ("geometric+idw", "mlp-structured")


def independent_robot(k: int) -> AnalyticRobot:
    """Independent robot k (its own seed stream [2027, k]): see the module doc."""
    rng = np.random.default_rng([2027, k])
    d = random_errors(rng, TOLERANCE_FACTOR * PAPER_ANGLE_SIGMA_RAD, TOLERANCE_FACTOR * PAPER_LENGTH_SIGMA_MM, 4)
    n = int(rng.choice(PERIOD_COUNTS))
    h = int(rng.integers(1, 4))
    amp = rng.uniform(*AMP_RANGE_RAD, (4, 1)) * (0.3 ** np.arange(h))[None, :]
    ng = replace(
        PAPER_NONGEOMETRIC,
        transmission_amp_rad=amp,
        transmission_phase_rad=rng.uniform(0, 2 * np.pi, (4, h)),
        transmission_period_rad=2 * np.pi / n,
        backlash_rad=np.radians(rng.uniform(*BACKLASH_RANGE_DEG, 4)),
    )
    return AnalyticRobot(Geometry.from_errors(d), ng, seed=0)


def run(k: int, plan_name: str) -> dict:
    sim = independent_robot(k)
    m = run_campaign(
        sim, LaserTracker(seed=[0, 1]), plan(plan_name), progress=False, approach_from=plan_approaches(plan_name)
    )
    cfg = MLPTrainConfig(variant="structured", seed=0, progress=False)
    comps: dict[str, Any] = dict(story.fit_all(m, cfg, None, robot=DEFAULT_ROBOT))
    comps["floor"] = fit_floor(
        comps["geometric"].geometry, m.alpha_cmd, m.measured_poses, sim.nongeometric, m.approach_cmd
    )
    quiet = noise_free_copy(sim)
    ng = sim.nongeometric
    out = {
        "robot": k,
        "plan": plan_name,
        "chosen": comps["mlp-structured"].meta["training"]["cross_validation"]["chosen"],
        "reducer_count": round(2 * np.pi / ng.transmission_period_rad),
        "reducer_harmonics": int(ng.transmission_amp_rad.shape[1]),
        "backlash_deg": np.degrees(ng.backlash_rad).tolist(),
    }
    for name in (*METHODS, "floor"):
        held = score(sim, comps[name], test_points(), 0, REPEATS, noise_free=quiet)
        dense = score(sim, comps[name], dense_targets(DEFAULT_ROBOT), 0, 1, noise_free=quiet)
        out[name] = {"held_um": held.rms_um("repeats"), "dense_um": dense.rms_um("single")}
    return out


def table(rows: list[dict]) -> str:
    lines = [
        "| robot | plan | chosen | geometric + IDW held-out / dense | learned held-out / dense | floor held-out / dense "
        "| learned ÷ floor | learned ÷ geometric + IDW |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        g, lr, fl = r["geometric+idw"], r["mlp-structured"], r["floor"]
        lines.append(
            f"| {r['robot']} | `{r['plan']}` | `{r['chosen']}` | {g['held_um']:.1f} / {g['dense_um']:.1f} "
            f"| {lr['held_um']:.1f} / {lr['dense_um']:.1f} | {fl['held_um']:.1f} / {fl['dense_um']:.1f} "
            f"| {lr['held_um'] / fl['held_um']:.2f} / {lr['dense_um'] / fl['dense_um']:.2f} "
            f"| {lr['held_um'] / g['held_um']:.2f} / {lr['dense_um'] / g['dense_um']:.2f} |"
        )
    return "\n".join(lines)


def main() -> None:
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 5
    out = Path(sys.argv[2] if len(sys.argv) > 2 else "docs/data/backlash-independent.json")
    rows = [run(k, p) for k in range(n) for p in PLANS]
    print(table(rows))
    atomic_write_text(out, json.dumps({"robots": n, "repeats": REPEATS, "rows": rows}, indent=1) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
