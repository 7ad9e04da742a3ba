"""The pymunk robot (fourrrr.robots.pymunk_robot): accuracy against the analytic equilibrium, torques, determinism,
errors, clearance."""

from __future__ import annotations

import pickle
import re
from dataclasses import replace

import numpy as np
import pytest

import fourrrr.robots.pymunk_robot as sim
from fourrrr import WorkspaceError
from fourrrr.errors import MoveError, SimulationError
from fourrrr.measure.cell import SimulatedCell
from fourrrr.model import chain_state, forward, inverse, servo_jacobian
from fourrrr.model.description import DEFAULT_ROBOT, RobotDescription, shipped_robot
from fourrrr.model.geometry import I_DL2, PARAMS_PER_CHAIN, Geometry, random_errors
from fourrrr.model.nongeometric import NonGeometric
from fourrrr.robots.analytic import SERVO_STIFFNESS, TORQUE_TO_NM, AnalyticRobot, Robot, follower_tension
from fourrrr.robots.presets import robot_spec
from fourrrr.robots.pymunk_robot import PymunkRobot

TOL_XY_MM = 1e-4  # SPEC §5
TOL_PHI_RAD = 1e-6
N_CHAINS = Geometry.nominal().n_chains  # the paper's robot, which the tests below without a robot are of
EXAMPLE_ROBOTS = ("3rrr-120", "4rrr-asym")  # shipped robots other than the paper's (SPEC §11)


def _random_geometry(rng: np.random.Generator, robot: RobotDescription = DEFAULT_ROBOT) -> Geometry:
    """A true geometry: the robot's (default the paper's) 7n errors drawn at 0.05° / 0.05 mm."""
    nominal = Geometry.nominal(robot)
    return Geometry.from_errors(random_errors(rng, np.radians(0.05), 0.05, nominal.n_chains), nominal.robot)


def _command(g: Geometry, pose) -> np.ndarray:
    """What a controller with the nominal model commands: inconsistent for the true robot (preload)."""
    return inverse(g.nominal_of(), np.asarray(pose, dtype=float))


def _noisy() -> NonGeometric:
    amp = np.full((N_CHAINS, 2), 2e-5)
    phase = np.arange(2 * N_CHAINS, dtype=float).reshape(N_CHAINS, 2)
    return NonGeometric(
        transmission_amp_rad=amp, transmission_phase_rad=phase, servo_noise_rad=2e-5, clearance_mm=0.003
    )


def test_follows_robot_protocol():
    r = PymunkRobot(Geometry.nominal(), nongeometric=False)
    assert isinstance(r, Robot)
    assert r.nongeometric.to_dict() == NonGeometric.off().to_dict()
    np.testing.assert_array_equal(r.pose, np.zeros(3))
    assert max(r.joint_gaps_mm().values()) < 1e-9  # assembled closed at home


def test_settled_pose_matches_analytic_equilibrium():
    """54 (geometry, pose) pairs, each reached by moving from the previous settled state."""
    rng = np.random.default_rng(2024)
    worst_xy = worst_phi = 0.0
    count = 0
    for _ in range(3):
        g = _random_geometry(rng)
        robot = PymunkRobot(g)
        for i in range(18):
            phi = rng.uniform(-0.05, 0.05) if i % 3 == 0 else 0.0
            target = np.array([rng.uniform(-80, 80), rng.uniform(-80, 80), phi])
            a = _command(g, target)
            pose = robot.move(a)
            ref = forward(g, a)
            worst_xy = max(worst_xy, float(np.hypot(*(pose[:2] - ref[:2]))))
            worst_phi = max(worst_phi, abs(float(pose[2] - ref[2])))
            assert robot.last_settle.gap_mm <= sim.SETTLE_GAP_MM
            count += 1
    assert count >= 50
    assert worst_xy <= TOL_XY_MM, worst_xy
    assert worst_phi <= TOL_PHI_RAD, worst_phi


def test_small_and_large_moves_from_previous_state():
    g = _random_geometry(np.random.default_rng(5))
    robot = PymunkRobot(g)
    for target in ([1.0, 0.0, 0.0], [1.0, 1.0, 0.0], [21.0, 1.0, 0.0], [21.0, -19.0, 0.01], [-60.0, 70.0, 0.0]):
        a = _command(g, target)
        pose = robot.move(a)
        ref = forward(g, a)
        assert np.hypot(*(pose[:2] - ref[:2])) <= TOL_XY_MM
        assert abs(pose[2] - ref[2]) <= TOL_PHI_RAD
        # the robot moved there physically: it took steps and ended with every joint closed
        assert robot.last_settle.steps > 0
        assert max(robot.joint_gaps_mm().values()) <= sim.SETTLE_GAP_MM


