"""The cross-validation's folds trained as one (:mod:`fourrrr.compensation.residual_mlp.grouped`):
each fit's result is its separate fit's to rounding, no fit's data reaches another's weights, a
fit with fewer rows is not changed by the padding, and what cannot be stacked is refused or fitted
one by one."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from fourrrr.compensation.residual_mlp import grouped  # noqa: E402
from fourrrr.compensation.residual_mlp.network import MLPTrainConfig, ensemble_forward, fit_ensemble  # noqa: E402

CHAINS, WIDTH = 4, 9  # a 4-chain robot's features at 4 harmonics: 2·4 + 1 [-]
CFG = MLPTrainConfig(epochs=60, ensemble=2, hidden=8, weight_decay=1.0, select=False)
ROUNDING = 1e-10  # after 60 Adam steps a reordered sum has moved a prediction by ~1e-15 of its size [-]


def _fit(rng, m):
    """One fold's inputs: features (m, n, F), joint columns (m, 3, n), a target with a smooth joint
    error in it (m, 3) [mm, mm, rad], a linear prior (n, F) and Huber weights (m,)."""
    x = rng.uniform(-1, 1, (m, CHAINS, WIDTH))
    jac = rng.normal(size=(m, 3, CHAINS)) * np.array([1.0, 1.0, 1e-2])[None, :, None] * 50
    eps = np.sin(2 * x[..., 0]) * 1e-4  # a joint error the prior misses [rad] / EPS_SCALE_RAD scale
    target = np.einsum("mic,mc->mi", jac, eps) + rng.normal(size=(m, 3)) * np.array([1e-4, 1e-4, 1e-6])
    return x, jac, target, rng.normal(size=(CHAINS, WIDTH)) * 1e-2, rng.uniform(0.5, 1.0, m)


def _predict(params, x):
    with torch.no_grad():
        return ensemble_forward("structured", params, torch.tensor(x)).numpy()


def _grouped(fits, cfg=CFG):
    xs, jacs, targets, priors, weights = (list(f) for f in zip(*fits, strict=True))
    return grouped.fit_ensembles(xs, jacs, targets, cfg, priors, pose_weights=weights)


def test_each_fold_equals_its_own_fit_to_rounding():
    rng = np.random.default_rng(0)
    fits = [_fit(rng, m) for m in (37, 40, 38)]  # unequal folds: the shorter ones are padded
    together = _grouped(fits)
    for g, (x, jac, target, prior, w) in enumerate(fits):
        alone, _ = fit_ensemble("structured", x, jac, target, CFG, prior, pose_weights=w)
        a, b = _predict(alone, x), _predict(together[g], x)
        untrained = _predict(fit_ensemble("structured", x, jac, target, replace(CFG, epochs=0), prior)[0], x)
        assert np.abs(a - untrained).max() > 1e3 * ROUNDING * np.abs(a).max(), "the fit must have moved"
        assert np.abs(a - b).max() <= ROUNDING * np.abs(a).max(), g
        np.testing.assert_array_equal(together[g]["prior"].numpy(), prior)


def test_no_fold_reaches_another_folds_weights():
    rng = np.random.default_rng(1)
    fits = [_fit(rng, 40) for _ in range(3)]
    other = list(fits)
    x, jac, target, prior, w = fits[1]
    other[1] = (x, jac, -3 * target, prior, w)  # another fold 1: fold 0 and 2 must not notice
    a, b = _grouped(fits), _grouped(other)
    for g in (0, 2):
        for k in a[g]:
            assert torch.equal(a[g][k], b[g][k]), (g, k)
    assert not torch.equal(a[1]["w1"], b[1]["w1"])


def test_a_shorter_fold_is_not_changed_by_padding_rows():
    """The padding rows weigh zero: a fold of 37 rows trains alike beside a fold of 37 or of 60."""
    rng = np.random.default_rng(2)
    short, same, longer = _fit(rng, 37), _fit(rng, 37), _fit(rng, 60)
    a, b = _grouped([short, same])[0], _grouped([short, longer])[0]
    x = short[0]
    assert np.abs(_predict(a, x) - _predict(b, x)).max() <= ROUNDING * np.abs(_predict(a, x)).max()


def test_a_fold_whose_shapes_disagree_is_refused_by_number():
    rng = np.random.default_rng(3)
    fits = [_fit(rng, 30), _fit(rng, 30)]
    x, jac, target, prior, w = fits[1]
    fits[1] = (x, jac, target, prior, w[:-1])
    with pytest.raises(ValueError, match=r"^fit 1: .*pose weights \(29,\) disagree"):
        _grouped(fits)
    assert grouped.fit_ensembles([], [], [], CFG, [], pose_weights=[]) == []


def test_past_the_batch_limit_each_fold_is_fitted_alone(monkeypatch):
    """A fold too large for one batch draws its own seeded batches: the folds are then fitted one by
    one, so each is its separate fit to the byte."""
    monkeypatch.setattr(grouped, "MLP_BATCH_ROWS", 30)
    from fourrrr.compensation.residual_mlp import network

    monkeypatch.setattr(network, "MLP_BATCH_ROWS", 30)
    rng = np.random.default_rng(4)
    fits = [_fit(rng, 40), _fit(rng, 25)]
    cfg = replace(CFG, epochs=5)
    together = _grouped(fits, cfg)
    for g, (x, jac, target, prior, w) in enumerate(fits):
        alone, _ = fit_ensemble("structured", x, jac, target, cfg, prior, pose_weights=w)
        for k in alone:
            assert torch.equal(alone[k], together[g][k]), (g, k)
