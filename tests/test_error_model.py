"""Error model: J1/J2 structure, Je (paper) and Je_W (servo-weighted) against the nonlinear
forward kinematics they linearise."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from fourrrr.model import forward, inverse
from fourrrr.model.description import shipped_robot
from fourrrr.model.error_model import j1, j2, transfer_matrix
from fourrrr.model.geometry import PARAMS_PER_CHAIN, Geometry, is_angle, random_errors
from fourrrr.model.geometry import param_index as _param_index

NOMINAL = Geometry.nominal()
N_PARAMS = NOMINAL.n_params  # the paper's 4RRR: 28
IS_ANGLE = NOMINAL.is_angle
SCALE = np.where(IS_ANGLE, np.radians(0.05), 0.05)  # the paper's error size: 0.05°, 0.05 mm
L3 = NOMINAL.orientation_arc_mm_per_rad  # phi weighed as the arc on the platform circle: 112 mm


def param_index(name: str) -> int:
    """Index of a paper-robot parameter (4 chains)."""
    return _param_index(name, NOMINAL.n_chains)


coord = st.floats(-80.0, 80.0, allow_nan=False)
poses_st = st.tuples(coord, coord, st.floats(-0.1, 0.1, allow_nan=False)).map(np.array)
unit_errors = arrays(np.float64, N_PARAMS, elements=st.floats(-1.0, 1.0, allow_nan=False))
cases = st.sampled_from([("link", False), ("servo", True)])


def test_shapes_and_block_structure():
    p = np.array([30.0, -20.0, 0.05])
    assert j1(NOMINAL, p).shape == (4, 3)
    assert j2(NOMINAL, p).shape == (4, 28)
    assert transfer_matrix(NOMINAL, p).shape == (3, 28)
    batch = np.zeros((5, 3))
    assert j1(NOMINAL, batch).shape == (5, 4, 3)
    assert j2(NOMINAL, batch).shape == (5, 4, 28)
    assert transfer_matrix(NOMINAL, batch, weighted=True).shape == (5, 3, 28)
    b = j2(NOMINAL, p)
    for n in range(4):
        blk = slice(n * PARAMS_PER_CHAIN, (n + 1) * PARAMS_PER_CHAIN)
        mask = np.ones(28, dtype=bool)
        mask[blk] = False
        assert np.all(b[n, mask] == 0.0), "J2 must be block diagonal"
        assert b[n, param_index(f"dL2_{n + 1}")] == 1.0
        assert np.all(b[n, blk] != 0.0)
    a = j1(NOMINAL, p)
    np.testing.assert_allclose(np.hypot(a[:, 0], a[:, 1]), 1.0)  # rows [cos θ, sin θ, L3 sin(θ-γ)]
    assert np.all(np.abs(a[:, 2]) <= L3)


def test_batched_equals_rows():
    rng = np.random.default_rng(3)
    p = np.column_stack([rng.uniform(-80, 80, (6, 2)), rng.uniform(-0.1, 0.1, 6)])
    g = Geometry.from_errors(rng.uniform(-1, 1, 28) * SCALE)
    for w in (False, True):
        batch = transfer_matrix(g, p, weighted=w)
        np.testing.assert_allclose(
            batch, np.array([transfer_matrix(g, row, weighted=w) for row in p]), rtol=1e-13, atol=1e-13
        )


@pytest.mark.parametrize("model,weighted", [("link", False), ("servo", True)])
def test_columns_match_central_differences(model, weighted):
    p = np.array([40.0, -25.0, 0.03])
    a = inverse(NOMINAL, p)
    je = transfer_matrix(NOMINAL, p, weighted=weighted)
    for j in range(N_PARAMS):
        h = 1e-5 if IS_ANGLE[j] else 1e-3
        d = np.zeros(N_PARAMS)
        d[j] = h
        fd = (forward(Geometry.from_errors(d), a, model=model) - forward(Geometry.from_errors(-d), a, model=model)) / (
            2 * h
        )
        # central difference error O(h²) ~ 1e-6 relative; Je entries are O(1..300)
        np.testing.assert_allclose(
            je[:, j], fd, rtol=1e-5, atol=1e-6 * (1 + np.abs(je[:, j]).max()), err_msg=f"column {j}"
        )


@settings(max_examples=40, deadline=None)
@given(poses_st, unit_errors, cases)
def test_linearisation_remainder_is_second_order(p, u, case):
    """Commanding the nominal model on a robot with errors δd (0.05°/0.05 mm) misplaces it by
    forward - p = Je δd + O(|δd|²): halving δd quarters the remainder.

    Measured over 300 random cases: |remainder| ≤ 6e-4 mm and 5e-6 rad, ≤ 0.7 % of |Je δd|
    in position, halving ratio 3.97..4.03 (position)."""
    model, weighted = case
    d = u * SCALE
    a = inverse(NOMINAL, p)
    je = transfer_matrix(NOMINAL, p, weighted=weighted)

    def remainder(h):
        return forward(Geometry.from_errors(h * d), a, model=model) - p - je @ (h * d)

    r1, r2 = remainder(1.0), remainder(0.5)
    lin = je @ d
    rem1 = np.hypot(r1[0], r1[1]) + L3 * abs(r1[2])
    rem2 = np.hypot(r2[0], r2[1]) + L3 * abs(r2[2])
    size = np.hypot(lin[0], lin[1]) + L3 * abs(lin[2])
    assert np.hypot(r1[0], r1[1]) <= 2e-3
    assert abs(r1[2]) <= 2e-5
    assert rem1 <= 0.03 * size + 1e-7
    if rem1 > 1e-7:  # well above the 1e-11 solver tolerance
        assert 3.0 < rem1 / rem2 < 5.0, (rem1, rem2)


def test_weighted_differs_by_about_10_um_at_30_30():
    """SPEC §3: for 0.05° joint offsets Je and Je_W differ by about 10 µm at (30, 30) mm."""
    p = np.array([30.0, 30.0, 0.0])
    diff = transfer_matrix(NOMINAL, p) - transfer_matrix(NOMINAL, p, weighted=True)
    idx = [param_index(f"dalpha_{n}") for n in range(1, 5)]
    rng = np.random.default_rng(0)
    gaps = []
    for _ in range(500):  # random-sign 0.05° offsets on the four servos
        d = np.zeros(28)
        d[idx] = rng.choice([-1.0, 1.0], 4) * np.radians(0.05)
        gaps.append(np.hypot(*(diff @ d)[:2]))
    mean_um = 1e3 * np.mean(gaps)
    assert 5.0 < mean_um < 20.0, mean_um
    # alternating signs: the worst case, ~24 µm; the nonlinear models agree with the linear gap
    d = np.zeros(28)
    d[idx] = np.radians(0.05) * np.array([1, -1, 1, -1])
    lin_um = 1e3 * np.hypot(*(diff @ d)[:2])
    assert 15.0 < lin_um < 35.0
    g = Geometry.from_errors(d)
    a = inverse(NOMINAL, p)
    nl = forward(g, a, model="link") - forward(g, a, model="servo")
    assert abs(1e3 * np.hypot(nl[0], nl[1]) - lin_um) < 0.05 * lin_um


def test_weighted_equals_paper_at_centre():
    p = np.zeros(3)
    je, jw = transfer_matrix(NOMINAL, p), transfer_matrix(NOMINAL, p, weighted=True)
    np.testing.assert_allclose(je, jw, rtol=0, atol=1e-12)
    # and they are not trivially equal elsewhere
    q = np.array([30.0, 30.0, 0.0])
    assert np.abs(transfer_matrix(NOMINAL, q) - transfer_matrix(NOMINAL, q, weighted=True)).max() > 1e-3


def test_equal_stiffness_scale_invariant():
    p = np.array([-50.0, 20.0, 0.02])
    np.testing.assert_allclose(
        transfer_matrix(NOMINAL, p, weighted=True),
        transfer_matrix(NOMINAL, p, weighted=True, stiffness=[7.0] * 4),
        rtol=1e-12,
    )
    assert not np.allclose(
        transfer_matrix(NOMINAL, p, weighted=True), transfer_matrix(NOMINAL, p, weighted=True, stiffness=[1, 2, 3, 4])
    )


def test_pure_translation_errors():
    """Shifting every base joint by the same vector moves the platform by exactly that vector."""
    p = np.array([10.0, 60.0, 0.0])
    d = np.zeros(28)
    for n in range(1, 5):
        d[param_index(f"dXO_{n}")] = 0.03
        d[param_index(f"dYO_{n}")] = -0.02
    for w in (False, True):
        np.testing.assert_allclose(transfer_matrix(NOMINAL, p, weighted=w) @ d, [0.03, -0.02, 0.0], atol=1e-13)


# --- any planar n-RRR (SPEC §11): the shipped example robots ---------------------------------
@pytest.mark.parametrize("name", ["3rrr-120", "4rrr-asym"])
@pytest.mark.parametrize("model,weighted", [("link", False), ("servo", True)])
def test_columns_match_central_differences_any_robot(name, model, weighted):
    """Je (link model) and Je_W with the description's stiffnesses (servo model) are the
    derivatives of forward with respect to the 7n errors, on a robot that already has errors."""
    robot = shipped_robot(name)
    n_params = robot.n_params
    angle = is_angle(robot.n_chains)
    rng = np.random.default_rng(5)
    base = Geometry.from_errors(random_errors(rng, np.radians(0.05), 0.05, robot.n_chains), robot=robot)
    ws = robot.workspace
    for p in (np.array([0.6, -0.4, 0.3]), np.array([-0.9, 0.9, -1.0])) * np.array(
        [ws.half_width_mm, ws.half_width_mm, np.radians(ws.phi_half_range_deg)]
    ):
        a = inverse(base, p)
        je = transfer_matrix(base, p, weighted=weighted)
        assert je.shape == (3, n_params)
        for j in range(n_params):
            h = 1e-5 if angle[j] else 1e-3
            d = np.zeros(n_params)
            d[j] = h
            plus = forward(base.with_errors(base.errors + d), a, model=model)
            minus = forward(base.with_errors(base.errors - d), a, model=model)
            fd = (plus - minus) / (2 * h)
            # as for the paper's robot: the O(h²) remainder ~1e-6 relative, Je entries O(1..300)
            np.testing.assert_allclose(
                je[:, j], fd, rtol=1e-5, atol=1e-6 * (1 + np.abs(je[:, j]).max()), err_msg=f"{name} column {j}"
            )


@pytest.mark.parametrize("name", ["3rrr-120", "4rrr-asym"])
def test_shapes_any_robot(name):
    robot = shipped_robot(name)
    n = robot.n_chains
    g = Geometry.nominal(robot)
    batch = np.zeros((5, 3))
    assert j1(g, batch).shape == (5, n, 3)
    assert j2(g, batch).shape == (5, n, 7 * n)
    assert transfer_matrix(g, batch, weighted=True).shape == (5, 3, 7 * n)
    b = j2(g, np.array([10.0, 5.0, 0.0]))
    for c in range(n):
        mask = np.ones(7 * n, dtype=bool)
        mask[c * PARAMS_PER_CHAIN : (c + 1) * PARAMS_PER_CHAIN] = False
        assert np.all(b[c, mask] == 0.0)
    # a common shift of every base joint moves the platform by exactly that shift
    d = np.zeros(7 * n)
    for c in range(1, n + 1):
        d[_param_index(f"dXO_{c}", n)] = 0.03
        d[_param_index(f"dYO_{c}", n)] = -0.02
    for w in (False, True):
        np.testing.assert_allclose(
            transfer_matrix(g, np.array([10.0, 60.0, 0.0]), weighted=w) @ d, [0.03, -0.02, 0.0], atol=1e-13
        )