def test_torques_match_statics_and_show_redundant_actuation():
    g = _random_geometry(np.random.default_rng(11))
    robot = PymunkRobot(g)
    pose = robot.move(_command(g, [30.0, 30.0, 0.0]))
    tau_sim = robot.servo_torques_Nm
    tau_ref, _ = follower_tension(g, pose, robot.rest_angles)
    tau_ref = tau_ref * TORQUE_TO_NM
    # Tolerance: the body angles differ from the rigid inverse kinematics at the reported pose by
    # |dalpha/dpose| * (pose error + joint gap); times k.
    state = chain_state(g, pose[None, :])
    jac = servo_jacobian(g, state)[0]  # (4, 3) rad per mm, mm, rad
    dx = np.array([TOL_XY_MM, TOL_XY_MM, TOL_PHI_RAD])
    dalpha = np.abs(jac) @ dx + sim.SETTLE_GAP_MM / g.L1 * 2
    tol = SERVO_STIFFNESS * dalpha * TORQUE_TO_NM
    assert np.all(np.abs(tau_sim - tau_ref) <= tol), (tau_sim - tau_ref, tol)
    # Redundant actuation: the servos fight each other (torques far above the tolerance) ...
    assert np.max(np.abs(tau_sim)) > 100 * np.max(tol)
    # ... while the net generalised force on the platform, sum_n tau_n d alpha_n / d pose, is ~0.
    net = jac.T @ tau_sim
    scale = np.abs(jac.T) @ np.abs(tau_sim)
    assert np.all(np.abs(net) <= 1e-3 * scale), (net, scale)
    # No geometric error, consistent commands: no fight, torques ~0.
    nominal = PymunkRobot(Geometry.nominal())
    nominal.move(inverse(Geometry.nominal(), [30.0, 30.0, 0.0]))
    assert np.max(np.abs(nominal.servo_torques_Nm)) < 1e-3 * np.max(np.abs(tau_sim))


def _sequence(robot, g):
    out = []
    for target in ([5.0, 0.0, 0.0], [5.0, 6.0, 0.0], [-20.0, 6.0, 0.01], [0.0, 0.0, 0.0]):
        out.append(robot.move(_command(g, target)))
        out.append(robot.servo_torques_Nm)
    return np.concatenate(out)


@pytest.mark.parametrize("ng", [_noisy(), robot_spec("paper").nongeometric], ids=["noisy", "paper"])
def test_bit_identical_for_same_seed(ng):
    g = _random_geometry(np.random.default_rng(3))
    a = _sequence(PymunkRobot(g, ng, seed=7), g)
    b = _sequence(PymunkRobot(g, ng, seed=7), g)
    assert np.array_equal(a, b)  # exactly, not allclose
    used = PymunkRobot(g, ng, seed=1)
    _sequence(used, g)
    used.reseed(7)  # a fresh world and noise stream
    assert np.array_equal(_sequence(used, g), a)


def test_different_seed_differs_when_noise_on():
    g = _random_geometry(np.random.default_rng(3))
    a = _sequence(PymunkRobot(g, _noisy(), seed=7), g)
    b = _sequence(PymunkRobot(g, _noisy(), seed=8), g)
    assert not np.array_equal(a, b)
    assert np.max(np.abs(a - b)) > 1e-4


def test_same_noise_draws_as_analytic_robot():
    g = _random_geometry(np.random.default_rng(4))
    ng = replace(_noisy(), clearance_on=False)
    pym, ana = PymunkRobot(g, ng, seed=9), AnalyticRobot(g, ng, seed=9)
    other = AnalyticRobot(g, ng, seed=10)
    for target in ([10.0, 0.0, 0.0], [10.0, -30.0, 0.0], [-45.0, 20.0, 0.02]):
        a = _command(g, target)
        p, q, r = pym.move(a), ana.move(a), other.move(a)
        assert np.hypot(*(p[:2] - q[:2])) <= TOL_XY_MM and abs(p[2] - q[2]) <= TOL_PHI_RAD
        assert np.hypot(*(p[:2] - r[:2])) > 10 * TOL_XY_MM  # the noise is visible


@pytest.mark.parametrize("bad, chain", [([0.1, np.nan, 0.2, 0.3], 2), ([0.1, 0.2, 0.3, np.inf], 4)])
def test_non_finite_command_names_chain_and_moves_nothing(bad, chain):
    g = Geometry.nominal()
    robot = PymunkRobot(g)
    before = robot.move(inverse(g, [10.0, 5.0, 0.0]))
    with pytest.raises(ValueError, match=f"chain {chain}"):
        robot.move(bad)
    np.testing.assert_array_equal(robot.pose, before)


