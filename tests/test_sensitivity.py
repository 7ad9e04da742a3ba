"""GESI (SPEC §4): the paper's Fig. 5/6 conclusions, normalisation, the PNGs, the CLI."""

from __future__ import annotations

import numpy as np
import pytest

from fourrrr.calibration.sensitivity import figures, gesi, plot_gesi, workspace_grid
from fourrrr.cli import main
from fourrrr.model.description import shipped_robot
from fourrrr.model.geometry import CHAIN_PARAMS, Geometry

# its module fixtures are built once: the whole file runs on one pytest-xdist worker
pytestmark = pytest.mark.xdist_group("test_sensitivity")


@pytest.fixture(scope="module")
def fig6():
    return gesi(Geometry.nominal(), np.radians(0.05), 0.01)


@pytest.fixture(scope="module")
def fig5():
    return gesi(Geometry.nominal(), np.radians(0.01), 0.01)


def test_shape_names_and_normalisation(fig6):
    assert fig6.values.shape == (3, 28)
    assert fig6.names == Geometry.nominal().param_names
    assert np.all(fig6.values >= 0)
    np.testing.assert_allclose(fig6.values.sum(axis=1), 1.0, rtol=0, atol=1e-12)


def test_grid_covers_the_160mm_square():
    p = workspace_grid(41, 80.0)
    assert p.shape == (41 * 41, 3)
    assert p[:, 0].min() == -80 and p[:, 1].max() == 80 and np.all(p[:, 2] == 0)


def test_dalpha_dominates_every_dof_at_fig6(fig6):
    for dof in ("x", "y", "phi"):
        shares = fig6.kind_shares(dof)
        assert fig6.dominant_kind(dof) == "dalpha"
        others = max(v for k, v in shares.items() if k != "dalpha")
        assert shares["dalpha"] > 2 * others, shares  # measured 0.65 vs 0.25 (dbeta)
        assert fig6.dalpha_share(dof) > 0.5
        # the two largest single sources are actuated-joint offsets
        assert all(name.startswith("dalpha") for name, _ in fig6.top_sources(dof, 2))


def test_larger_angle_errors_strengthen_dalpha(fig5, fig6):
    """Fig. 5 -> Fig. 6: magnifying the angle errors five times weakens the other sources."""
    for dof in range(3):
        assert fig5.dominant_kind(dof) == "dalpha"
        assert fig6.dalpha_share(dof) > fig5.dalpha_share(dof) + 0.1
        length_kinds = [k for k in CHAIN_PARAMS if k not in ("dalpha", "dbeta")]
        l5 = sum(fig5.kind_shares(dof)[k] for k in length_kinds)
        l6 = sum(fig6.kind_shares(dof)[k] for k in length_kinds)
        assert l6 < 0.5 * l5


def test_x_from_chains_1_3_y_from_2_4_phi_from_all(fig6):
    assert fig6.dominant_chains("x") == (1, 3)
    assert fig6.dominant_chains("y") == (2, 4)
    cx, cy, cp = (fig6.chain_shares(d) for d in ("x", "y", "phi"))
    assert cx[[0, 2]].min() > 3 * cx[[1, 3]].max()  # measured 0.44 vs 0.06
    assert cy[[1, 3]].min() > 3 * cy[[0, 2]].max()
    assert cp.max() < 2 * cp.min()  # measured 0.25 each
    np.testing.assert_allclose(cp.sum(), 1.0)


def test_weighted_variant_same_conclusion():
    r = gesi(Geometry.nominal(), np.radians(0.05), 0.01, n_grid=21, weighted=True)
    np.testing.assert_allclose(r.values.sum(axis=1), 1.0, atol=1e-12)
    assert all(r.dominant_kind(d) == "dalpha" for d in range(3))
    assert r.dominant_chains("x") == (1, 3) and r.dominant_chains("y") == (2, 4)


def test_scale_invariance_and_grid_convergence(fig6):
    """Only the ratio of angle to length errors matters; the grid mean has converged."""
    r = gesi(Geometry.nominal(), 10 * np.radians(0.05), 10 * 0.01, n_grid=41)
    np.testing.assert_allclose(r.values, fig6.values, rtol=1e-10, atol=1e-14)
    coarse = gesi(Geometry.nominal(), np.radians(0.05), 0.01, n_grid=21)
    np.testing.assert_allclose(coarse.values, fig6.values, atol=5e-3)


@pytest.mark.parametrize("kwargs", [dict(angle_error_rad=0.0), dict(length_error_mm=np.nan), dict(n_grid=1)])
def test_invalid_arguments(kwargs):
    args = dict(angle_error_rad=1e-3, length_error_mm=0.01) | kwargs
    with pytest.raises(ValueError):
        gesi(Geometry.nominal(), **args)
    with pytest.raises(ValueError, match="DOF"):
        gesi(Geometry.nominal(), 1e-3, 0.01, n_grid=5).dalpha_share("z")


