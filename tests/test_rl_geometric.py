"""The model-based reference of the RL benchmark (``fourrrr.rl.geometric``): a planted geometric error,
a planted dead band and a planted drift are recovered; where there is nothing to find, the fit keeps the
base."""

from __future__ import annotations

import numpy as np
import pytest

from fourrrr.errors import InputError
from fourrrr.model.description import DEFAULT_ROBOT
from fourrrr.model.error_model import transfer_matrix
from fourrrr.model.geometry import I_DALPHA, I_DXO, PARAMS_PER_CHAIN, Geometry
from fourrrr.model.joint_basis import EPS_SCALE_RAD, PeriodicFeatures
from fourrrr.model.kinematics import inverse
from fourrrr.rl.geometric import GeometricCompensator, fit_geometric
from fourrrr.rl.spaces import HOME_POSE
from fourrrr.rl.supervised import Moves

UM = 1e-3  # [mm]
NOMINAL = Geometry.nominal(DEFAULT_ROBOT)
P = PARAMS_PER_CHAIN * DEFAULT_ROBOT.n_chains
JOINT = PeriodicFeatures.of_count(24, 2)  # a reducer's transmission error: 15° period, 2 harmonics
# a reading's (δx, δy, r δφ) [mm] as a pose error [mm, mm, rad]
TO_POSE = np.array([1.0, 1.0, 1.0 / DEFAULT_ROBOT.orientation_arc_mm_per_rad])


