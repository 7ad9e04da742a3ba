"""The headline claim over robots 0..4 of the paper preset (issue: >= 5 robot seeds, 48 poses):
the structured MLP's held-out RMS is <= 1/3 of the paper's method + IDW on every robot, and its
mean range reduction is >= 90 % in x, y and phi."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("torch")

from fourrrr import pipeline  # noqa: E402
from fourrrr.metrics import error_stats, reduction_pct  # noqa: E402

ROBOTS = range(5)


@pytest.mark.slow
def test_mlp_beats_paper_method_over_five_robots():
    ratios, reds = [], []
    for k in ROBOTS:
        # the analytic backend: the same compliant equilibrium as pymunk (held-out errors agree to 0.1 µm)
        r = pipeline.run_story(robot_seed=k, seed=k, backend="analytic", out="", progress=False, quiet=True)
        before, paper, mlp = (error_stats(r.errors[m]) for m in ("before", "paper", "mlp-structured"))
        ratios.append(mlp.pos_rms_mm / paper.pos_rms_mm)
        reds.append(reduction_pct(before, mlp))
    assert max(ratios) <= 1 / 3, ratios
    for dof in ("dx", "dy", "dphi"):
        assert np.mean([d[dof] for d in reds]) >= 90.0, (dof, reds)