def test_wrong_shape_command_raises():
    robot = PymunkRobot(Geometry.nominal())
    with pytest.raises(ValueError, match="4 joint angles"):
        robot.move([0.1, 0.2, 0.3])
    np.testing.assert_array_equal(robot.pose, np.zeros(3))


def test_unreachable_command_raises_workspace_error_before_moving(monkeypatch):
    """The reach check is model.forward's, done before anything is simulated."""
    g = Geometry.nominal()
    robot = PymunkRobot(g)
    before = robot.move(inverse(g, [10.0, 5.0, 0.0]))
    calls = []

    def refuse(geometry, alpha_cmd, **kw):
        calls.append(alpha_cmd)
        raise WorkspaceError("alpha_cmd row 0 is out of reach of chain 3", chain=3, index=0)

    monkeypatch.setattr(sim, "forward", refuse)
    steps_before = robot.last_settle
    with pytest.raises(WorkspaceError, match="chain 3") as info:
        robot.move(inverse(g, [12.0, 5.0, 0.0]))
    assert info.value.chain == 3 and len(calls) == 1
    np.testing.assert_array_equal(robot.pose, before)
    assert robot.last_settle is steps_before  # nothing was simulated
    monkeypatch.undo()
    assert robot.move(inverse(g, [10.0, 5.0, 0.0])) == pytest.approx(before, abs=1e-6)  # still usable


def test_absurd_stiffness_diverges_with_simulation_error():
    robot = PymunkRobot(Geometry.nominal(), stiffness=1e16)
    with pytest.raises(SimulationError, match="diverged"):
        robot.move(inverse(Geometry.nominal(), [5.0, 0.0, 0.0]))
    assert issubclass(SimulationError, RuntimeError)


def test_step_budget_raises_simulation_error(monkeypatch):
    monkeypatch.setattr(sim, "MAX_SETTLE_STEPS", 10)
    robot = PymunkRobot(Geometry.nominal())
    with pytest.raises(SimulationError, match="did not settle within 10 steps"):
        robot.move(inverse(Geometry.nominal(), [20.0, 0.0, 0.0]))


def _clearance_bound(g: Geometry, a: np.ndarray, c: float) -> float:
    """|pose shift| allowed by clearance: each follower link's length moves by 2c, transferred to the pose."""
    base = forward(g, a)
    total = 0.0
    for n in range(N_CHAINS):
        d = g.errors.copy()
        d[n * PARAMS_PER_CHAIN + I_DL2] += 2 * c
        total += float(np.hypot(*(forward(g.with_errors(d), a)[:2] - base[:2])))
    return total


def test_clearance_shift_is_bounded_and_matches_analytic_model():
    g = _random_geometry(np.random.default_rng(8))
    c = 0.005
    ng = replace(NonGeometric.off(), clearance_on=True, clearance_mm=c)
    pym, ana, free = PymunkRobot(g, ng), AnalyticRobot(g, ng), PymunkRobot(g)
    shifted = 0
    for target in ([10.0, 0.0, 0.0], [30.0, 30.0, 0.0], [-40.0, 20.0, 0.0], [20.0, -60.0, 0.03]):
        a = _command(g, target)
        p, q, f = pym.move(a), ana.move(a), free.move(a)
        shift = float(np.hypot(*(p[:2] - f[:2])))
        assert shift <= 1.01 * _clearance_bound(g, a, c)
        shifted += shift > 10 * TOL_XY_MM
        assert np.array_equal(pym.pin_sides, ana._side)
        assert np.hypot(*(p[:2] - q[:2])) <= TOL_XY_MM and abs(p[2] - q[2]) <= TOL_PHI_RAD
    assert shifted >= 3  # clearance is felt


def test_clearance_unloaded_target_stays_within_clearance():
    """Commands consistent with the true geometry leave ~no load: the pins may sit either way
    (the side model flips; SettleInfo.passes shows it) but the pose stays within the clearance."""
    g = _random_geometry(np.random.default_rng(8))
    c = 0.005
    ng = replace(NonGeometric.off(), clearance_on=True, clearance_mm=c)
    target = inverse(g, [0.0, 0.0, 0.0])
    for side in (+1, -1):
        robot = PymunkRobot(g, ng)
        robot.move(_command(g, [side * 40.0, side * 40.0, side * 0.03]))  # preloaded on the way
        pose = robot.move(target)
        assert 1 <= robot.last_settle.passes <= sim.MAX_CLEARANCE_PASSES
        assert np.hypot(*pose[:2]) <= _clearance_bound(g, target, c)
        ana = AnalyticRobot(g, ng)
        ana.move(_command(g, [side * 40.0, side * 40.0, side * 0.03]))
        assert np.hypot(*(pose[:2] - ana.move(target)[:2])) <= _clearance_bound(g, target, c)


