"""Kinematics: home angles, inverse/forward round trips, loop closure, workspace errors."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from fourrrr.model import WorkspaceError, chain_state, forward, inverse, servo_jacobian
from fourrrr.model.description import paper_robot, parse_robot, shipped_robot
from fourrrr.model.error_model import transfer_matrix
from fourrrr.model.geometry import Geometry, is_angle, random_errors
from fourrrr.model.nullspace import internal_force_basis, internal_force_direction

PAPER = paper_robot()
N_PARAMS = PAPER.n_params  # 28
IS_ANGLE = is_angle(PAPER.n_chains)
BETA_RAD = PAPER.angle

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


big_batch_st = st.lists(poses_st, min_size=9, max_size=30).map(np.array)  # past forward's plain-float path


@settings(max_examples=25, deadline=None)
@given(big_batch_st, big_batch_st, errors_st, models, st.floats(0.0, 20.0))
def test_a_rows_settled_pose_does_not_depend_on_the_rest_of_its_batch(p1, p2, d, model, start_mm):
    """The batched solver settles each row to the same bits alone or beside other rows, from the
    nominal guess or from a start up to 20 mm off (which the backtracking has to bring back); a row
    it cannot settle is refused by its index in either batch."""
    g = Geometry.from_errors(d)
    a1, a2 = inverse(g, p1), inverse(g, p2)
    s1 = p1 + start_mm * np.sin(np.arange(p1.size)).reshape(p1.shape) * np.array([1.0, 1.0, 1e-3])
    s2 = p2 - start_mm

    def settle(a, start):
        try:
            return forward(g, a, model=model, initial=start)
        except WorkspaceError as exc:
            return exc.index

    both = settle(np.concatenate([a1, a2]), np.concatenate([s1, s2]))
    alone = settle(a1, s1), settle(a2, s2)
    if isinstance(both, np.ndarray):
        assert np.array_equal(both[: len(p1)], alone[0]) and np.array_equal(both[len(p1) :], alone[1])
    else:  # the first row refused: in a1, or in a2 with a1 settled
        assert both == alone[0] if not isinstance(alone[0], np.ndarray) else both == len(p1) + alone[1]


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


# --- any planar n-RRR (SPEC §11): the shipped example robots ---------------------------------
ROBOTS = ["3rrr-120", "4rrr-asym", "paper-4rrr"]
unit = st.floats(-1.0, 1.0, allow_nan=False)
unit_pose = st.tuples(unit, unit, unit).map(np.array)  # scaled to a robot's study square below
seeds = st.integers(0, 2**32 - 1)


def _study_pose(robot, u: np.ndarray) -> np.ndarray:
    """A pose of the robot's study square and phi range from u in [-1, 1]^3 [mm, mm, rad]."""
    ws = robot.workspace
    return u * np.array([ws.half_width_mm, ws.half_width_mm, np.radians(ws.phi_half_range_deg)])


def _perturbed(robot, seed: int) -> Geometry:
    """The robot with 7n errors of the paper's size (0.05°, 0.05 mm sigma)."""
    rng = np.random.default_rng(seed)
    return Geometry.from_errors(random_errors(rng, ANGLE_ERR, LENGTH_ERR, robot.n_chains), robot=robot)


@pytest.mark.parametrize("name", ROBOTS)
@settings(max_examples=40, deadline=None)
@given(u=st.lists(unit_pose, min_size=1, max_size=6).map(np.array), seed=seeds, model=models, mode=modes)
def test_round_trip_any_robot(name, u, seed, model, mode):
    """forward(inverse(p)) = p within 1e-9 mm (phi as the arc it sweeps) over the study square."""
    robot = shipped_robot(name)
    g = _perturbed(robot, seed)
    p = _study_pose(robot, u)
    a = inverse(g, p, mode=mode)
    assert a.shape == (len(p), robot.n_chains)
    np.testing.assert_allclose(_loop_gap(g, p, a), 0.0, atol=1e-9)
    for q in (forward(g, a, model=model, mode=mode), np.array([forward(g, row, model=model, mode=mode) for row in a])):
        assert np.all(np.hypot(*(q - p)[:, :2].T) <= 1e-9)
        assert np.all(np.abs(q[:, 2] - p[:, 2]) * g.orientation_arc_mm_per_rad <= 1e-9)


