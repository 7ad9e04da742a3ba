"""Kinematics: home angles, inverse/forward round trips, loop closure, workspace errors."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from fourrrr.model import WorkspaceError, chain_state, forward, inverse, servo_jacobian
from fourrrr.model.geometry import BETA_RAD, IS_ANGLE, N_PARAMS, Geometry

ANGLE_ERR = np.radians(0.05)  # the paper's size of angle errors [rad]
LENGTH_ERR = 0.05  # and of length errors [mm]
SCALE = np.where(IS_ANGLE, ANGLE_ERR, LENGTH_ERR)

coord = st.floats(-80.0, 80.0, allow_nan=False)
angle = st.floats(-0.1, 0.1, allow_nan=False)
poses_st = st.tuples(coord, coord, angle).map(lambda t: np.array(t))
# Error vectors of the paper's size: each entry within ±3 sigma (0.05°, 0.05 mm).
errors_st = arrays(np.float64, N_PARAMS, elements=st.floats(-3.0, 3.0, allow_nan=False)).map(lambda u: u * SCALE)
batch_st = st.lists(poses_st, min_size=1, max_size=12).map(np.array)
models = st.sampled_from(["servo", "link"])
modes = st.sampled_from([1, -1])

SETTINGS = settings(max_examples=60, deadline=None)


def _loop_gap(g: Geometry, poses: np.ndarray, alpha_cmd: np.ndarray) -> np.ndarray:
    """|C_n - B_n| - L2_n for true link angles alpha_cmd + dalpha, shape (n, 4) [mm]."""
    a = np.atleast_2d(alpha_cmd) + g.dalpha
    b = g.base[None] + g.L1[None, :, None] * np.stack([np.cos(a), np.sin(a)], axis=-1)
    c = g.platform_joints(np.atleast_2d(poses))
    return np.linalg.norm(c - b, axis=-1) - g.L2[None]


def test_home_angles():
    a = inverse(Geometry.nominal(), np.zeros(3))
    np.testing.assert_allclose(np.degrees(a), [-81.73, 8.27, 98.27, 188.27], atol=0.005)
    # chains are 90° apart by symmetry
    np.testing.assert_allclose(np.diff(np.degrees(a)), 90.0, atol=1e-9)
    # mode +1: B_n lies counter-clockwise of the ray O_n -> C_n
    g = Geometry.nominal()
    oc = g.platform_joints(np.zeros(3))[0] - g.base
    ob = g.L1[:, None] * np.stack([np.cos(a), np.sin(a)], axis=1)
    assert np.all(oc[:, 0] * ob[:, 1] - oc[:, 1] * ob[:, 0] > 0)
    am = inverse(g, np.zeros(3), mode=-1)
    ob = g.L1[:, None] * np.stack([np.cos(am), np.sin(am)], axis=1)
    assert np.all(oc[:, 0] * ob[:, 1] - oc[:, 1] * ob[:, 0] < 0)


def test_dalpha_is_zero_offset():
    d = np.zeros(28)
    d[IS_ANGLE & (np.arange(28) % 7 == 0)] = [0.001, -0.002, 0.003, -0.004]
    g = Geometry.from_errors(d)
    p = np.array([10.0, -20.0, 0.01])
    np.testing.assert_allclose(inverse(g, p), inverse(Geometry.nominal(), p) - g.dalpha, atol=1e-15)


@SETTINGS
@given(poses_st, errors_st, models, modes)
def test_round_trip_single(p, d, model, mode):
    g = Geometry.from_errors(d)
    a = inverse(g, p, mode=mode)
    assert a.shape == (4,)
    np.testing.assert_allclose(_loop_gap(g, p, a), 0.0, atol=1e-9)
    q = forward(g, a, model=model, mode=mode)
    assert q.shape == (3,)
    np.testing.assert_allclose(q[:2], p[:2], rtol=0, atol=1e-9)
    np.testing.assert_allclose(q[2], p[2], rtol=0, atol=1e-12)


@settings(max_examples=25, deadline=None)
@given(batch_st, errors_st, models, modes)
def test_round_trip_batched_equals_rows(p, d, model, mode):
    g = Geometry.from_errors(d)
    a = inverse(g, p, mode=mode)
    assert a.shape == (len(p), 4)
    np.testing.assert_allclose(a, np.array([inverse(g, row, mode=mode) for row in p]), rtol=0, atol=1e-14)
    np.testing.assert_allclose(_loop_gap(g, p, a), 0.0, atol=1e-9)
    q = forward(g, a, model=model, mode=mode)
    np.testing.assert_allclose(q[:, :2], p[:, :2], rtol=0, atol=1e-9)
    np.testing.assert_allclose(q[:, 2], p[:, 2], rtol=0, atol=1e-12)
    rows = np.array([forward(g, row, model=model, mode=mode) for row in a])
    np.testing.assert_allclose(q, rows, rtol=0, atol=1e-11)


@settings(max_examples=30, deadline=None)
@given(batch_st, errors_st)
def test_servo_forward_is_compliant_equilibrium(p, d):
    """Commands from the nominal model on an erroneous robot: the settled pose is a minimum of
    sum_n (alpha_n(pose) - alpha_true_n)^2 (zero gradient, cost rises in every direction)."""
    g = Geometry.from_errors(d)
    a = inverse(Geometry.nominal(), p)
    q = forward(g, a, model="servo")
    alpha_true = a + g.dalpha

    def cost(poses):
        return np.sum((chain_state(g, np.atleast_2d(poses)).alpha - alpha_true) ** 2, axis=1)

    st_ = chain_state(g, q)
    grad = np.einsum("nk,nki->ni", st_.alpha - alpha_true, servo_jacobian(g, st_))
    # residuals ~1e-5 rad, Jacobian ~5e-3 rad/mm: a non-stationary point would show ~1e-8
    assert np.all(np.abs(grad) < 1e-13)
    c0 = cost(q)
    for e in np.eye(3) * np.array([1e-3, 1e-3, 1e-5]):
        assert np.all(cost(q + e) >= c0) and np.all(cost(q - e) >= c0)
    # The errors move the pose by at most about a millimetre.
    assert np.all(np.abs(q[:, :2] - p[:, :2]) < 2.0)


@pytest.mark.parametrize("chain", [1, 2, 3, 4])
def test_unreachable_pose_names_chain(chain):
    g = Geometry.nominal()
    # 200 mm towards chain n's base puts the opposite chain (n + 2) out of reach, only it.
    opposite = (chain + 1) % 4 + 1
    p = 200 * np.array([np.cos(BETA_RAD[opposite - 1] + np.pi), np.sin(BETA_RAD[opposite - 1] + np.pi), 0.0])
    with pytest.raises(WorkspaceError) as exc:
        inverse(g, p)
    assert exc.value.chain == opposite
    assert f"chain {opposite}" in str(exc.value)
    good = np.zeros((3, 3))
    batch = np.vstack([good, p])
    with pytest.raises(WorkspaceError) as exc:
        inverse(g, batch)
    assert exc.value.chain == opposite and exc.value.index == 3


@settings(max_examples=40, deadline=None)
@given(arrays(np.float64, 4, elements=st.floats(-1.0, 1.0, allow_nan=False)), models)
def test_forward_never_nan(offset, model):
    """Arbitrary commands settle to a finite pose or raise WorkspaceError naming a chain."""
    g = Geometry.nominal()
    a = inverse(g, np.zeros(3)) + offset
    try:
        q = forward(g, a, model=model)
    except WorkspaceError as exc:
        assert exc.chain in (1, 2, 3, 4)
        assert f"chain {exc.chain}" in str(exc)
    else:
        assert np.all(np.isfinite(q))
        assert np.all(np.abs(chain_state(g, q[None]).cos_arg) <= 1.0)


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_nonfinite_input_raises_value_error(bad):
    g = Geometry.nominal()
    for fn, x in ((inverse, [0.0, bad, 0.0]), (forward, [0.0, 0.0, bad, 0.0])):
        with pytest.raises(ValueError, match="finite") as exc:
            fn(g, x)
        assert not isinstance(exc.value, WorkspaceError)
        with pytest.raises(ValueError, match="row 2,"):  # rows are counted from 1, as in a file
            fn(g, np.array([np.zeros(len(x)), x]))


def test_bad_arguments():
    g = Geometry.nominal()
    with pytest.raises(ValueError, match="shape"):
        inverse(g, np.zeros(4))
    with pytest.raises(ValueError, match="mode"):
        inverse(g, np.zeros(3), mode=0)
    with pytest.raises(ValueError, match="model"):
        forward(g, np.zeros(4), model="rigid")
    with pytest.raises(ValueError, match="stiffness"):
        forward(g, inverse(g, np.zeros(3)), stiffness=[1, 1, 1, 0])