# --- a failed move leaves the robot as it was (issue 12) -------------------------------------

_START = [10.0, 5.0, 0.0]  # a good pose to be at before the failing move [mm, mm, rad]
_DIVERGING_TURN_RAD = 0.5  # every servo 0.5 rad past the command of _START: the world flies apart [rad]


def _paper_robot(cls=PymunkRobot):
    spec = robot_spec("paper")  # servo noise on: a draw spent by a failed move would show
    return cls(spec.geometry, spec.nongeometric, seed=1, stiffness=spec.stiffness)


def _robot_state(robot) -> tuple:
    state = (robot.pose.tolist(), robot.servo_torques_Nm.tolist(), robot._rng.bit_generator.state)
    if isinstance(robot, PymunkRobot):
        alpha, theta = robot.link_angles()
        state += (
            robot.last_settle,
            alpha.tolist(),
            theta.tolist(),
            robot.joint_gaps_mm(),
            robot.pin_sides.tolist(),
            robot.rest_angles.tolist(),
        )
    return state


def _next_moves_equal(robot, twin) -> None:
    assert _robot_state(robot) == _robot_state(twin)
    for pose in ([12.0, 4.0, 0.0], [-30.0, 20.0, 0.01]):
        a = _command(robot.geometry, pose)
        assert robot.move(a).tolist() == twin.move(a).tolist()
        assert _robot_state(robot) == _robot_state(twin)


def test_diverged_move_is_undone_exactly():
    robot, twin = _paper_robot(), _paper_robot()
    a = _command(robot.geometry, _START)
    robot.move(a), twin.move(a)
    with pytest.raises(SimulationError, match="diverged") as info:
        robot.move(a + _DIVERGING_TURN_RAD)
    assert isinstance(info.value, MoveError) and isinstance(info.value, RuntimeError)
    assert re.search(r"alpha_cmd \(-0\.88\d*, .*\) rad, servo turn up to 0\.50\d* rad", str(info.value))  # the move
    _next_moves_equal(robot, twin)


def test_move_over_budget_is_undone_exactly(monkeypatch):
    robot, twin = _paper_robot(), _paper_robot()
    a = _command(robot.geometry, _START)
    robot.move(a), twin.move(a)
    monkeypatch.setattr(sim, "MAX_SETTLE_STEPS", 20)
    with pytest.raises(SimulationError, match="did not settle"):
        robot.move(_command(robot.geometry, [12.0, 4.0, 0.0]))
    monkeypatch.undo()
    _next_moves_equal(robot, twin)


@pytest.mark.parametrize("cls", [PymunkRobot, AnalyticRobot])
def test_unreachable_move_spends_no_noise_draw(cls):
    robot, twin = _paper_robot(cls), _paper_robot(cls)
    a = _command(robot.geometry, _START)
    robot.move(a), twin.move(a)
    with pytest.raises(WorkspaceError) as info:
        robot.move(a + np.array([-1.0, -1.0, 1.0, 1.0]))
    assert isinstance(info.value, MoveError) and info.value.chain in (1, 2, 3, 4)
    copy = pickle.loads(pickle.dumps(info.value))  # a vector env's worker sends it to the main process
    assert (type(copy), str(copy), copy.chain, copy.index) == (
        type(info.value),
        str(info.value),
        info.value.chain,
        info.value.index,
    )
    _next_moves_equal(robot, twin)


def test_interrupted_move_is_undone_before_the_next_one(monkeypatch):
    """Ctrl-C in the middle of a settle: the world is rebuilt when it is next used."""
    robot, twin = _paper_robot(), _paper_robot()
    a = _command(robot.geometry, _START)
    robot.move(a), twin.move(a)
    calls = []

    def interrupt():
        calls.append(1)
        if len(calls) == 3:
            raise KeyboardInterrupt
        return (1.0, 1.0)  # still moving

    monkeypatch.setattr(robot, "_speeds", interrupt)
    with pytest.raises(KeyboardInterrupt):
        robot.move(_command(robot.geometry, [12.0, 4.0, 0.0]))
    monkeypatch.undo()
    _next_moves_equal(robot, twin)