def _noise(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    """1 µm of reading noise per component (phi: 1 µm of arc on the platform), as pose errors [mm, mm, rad]."""
    return rng.normal(0, UM, shape) * TO_POSE


class _PoseBase:
    """A base compensator whose command is the pose it aims at: a move then lands at aim + error."""

    def command(self, aim):
        return np.asarray(aim, dtype=np.float64)


def _targets(rng: np.random.Generator, k: int) -> np.ndarray:
    return np.column_stack([rng.uniform(-60, 60, (k, 2)), rng.uniform(-0.1, 0.1, k)])


def _je(targets: np.ndarray) -> np.ndarray:
    return transfer_matrix(NOMINAL, targets, weighted=True)


def _moves(target, previous, err, robot_index) -> Moves:
    return Moves(np.zeros((len(target), 10)), err, target, previous, robot_index, len(target))


def _planted(seed: int, k: int = 3000, robots: int = 10):
    """Moves over the square from the previous target (each robot's sequence), the planted geometric error
    vector (28,) [rad or mm]."""
    rng = np.random.default_rng(seed)
    d = rng.normal(0, 1e-3, P)  # 1 µm per mm-parameter: tens of µm at the platform
    d[I_DALPHA::PARAMS_PER_CHAIN] = rng.normal(0, 1e-4, DEFAULT_ROBOT.n_chains)  # [rad]
    target = _targets(rng, k)
    robot_index = np.tile(np.arange(robots), k // robots + 1)[:k]
    previous = np.empty_like(target)
    for r in range(robots):
        rows = np.flatnonzero(robot_index == r)
        previous[rows] = np.vstack([HOME_POSE, target[rows[:-1]]])
    return target, previous, robot_index, d, rng


def test_a_planted_geometric_error_is_recovered_and_pure_noise_keeps_the_base():
    target, previous, idx, d, rng = _planted(0)
    err = _je(target) @ d + _noise(rng, target.shape)
    fit = fit_geometric(_moves(target, previous, err, idx), DEFAULT_ROBOT, "static")
    assert not fit.fell_back
    comp = GeometricCompensator(_PoseBase(), fit, "static")
    new = _targets(np.random.default_rng(9), 200)
    true = _je(new) @ d
    left = comp.predicted_error(new) - true
    # 3,000 moves of 1 µm noise pin 28 parameters to ~0.1 µm of what they do at the platform; the planted
    # error itself is tens of µm
    assert np.sqrt(np.mean(left[:, :2] ** 2)) < 0.3 * UM < 0.03 * np.sqrt(np.mean(true[:, :2] ** 2))
    np.testing.assert_allclose(comp.command(new), new - comp.predicted_error(new), atol=1e-15)
    noise = _noise(rng, target.shape)
    null = fit_geometric(_moves(target, previous, noise, idx), DEFAULT_ROBOT, "static")
    spread = GeometricCompensator(_PoseBase(), null, "static").predicted_error(new)[:, :2]
    assert null.fell_back or np.sqrt(np.mean(spread**2)) < 0.2 * UM  # nothing found beyond a fraction of the noise


def test_a_planted_dead_band_is_told_apart_by_the_approach_and_only_by_the_history_variant():
    target, previous, idx, d, rng = _planted(1)
    half_band = np.array([6e-5, -4e-5, 8e-5, 5e-5])  # each servo's output lags by this on its move's side [rad]
    side = np.sign(inverse(NOMINAL, target) - inverse(NOMINAL, previous))
    je = _je(target)
    err = je @ d + np.einsum("kin,n->ki", je[:, :, I_DALPHA::PARAMS_PER_CHAIN] * side[:, None, :], half_band)
    err += _noise(rng, target.shape)
    moves = _moves(target, previous, err, idx)
    hist = GeometricCompensator(_PoseBase(), fit_geometric(moves, DEFAULT_ROBOT, "history", JOINT), "history")
    static = GeometricCompensator(_PoseBase(), fit_geometric(moves, DEFAULT_ROBOT, "static"), "static")
    point = np.array([[10.0, -20.0, 0.0]])
    from_a, from_b = np.array([[-50.0, -50.0, 0.0]]), np.array([[50.0, 40.0, 0.0]])
    sides = [np.sign(inverse(NOMINAL, point) - inverse(NOMINAL, p))[0] for p in (from_a, from_b)]
    assert np.any(sides[0] != sides[1])  # the two approaches move some servo from opposite sides
    alpha_cols = _je(point)[0][:, I_DALPHA::PARAMS_PER_CHAIN]
    want = alpha_cols @ (half_band * (sides[0] - sides[1]))  # what the dead band does between the two
    got = [hist.predicted_error(np.vstack([p, point]))[1] for p in (from_a, from_b)]
    np.testing.assert_allclose(got[0] - got[1], want, atol=0.3 * UM)
    assert np.hypot(*want[:2]) > 5 * UM  # a difference far above the tolerance
    same = [static.predicted_error(np.vstack([p, point]))[1] for p in (from_a, from_b)]
    np.testing.assert_array_equal(same[0], same[1])


def test_a_planted_transmission_error_is_recovered_by_the_structured_variant_alone():
    """A joint error periodic in each servo's angle (the base's basis): the structured fit finds it, the
    geometry alone does not; without the base's basis the structured variant is refused in one line."""
    target, previous, idx, d, rng = _planted(4)
    coef = rng.normal(0, 0.05, (DEFAULT_ROBOT.n_chains, JOINT.width))  # x EPS_SCALE_RAD: 50 µrad per term
    alpha = inverse(NOMINAL, target)
    eps = EPS_SCALE_RAD * np.einsum("knf,nf->kn", JOINT(alpha), coef)  # each servo's angle error [rad]
    je = _je(target)
    err = je @ d + np.einsum("kin,kn->ki", je[:, :, I_DALPHA::PARAMS_PER_CHAIN], eps) + _noise(rng, target.shape)
    moves = _moves(target, previous, err, idx)
    new = _targets(np.random.default_rng(10), 200)
    je_new = _je(new)
    eps_new = EPS_SCALE_RAD * np.einsum("knf,nf->kn", JOINT(inverse(NOMINAL, new)), coef)
    true = je_new @ d + np.einsum("kin,kn->ki", je_new[:, :, I_DALPHA::PARAMS_PER_CHAIN], eps_new)

    def left(variant: str) -> float:
        comp = GeometricCompensator(_PoseBase(), fit_geometric(moves, DEFAULT_ROBOT, variant, JOINT), variant)
        return float(np.sqrt(np.mean((comp.predicted_error(new) - true)[:, :2] ** 2)))

    assert left("structured") < 0.3 * UM  # 44 parameters from 3,000 moves of 1 µm noise
    assert left("static") > 2 * UM  # what the transmission error leaves a geometric fit
    with pytest.raises(InputError, match="joint-error basis"):
        fit_geometric(moves, DEFAULT_ROBOT, "structured")


def test_the_tracking_filter_follows_a_drift_the_static_fit_cannot():
    """Each robot's base shifts against the instrument with its own slow ramp (a planted drift of the
    base joints' positions): the held-out robots tell the fit that it walks, and on a new robot the
    filter's commands leave the noise, not the drift."""
    rng = np.random.default_rng(2)
    robots, per = 6, 400
    direction = np.zeros(P)
    direction[I_DXO::PARAMS_PER_CHAIN] = 1.0  # every base joint moves in x: the whole robot shifts [mm]
    target = _targets(rng, robots * per)
    idx = np.repeat(np.arange(robots), per)
    start = rng.normal(0, 0.02, robots)  # each robot's shift at its start [mm]
    ramp = rng.normal(0, 5e-5, robots)  # and its change per move [mm]
    shift = start[idx] + ramp[idx] * np.tile(np.arange(per), robots)
    err = _je(target) @ direction * shift[:, None] + _noise(rng, target.shape)
    order = np.argsort(np.tile(np.arange(per), robots), kind="stable")  # in time: the robots interleaved
    moves = _moves(target[order], target[order], err[order], idx[order])
    fit = fit_geometric(moves, DEFAULT_ROBOT, "tracking", JOINT)
    assert fit.walk_mm > 0 and fit.start_mm > 0  # the held-out robots show a walk and a spread
    comp = GeometricCompensator(_PoseBase(), fit, "tracking")
    assert comp.needs_feedback
    with pytest.raises(InputError, match="command_next"):
        comp.command(target[:2])

    def run(ramp_mm: float, start_mm: float, n: int = 300) -> np.ndarray:
        comp.reset()
        seq = _targets(np.random.default_rng(5), n)
        last, prev, left = np.zeros(3), HOME_POSE, []
        w = np.array([1.0, 1.0, DEFAULT_ROBOT.orientation_arc_mm_per_rad])
        for i, t in enumerate(seq):
            aim = comp.command_next(t, prev, last)
            e_true = _je(t[None])[0] @ direction * (start_mm + ramp_mm * i)
            landed = aim + e_true + _noise(np.random.default_rng([7, i]), (3,))
            left.append(landed - t)
            last, prev = (landed - t) * w, t
        return np.array(left)

    left = run(8e-5, 0.03)
    settled = left[50:, :2]
    # the drift goes from 30 to 54 µm; the filter leaves the 1 µm noise and about as much lag (1.6 µm)
    assert np.sqrt(np.mean(settled**2)) < 2.0 * UM
    static = GeometricCompensator(_PoseBase(), fit_geometric(moves, DEFAULT_ROBOT, "static"), "static")
    seq = _targets(np.random.default_rng(5), 300)
    drift = _je(seq) @ direction * (0.03 + 8e-5 * np.arange(300))[:, None]
    assert np.sqrt(np.mean((drift - static.predicted_error(seq))[50:, :2] ** 2)) > 10 * UM  # what it leaves
    np.testing.assert_array_equal(run(8e-5, 0.03), left)  # reset: a second run is the same run
    # a bad reading is refused in one line and loses nothing: the filter goes on as if it had not come
    comp.reset()
    first = comp.command_next(seq[0], HOME_POSE, np.zeros(3))
    state = comp._filter.theta.copy()
    for bad, match in (([np.nan, 0.0, 0.0], "last_error_mm"), ([0.0, 0.0], "last_error_mm")):
        with pytest.raises(InputError, match=match):
            comp.command_next(seq[1], seq[0], bad)
    with pytest.raises(InputError, match="target_pose"):
        comp.command_next([np.inf, 0.0, 0.0], seq[0], np.zeros(3))
    np.testing.assert_array_equal(comp._filter.theta, state)
    comp.reset()
    np.testing.assert_array_equal(comp.command_next(seq[0], HOME_POSE, np.zeros(3)), first)


def test_variants_are_checked():
    target, previous, idx, _, rng = _planted(3, k=100)
    moves = _moves(target, previous, _noise(rng, target.shape), idx)
    with pytest.raises(InputError, match="variant must be one of"):
        fit_geometric(moves, DEFAULT_ROBOT, "oracle")
    with pytest.raises(InputError, match="at least 5"):
        fit_geometric(moves.first(4, 4), DEFAULT_ROBOT, "static")
    fit = fit_geometric(moves, DEFAULT_ROBOT, "static")
    with pytest.raises(InputError, match="variant must be one of"):
        GeometricCompensator(_PoseBase(), fit, "oracle")


def test_every_evaluation_run_starts_the_filter_afresh():
    """The protocol runs each compensator on a fresh robot from home; a filter that kept what it learnt
    in one run would start the next elsewhere. The same tracking compensator twice in one evaluation
    gives the same errors, and a filter that walks does change its commands within a run."""
    from fourrrr.compensation import load_compensator
    from fourrrr.rl.evaluation import evaluate_approaches
    from fourrrr.rl.geometric import GeometricFit

    base = load_compensator("models/residual_mlp.json")
    fit = GeometricFit(DEFAULT_ROBOT, np.zeros(P), np.zeros((P, P)), np.full(3, 5 * UM), 1e-4, 3e-3, 1.0, False)
    comp = GeometricCompensator(base, fit, "tracking")
    ev = evaluate_approaches(
        {"base": base, "first": comp, "again": comp}, approaches=2, seed=0, backend="analytic", drift=True
    )
    np.testing.assert_array_equal(ev["first"]["true"], ev["again"]["true"])
    assert not np.array_equal(ev["first"]["true"], ev["base"]["true"])  # its readings moved its commands