@settings(max_examples=40, deadline=None)
@given(u=unit_pose, seed=seeds, offset=arrays(np.float64, 3, elements=st.floats(-1.0, 1.0, allow_nan=False)))
def test_3rrr_forward_is_exact(u, seed, offset):
    """A 3RRR has no redundancy: the settled pose satisfies all three chains exactly, whatever the
    commands (here 0.05° off a pose's), and in both compliance models; started from the previous
    pose it stays on that assembly."""
    robot = shipped_robot("3rrr-120")
    g = _perturbed(robot, seed)
    p = _study_pose(robot, u)
    a = inverse(g, p) + offset * ANGLE_ERR
    q = forward(g, a)
    np.testing.assert_allclose(inverse(g, q), a, rtol=0, atol=1e-12)
    np.testing.assert_allclose(_loop_gap(g, q, a), 0.0, atol=1e-9)
    np.testing.assert_allclose(forward(g, a, model="link"), q, rtol=0, atol=1e-9)
    np.testing.assert_allclose(forward(g, a, initial=p), q, rtol=0, atol=1e-9)


def test_3rrr_has_no_redundancy():
    robot = shipped_robot("3rrr-120")
    g = _perturbed(robot, 7)
    rng = np.random.default_rng(7)
    p = _study_pose(robot, rng.uniform(-1, 1, (20, 3)))
    je, jw = transfer_matrix(g, p), transfer_matrix(g, p, weighted=True)
    assert je.shape == (20, 3, 21)
    # Both are J1⁻¹J2; they differ by the rounding of the two normal-equation solves, which
    # grows with J1's condition number (< 10 here): relative ~cond² x 1e-16.
    np.testing.assert_allclose(jw, je, rtol=0, atol=1e-11 * np.abs(je).max())
    for pose in p[:5]:
        assert internal_force_basis(g, pose).shape == (3, 0)


@pytest.mark.parametrize("mode", [1, -1])
@settings(max_examples=30, deadline=None)
@given(u=unit_pose)
def test_asymmetric_robot_working_modes(mode, u):
    """4rrr-asym has chain 3 in mode -1: its elbow B_3 lies clockwise of the ray O_3 -> C_3, the
    others' counter-clockwise (mode=-1 flips every chain), anywhere in the study square."""
    robot = shipped_robot("4rrr-asym")
    g = Geometry.nominal(robot)
    np.testing.assert_array_equal(g.mode, [1.0, 1.0, -1.0, 1.0])
    p = _study_pose(robot, u)
    a = inverse(g, p, mode=mode)
    oc = g.platform_joints(p)[0] - g.base
    ob = g.L1[:, None] * np.stack([np.cos(a), np.sin(a)], axis=1)
    side = np.sign(oc[:, 0] * ob[:, 1] - oc[:, 1] * ob[:, 0])
    np.testing.assert_array_equal(side, mode * g.mode)


def test_stiffness_weighting_matters_and_is_linearised_by_je_w():
    """4rrr-asym's servos have stiffnesses (1, 1.3, 0.8, 1): the settled pose of a robot with
    errors differs from the equal-stiffness one by a measurable amount, and each is linearised by
    Je_W with its own stiffnesses (remainder second order: halving the errors quarters it)."""
    robot = shipped_robot("4rrr-asym")
    nominal = Geometry.nominal(robot)
    np.testing.assert_array_equal(nominal.stiffness, [1.0, 1.3, 0.8, 1.0])
    p = np.array([40.0, -30.0, 0.05])
    a = inverse(nominal, p)
    d = random_errors(np.random.default_rng(3), ANGLE_ERR, LENGTH_ERR, robot.n_chains)
    g = nominal.with_errors(d)
    q_own = forward(g, a)
    q_equal = forward(g, a, stiffness=np.ones(4))
    np.testing.assert_array_equal(forward(g, a, stiffness=robot.stiffness), q_own)  # the default
    gap_mm = np.hypot(*(q_own - q_equal)[:2])
    assert gap_mm > 1e-4  # 100 nm: 1e5 x the solver tolerance
    for k, q in ((robot.stiffness, q_own), (np.ones(4), q_equal)):
        jw = transfer_matrix(nominal, p, weighted=True, stiffness=k)
        r1 = q - p - jw @ d
        r2 = forward(nominal.with_errors(d / 2), a, stiffness=k) - p - jw @ (d / 2)
        size1 = np.hypot(r1[0], r1[1]) + nominal.orientation_arc_mm_per_rad * abs(r1[2])
        size2 = np.hypot(r2[0], r2[1]) + nominal.orientation_arc_mm_per_rad * abs(r2[2])
        assert size1 < 0.05 * gap_mm  # the linear model resolves the stiffness effect
        assert 3.0 < size1 / size2 < 5.0
    assert (
        np.abs(
            transfer_matrix(nominal, p, weighted=True)
            - transfer_matrix(nominal, p, weighted=True, stiffness=np.ones(4))
        ).max()
        > 1e-3
    )