def test_robots_say_they_restore_a_failed_move():
    assert PymunkRobot.restores_failed_move is True and AnalyticRobot.restores_failed_move is True
    assert SimulatedCell(AnalyticRobot(Geometry.nominal())).restores_failed_move is True


# --- any planar n-RRR (SPEC §11): the shipped 3RRR and asymmetric 4RRR --------------------------


def _settled_reference(g: Geometry, a: np.ndarray, previous: np.ndarray) -> np.ndarray:
    """The analytic settled pose: the stiffness-weighted equilibrium (n >= 4), the exact forward
    kinematics on the assembly nearest the previous pose (n = 3)."""
    return forward(g, a, initial=previous) if g.n_chains == 3 else forward(g, a)


@pytest.mark.parametrize("name", EXAMPLE_ROBOTS)
def test_settled_pose_matches_analytic_equilibrium_of_any_robot(name):
    """Over the robot's study square and orientation range, each pose reached from the previous
    one, with 7n random geometric errors: pymunk = the analytic compliant equilibrium."""
    desc = shipped_robot(name)
    rng = np.random.default_rng(17)
    g = _random_geometry(rng, desc)
    robot, ana = PymunkRobot(g), AnalyticRobot(g)
    assert [s.stiffness for s in robot._springs] == list(SERVO_STIFFNESS * desc.stiffness)
    half, phi = desc.workspace.half_width_mm, np.radians(desc.workspace.phi_half_range_deg)
    worst_xy = worst_phi = 0.0
    ref = np.zeros(3)
    for i in range(14):
        target = np.array([rng.uniform(-half, half), rng.uniform(-half, half), rng.uniform(-phi, phi) * (i % 2)])
        a = _command(g, target)
        ref = _settled_reference(g, a, ref)
        pose, q = robot.move(a), ana.move(a)
        assert np.hypot(*(q[:2] - ref[:2])) <= 1e-9 and abs(q[2] - ref[2]) <= 1e-12
        worst_xy = max(worst_xy, float(np.hypot(*(pose[:2] - ref[:2]))))
        worst_phi = max(worst_phi, abs(float(pose[2] - ref[2])))
        assert robot.last_settle.gap_mm <= sim.SETTLE_GAP_MM
        if g.n_chains == 3:  # non-redundant: every chain exactly where commanded, no servo preload
            np.testing.assert_allclose(inverse(g, ref), a, atol=1e-12)
    assert worst_xy <= TOL_XY_MM, worst_xy
    assert worst_phi <= TOL_PHI_RAD, worst_phi


def test_asymmetric_robot_balances_unequal_servo_stiffnesses():
    """Redundant with servos of stiffness k_n = SERVO_STIFFNESS × (1, 1.3, 0.8, 1): the torques
    k_n (rest - alpha) fight, their net generalised force on the platform is ~0."""
    g = _random_geometry(np.random.default_rng(11), shipped_robot("4rrr-asym"))
    robot = PymunkRobot(g)
    pose = robot.move(_command(g, [30.0, -20.0, 0.02]))
    tau = robot.servo_torques_Nm
    tau_ref, _ = follower_tension(g, pose, robot.rest_angles)
    rest_minus_alpha = robot.rest_angles - robot.link_angles()[0]
    np.testing.assert_allclose(tau / rest_minus_alpha, SERVO_STIFFNESS * g.stiffness * TORQUE_TO_NM, rtol=1e-12)
    jac = servo_jacobian(g, chain_state(g, pose[None, :]))[0]
    assert np.max(np.abs(tau)) > 1e3 * np.max(np.abs(tau - tau_ref * TORQUE_TO_NM))
    net = jac.T @ tau
    assert np.all(np.abs(net) <= 1e-3 * (np.abs(jac.T) @ np.abs(tau))), net


@pytest.mark.parametrize("cls", [PymunkRobot, AnalyticRobot])
def test_nongeometric_errors_are_per_chain(cls):
    g = Geometry.nominal(shipped_robot("3rrr-120"))
    with pytest.raises(ValueError, match="4 rows of harmonics for a robot of 3 chains"):
        cls(g, _noisy())
    robot = cls(g, replace(_noisy(), transmission_amp_rad=np.full((3, 2), 2e-5), transmission_phase_rad=None))
    with pytest.raises(ValueError, match="expected 3 joint angles"):
        robot.move(inverse(Geometry.nominal(), np.zeros(3)))
    pose = robot.move(inverse(g, [10.0, 5.0, 0.0]))
    assert 1e-5 < np.hypot(pose[0] - 10.0, pose[1] - 5.0) < 0.1  # transmission, noise and clearance felt
