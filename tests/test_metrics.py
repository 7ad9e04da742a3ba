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


def test_a_value_wider_than_its_column_never_runs_into_the_next():
    """A method that leaves millimetres (the paper's on a 5RRR: 1.7489 mm RMS, -512.2 % reduction)
    printed as '1.7489-512.2/...': every column now starts with a space of its own."""
    rng = np.random.default_rng(0)
    before = error_stats(rng.normal(0, 0.1, (8, 3)))
    wild = error_stats(np.column_stack([rng.normal(1.5, 1.2, 8), rng.normal(0.4, 0.9, 8), rng.normal(0, 0.06, 8)]))
    huge = error_stats(np.full((8, 3), -123.0))
    table = format_table_v({"before": before, "wild": wild, "huge": huge}, paper=False)
    for line in table.splitlines()[3:]:
        cells = line.split()
        # name, dx min, "~", dx max, dy min, "~", dy max, max|dphi|, RMS, reductions
        assert len(cells) == 10, line
        assert cells[2] == "~" and cells[5] == "~" and cells[-1].count("/") == 2, line
    # where every value fits, the layout is the one before (the columns' widths are unchanged)
    assert format_table_v({"before": before}, paper=False).splitlines()[2] == (
        f"{'before':<22}{before.dx_min_mm:>8.4f} ~ {before.dx_max_mm:<7.4f}{before.dy_min_mm:>8.4f} ~ "
        f"{before.dy_max_mm:<7.4f}{before.dphi_abs_max_deg:>13.4f}{before.pos_rms_mm:>16.4f}{'':>20}"
    )