def _check_png(path):
    import matplotlib.image as mpimg

    img = mpimg.imread(path)
    h, w = img.shape[:2]
    assert w > 400 and h > 300
    rgb = img[..., :3]
    assert rgb.std() > 0.05  # not blank
    # several distinct colours (bars coloured by kind): red dalpha bars present
    red = (rgb[..., 0] > 0.7) & (rgb[..., 1] < 0.3) & (rgb[..., 2] < 0.3)
    assert red.sum() > 500


def test_figures_write_pngs(tmp_path):
    out = tmp_path / "figs"
    results = figures(out, n_grid=15)
    assert set(results) == {"fig5", "fig6"}
    assert np.isclose(np.degrees(results["fig5"].angle_error_rad), 0.01)
    assert np.isclose(np.degrees(results["fig6"].angle_error_rad), 0.05)
    assert results["fig6"].length_error_mm == 0.01
    for name in ("gesi_fig5.png", "gesi_fig6.png"):
        _check_png(out / name)
    assert sorted(p.name for p in out.iterdir()) == ["gesi_fig5.png", "gesi_fig6.png"]  # no temp files left


def test_plot_overwrites_atomically(tmp_path, fig6):
    path = tmp_path / "g.png"
    path.write_bytes(b"old")
    plot_gesi(fig6, path, title="test")
    _check_png(path)
    assert [p.name for p in tmp_path.iterdir()] == ["g.png"]


def test_cli(tmp_path, capsys):
    assert main(["sensitivity", "-o", str(tmp_path), "--grid", "11"]) == 0
    out = capsys.readouterr().out
    assert "dalpha" in out and "top 3" in out
    for dof in ("x", "y", "phi"):
        assert any(line.startswith(dof + " ") for line in out.splitlines())
    assert (tmp_path / "gesi_fig5.png").exists() and (tmp_path / "gesi_fig6.png").exists()


# --- issue 14: the GESI of any n-RRR ----------------------------------------------------------------


@pytest.fixture(scope="module")
def rrr3():
    from fourrrr.model.description import shipped_robot

    g = Geometry.nominal(shipped_robot("3rrr-120"))
    return {deg: gesi(g, np.radians(deg), 0.01) for deg in (0.01, 0.05)}, g


def test_3rrr_each_dalpha_dominates_as_in_the_paper(rrr3):
    """The 3RRR as the paper's 4RRR: in every DOF the actuated-joint offsets dominate (measured at
    Fig. 6: 0.65 of every DOF, dbeta next with 0.25), each dalpha_n is the largest source of its own
    chain, the two largest sources are dalpha's, and magnifying the angle errors strengthens them."""
    res, g = rrr3
    fig5, fig6 = res[0.01], res[0.05]
    assert fig6.values.shape == (3, 21) and fig6.names == g.param_names and fig6.n_chains == 3
    np.testing.assert_allclose(fig6.values.sum(axis=1), 1.0, rtol=0, atol=1e-12)
    for dof in range(3):
        shares = fig6.kind_shares(dof)
        assert fig6.dominant_kind(dof) == "dalpha" and fig5.dominant_kind(dof) == "dalpha"
        assert shares["dalpha"] > 2 * max(v for k, v in shares.items() if k != "dalpha"), shares
        assert all(name.startswith("dalpha") for name, _ in fig6.top_sources(dof, 2))
        for res_ in (fig5, fig6):
            per_chain = res_.by_chain_kind()[dof]  # (3 chains, 7 kinds)
            assert np.all(np.argmax(per_chain, axis=1) == CHAIN_PARAMS.index("dalpha"))
        assert fig6.dalpha_share(dof) > fig5.dalpha_share(dof) + 0.1


def test_3rrr_orientation_shares_follow_its_120_degree_symmetry(rrr3):
    """Rotating the 3RRR by 120° maps chain n onto chain n + 1: the sources a chain carries with it
    (dalpha, dL1, dbeta, dL3, dL2; not dXO, dYO, fixed in the base frame) weigh alike in δφ, which the
    rotation leaves unchanged. Only the square grid breaks the symmetry (measured: within 0.004)."""
    fig6 = rrr3[0][0.05]
    phi = fig6.by_chain_kind()[2]
    carried = [CHAIN_PARAMS.index(k) for k in ("dalpha", "dL1", "dbeta", "dL3", "dL2")]
    assert np.ptp(phi[:, carried], axis=0).max() < 0.01
    assert np.ptp(fig6.chain_shares("phi")) < 0.01


def test_3rrr_weighted_equals_paper_gesi(rrr3):
    """n = 3: no redundancy, Je_W = Je = J1⁻¹J2 whatever the stiffnesses, so both GESIs agree."""
    res, g = rrr3
    w = gesi(g, np.radians(0.05), 0.01, weighted=True)
    np.testing.assert_allclose(w.values, res[0.05].values, rtol=0, atol=1e-12)


def test_figures_of_a_3rrr(tmp_path):
    """The geometry carries its robot: the 3RRR's figures have its 3 chains (there is no second robot
    argument to disagree with it)."""
    results = figures(tmp_path, Geometry.nominal(shipped_robot("3rrr-120")), n_grid=11)
    assert results["fig6"].n_chains == 3 and "chains 1..3" in results["fig6"].table()
    for name in ("gesi_fig5.png", "gesi_fig6.png"):
        _check_png(tmp_path / name)
