"""Table V metrics (SPEC §9)."""

from __future__ import annotations

import numpy as np
import pytest

from fourrrr.evaluation.metrics import PAPER_TABLE_V, error_stats, format_table_v, reduction_pct


def _paper_stats(which: str):
    t = PAPER_TABLE_V[which]
    e = np.array(
        [[t["dx_mm"][0], t["dy_mm"][0], 0.0], [t["dx_mm"][1], t["dy_mm"][1], np.radians(t["dphi_abs_max_deg"])]]
    )
    return error_stats(e)


def test_percentage_reduction_reproduces_the_papers_numbers():
    red = reduction_pct(_paper_stats("before"), _paper_stats("after"))
    # SPEC §9: "this reproduces the paper's 44.8 %, 64.1 %, 53.3 %"
    assert red["dx"] == pytest.approx(44.8, abs=0.05)
    assert red["dy"] == pytest.approx(64.1, abs=0.05)
    assert red["dphi"] == pytest.approx(53.3, abs=0.05)


def test_stats_values():
    e = np.array([[0.1, 0.0, np.radians(0.1)], [-0.1, 0.2, -np.radians(0.3)]])
    s = error_stats(e)
    assert s.dx_range_mm == pytest.approx(0.2) and s.dy_range_mm == pytest.approx(0.2)
    assert s.dphi_abs_max_deg == pytest.approx(0.3)
    assert s.pos_rms_mm == pytest.approx(np.sqrt((0.01 + 0.05) / 2))
    assert s.pos_max_mm == pytest.approx(np.hypot(0.1, 0.2))
    with pytest.raises(ValueError, match="finite"):
        error_stats([[np.nan, 0, 0]])


def test_table_has_every_row_and_the_paper_columns():
    text = format_table_v({"before": _paper_stats("before"), "after": _paper_stats("after")})
    assert "paper: before" in text and "paper: after" in text
    assert "44.8/64.1/53.3" in text.replace(" ", "")
