"""The cross-validation's identities (``compensation.residual_mlp.selection``): leave-one-target-out
residuals of a ridge fit from its hat matrix, batched or per target, against brute-force refits."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from fourrrr.compensation.residual_mlp import selection as sel


def _refit_loo(a, pen, r, groups):
    """Brute force: the ridge fit refitted without each target, its residual at that target."""
    out = np.empty_like(r)
    for g in np.unique(groups):
        keep = groups != g
        ak, rk = a[keep].reshape(-1, a.shape[-1]), r[keep].reshape(-1)
        x = np.linalg.solve(ak.T @ ak + pen, ak.T @ rk)
        out[groups == g] = r[groups == g] - np.einsum("mip,p->mi", a[groups == g], x)
    return out


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 10_000), st.integers(6, 20), st.integers(1, 3), st.integers(1, 6), st.booleans())
def test_loo_residuals_are_the_refits(seed, n_targets, repeats, p, ragged):
    rng = np.random.default_rng(seed)
    groups = np.repeat(np.arange(n_targets), repeats)
    if ragged:  # one target measured once more: the per-target path
        groups = np.append(groups, 0)
    rng.shuffle(groups)
    a = rng.normal(size=(len(groups), 3, p))
    r = rng.normal(size=(len(groups), 3))
    pen = np.diag(rng.uniform(0.1, 2.0, p))
    a2, r2 = a.reshape(-1, p), r.reshape(-1)
    m_inv = np.linalg.inv(a2.T @ a2 + pen)
    e = r - np.einsum("mip,p->mi", a, m_inv @ (a2.T @ r2))
    want = _refit_loo(a, pen, r, groups)
    np.testing.assert_allclose(sel.loo_residuals(a, m_inv, e, groups), want, rtol=1e-7, atol=1e-9)
    np.testing.assert_allclose(sel.loo_residuals(a, m_inv, e, groups, batched=False), want, rtol=1e-7, atol=1e-9)
