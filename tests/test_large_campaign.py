"""A campaign of many rows (issue 28, class 10): every stage of calibration and training scales
linearly or as n log n in the rows. Each test fails on the code before it: the IDW held an (n, m)
distance matrix (10^5 targets: 80 GB), the left-out IDW and the repeat screen scanned every row for
each target, the selection scored every candidate on every row, the MLP trained full batch."""

from __future__ import annotations

import tracemalloc

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fourrrr.calibration.repeat_screen import _group_medians
from fourrrr.compensation.idw import EXACT_DISTANCE_MM, IDW_DENSE_MAX_POINTS, IDW_NEIGHBOURS, idw
from fourrrr.compensation.residual_mlp import folds
from fourrrr.compensation.residual_mlp.network import MLP_BATCH_ROWS, MLPTrainConfig, fit_ensemble

ARC_MM_PER_RAD = 112.0  # the paper robot's orientation arc [mm/rad]


def _cloud(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    pts = np.column_stack([rng.uniform(-60, 60, (n, 2)), rng.uniform(-0.03, 0.03, n)])
    return pts, rng.normal(0.0, 0.05, (n, 3))


def _brute_local(pts, vals, q, hidden=None):
    """Eq. 13 over the IDW_NEIGHBOURS nearest visible points of one query, written out."""
    d = np.sqrt(np.sum(((pts - q) * np.array([1.0, 1.0, ARC_MM_PER_RAD])) ** 2, axis=1))
    if hidden is not None:
        d[hidden] = np.inf
    near = np.argsort(d, kind="stable")[:IDW_NEIGHBOURS]
    if d[near[0]] < EXACT_DISTANCE_MM:
        return vals[near[0]]
    f = d[near] ** -3.0
    return f @ vals[near] / f.sum()


def test_idw_past_the_dense_limit_is_the_nearest_points_form_and_bounded_in_memory():
    n = 5 * IDW_DENSE_MAX_POINTS  # 20,480 points and as many queries: the dense form held 3.4 GB per temporary
    pts, vals = _cloud(n, 1)
    queries, _ = _cloud(n, 2)
    queries[0] = pts[7]  # exact at a measured pose
    tracemalloc.start()
    out = idw(pts, vals, queries, ARC_MM_PER_RAD)
    peak_mb = tracemalloc.get_traced_memory()[1] / 1e6
    tracemalloc.stop()
    assert peak_mb < 200.0, f"{peak_mb:.0f} MB for {n} x {n}: not bounded"
    np.testing.assert_array_equal(out[0], vals[7])
    for i in (1, 500, n - 1):
        np.testing.assert_allclose(out[i], _brute_local(pts, vals, queries[i]), rtol=1e-10, atol=1e-15)


def test_idw_hides_a_querys_own_group_in_both_forms():
    for n in (300, IDW_DENSE_MAX_POINTS + 300):
        pts, vals = _cloud(n, 3)
        groups = np.arange(n) // 3  # a target measured three times
        out = idw(pts, vals, pts, ARC_MM_PER_RAD, point_groups=groups, query_groups=groups)
        for i in (0, 4, n - 1):
            hidden = groups == groups[i]
            if n <= IDW_DENSE_MAX_POINTS:
                want = idw(pts[~hidden], vals[~hidden], pts[i : i + 1], ARC_MM_PER_RAD)[0]
            else:
                want = _brute_local(pts, vals, pts[i], hidden)
            np.testing.assert_allclose(out[i], want, rtol=1e-10, atol=1e-15)


def test_left_out_idw_of_a_large_campaign_matches_leaving_each_target_out(paper_campaign):
    from fourrrr.compensation.calibrate import calibrate
    from fourrrr.model import forward

    _, _, m = paper_campaign
    comp = calibrate(m.targets, m.alpha_cmd, m.measured_poses, "geometric+idw")
    # the 48 commands, each repeated as a distinct target with a tiny offset of its measurement
    k = IDW_DENSE_MAX_POINTS // 48 + 2
    a = np.repeat(m.alpha_cmd, k, axis=0)
    meas = np.repeat(m.measured_poses, k, axis=0) + np.random.default_rng(0).normal(0, 1e-3, (48 * k, 3)) * [1, 1, 1e-3]
    groups = np.arange(48 * k) // 2  # pairs of rows share a target
    out = folds.idw_loo_residuals(comp, a, meas, groups)
    pred = forward(comp.geometry, a, initial=meas)
    res = meas - pred
    for i in (0, 1, 3000, 48 * k - 1):
        hidden = groups == groups[i]
        want = res[i] - _brute_local(pred, res, pred[i], hidden)
        np.testing.assert_allclose(out[i], want, rtol=1e-9, atol=1e-13)


@settings(max_examples=40, deadline=None)
@given(st.lists(st.integers(0, 12), min_size=1, max_size=60), st.integers(0, 2**31 - 1))
def test_group_medians_are_each_groups_median(labels, seed):
    groups = np.asarray(labels, dtype=np.int64)
    values = np.random.default_rng(seed).normal(size=(len(groups), 3))
    present = np.unique(groups)
    want = np.array([np.median(values[groups == g], axis=0) for g in present])
    np.testing.assert_array_equal(_group_medians(values, groups, present), want)


def test_selection_scores_a_seeded_subsample_of_whole_targets():
    rng = np.random.default_rng(4)
    few = rng.uniform(-60, 60, (folds.CV_MAX_TARGETS, 3))
    assert folds.cv_rows(np.repeat(few, 2, axis=0), 0) is None  # every target scored
    many = np.repeat(rng.uniform(-60, 60, (3 * folds.CV_MAX_TARGETS, 3)), 2, axis=0)
    rows = folds.cv_rows(many, 7)
    assert rows is not None and len(rows) == 2 * folds.CV_MAX_TARGETS  # whole targets: both repeats of each
    assert len(np.unique(many[rows], axis=0)) == folds.CV_MAX_TARGETS
    np.testing.assert_array_equal(rows, folds.cv_rows(many, 7))
    assert not np.array_equal(rows, folds.cv_rows(many, 8))


def test_mlp_training_past_the_batch_limit_is_seeded_and_learns():
    rng = np.random.default_rng(5)
    n = MLP_BATCH_ROWS + 1000
    x = rng.uniform(-1, 1, (n, 3))
    target = np.column_stack([0.02 * np.sin(3 * x[:, 0]), 0.01 * x[:, 1] ** 2, 1e-4 * x[:, 2]])
    cfg = MLPTrainConfig(variant="pose", ensemble=2, hidden=16, epochs=300, progress=False)
    p1, loss1 = fit_ensemble("pose", x, None, target, cfg)
    p2, loss2 = fit_ensemble("pose", x, None, target, cfg)
    assert loss1 == loss2 and all(bool((p1[k] == p2[k]).all()) for k in p1)
    _, untrained = fit_ensemble(
        "pose", x, None, target, MLPTrainConfig(variant="pose", ensemble=2, hidden=16, epochs=0)
    )
    assert loss1 < 0.5 * untrained, (loss1, untrained)


@pytest.mark.slow
def test_training_on_more_targets_than_the_selection_scores_records_it(monkeypatch):
    from fourrrr.compensation.residual_mlp.training import train
    from fourrrr.measure import LaserTracker, run_campaign
    from fourrrr.model.geometry import Geometry
    from fourrrr.robots.presets import make_robot

    monkeypatch.setattr(folds, "CV_MAX_TARGETS", 150)
    rng = np.random.default_rng(6)
    targets = np.column_stack([rng.uniform(-60, 60, (600, 2)), np.zeros(600)])
    m = run_campaign(make_robot("paper", backend="analytic"), LaserTracker(seed=1), targets, progress=False)
    from fourrrr.compensation.calibrate import calibrate

    geo = calibrate(m.targets, m.alpha_cmd, m.measured_poses, "geometric", Geometry.nominal()).geometry
    res = train(geo, m.alpha_cmd, m.measured_poses, MLPTrainConfig(epochs=200, progress=False), targets=m.targets)
    cv = res.compensator.meta["training"]["cross_validation"]
    assert cv["subsample"] == {"targets": 150, "of": 600, "seed": 0}
    assert "150 of the 600 targets" in cv["rule"]
    assert res.reid is not None and res.reid.residuals.shape == (600, 3)  # the chosen model saw every row


def test_more_targets_than_a_model_file_can_list_are_refused_before_training(paper_campaign, monkeypatch):
    """A campaign of more distinct targets than a model file's domain may list (MAX_SUPPORT_POINTS) was
    trained for minutes, then refused by the file's schema at the save: now before anything is fitted."""
    from fourrrr.compensation.residual_mlp import training
    from fourrrr.errors import InputError
    from fourrrr.model.geometry import Geometry

    _, _, m = paper_campaign
    monkeypatch.setattr(training, "MAX_SUPPORT_POINTS", 40)
    called = []
    monkeypatch.setattr(training, "_train_structured", lambda *a, **k: called.append(1))
    with pytest.raises(InputError, match="48 distinct targets: a model file's domain lists at most 40"):
        training.train(Geometry.nominal(), m.alpha_cmd, m.measured_poses, targets=m.targets)
    assert not called