@pytest.mark.parametrize("name", ["paper-4rrr", "4rrr-asym"])
@settings(max_examples=30, deadline=None)
@given(u=unit_pose, seed=seeds)
def test_internal_force_basis_of_4rrr(name, u, seed):
    """For n = 4 the basis is the one internal-force direction; Jᵀ n = 0 (torques along it move nothing)."""
    robot = shipped_robot(name)
    g = _perturbed(robot, seed)
    p = _study_pose(robot, u)
    basis = internal_force_basis(g, p)
    assert basis.shape == (4, 1)
    np.testing.assert_array_equal(basis[:, 0], internal_force_direction(g, p))
    jac = servo_jacobian(g, chain_state(g, p[None]))[0]  # (4, 3) [rad/mm, rad/rad]
    # |J| ~ 5e-3 rad/mm: an exact null vector leaves rounding ~1e-18
    np.testing.assert_allclose(jac.T @ basis, 0.0, atol=1e-15)
    assert np.linalg.norm(basis) == pytest.approx(1.0, abs=1e-15) and basis[0, 0] > 0


def test_internal_force_basis_of_5_chains():
    """n = 5 (a robot file the project does not ship): an orthonormal (5, 2) basis of Jᵀ's null space."""
    paper = paper_robot().to_dict()
    chains = paper["chains"][:3] + [dict(paper["chains"][3], platform_angle_deg=300.0), paper["chains"][3]]
    chains[3]["base_xy_mm"] = [400 * np.cos(np.radians(300.0)), 400 * np.sin(np.radians(300.0))]
    chains[4] = dict(chains[4], platform_angle_deg=340.0)
    chains[4]["base_xy_mm"] = [400 * np.cos(np.radians(340.0)), 400 * np.sin(np.radians(340.0))]
    robot = parse_robot(dict(paper, name="5rrr", chains=chains))
    g = _perturbed(robot, 11)
    for p in _study_pose(robot, np.random.default_rng(11).uniform(-1, 1, (10, 3))):
        basis = internal_force_basis(g, p)
        assert basis.shape == (5, 2)
        np.testing.assert_allclose(basis.T @ basis, np.eye(2), atol=1e-14)
        jac = servo_jacobian(g, chain_state(g, p[None]))[0]
        np.testing.assert_allclose(jac.T @ basis, 0.0, atol=1e-15)
        np.testing.assert_allclose(forward(g, inverse(g, p)), p, rtol=0, atol=1e-9)


def test_an_unreachable_pose_is_named_in_millimetres():
    """The reach error spoke of a "law-of-cosines argument 1.4103"; it now says where the platform
    joint is and what the chain's links span, in mm: chain 2's base is 400 mm from home, so the
    pose (300, 0) puts C2 at |(300 - 79.2, 79.2) - (-282.8, 282.8)| = 543.3 mm, beyond L1 + L2 = 487."""
    from fourrrr.errors import WorkspaceError

    with pytest.raises(WorkspaceError) as exc:
        inverse(Geometry.nominal(), np.array([[300.0, 0.0, 0.0]]))
    msg = str(exc.value)
    assert "chain 2" in msg and "|C2 - O2| = 543.261 mm" in msg and "3.000 .. 487.000 mm" in msg
    assert "law-of-cosines" not in msg


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.floats(-600, 600), st.floats(-600, 600), angle), min_size=1, max_size=5), errors_st)
def test_in_reach_agrees_with_check_reach(p, d):
    """forward's quick test of its settled poses decides as the full check that names the chain."""
    from fourrrr.model.kinematics import check_reach, in_reach

    g, poses = Geometry.from_errors(d), np.array(p)
    try:
        check_reach(g, chain_state(g, poses), "poses", poses)
        refused = False
    except WorkspaceError:
        refused = True
    assert in_reach(g, poses) is not refused
