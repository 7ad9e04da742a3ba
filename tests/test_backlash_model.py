"""The dead band in the model class (issue 27): the backlash column of the joint basis, its
re-identification, the cross-validation that decides it, the compensator that takes the approach,
the plan that sees it, the files that carry it, and the yardsticks that know it."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fourrrr.calibration import approach_statement, both_sides, reidentify
from fourrrr.calibration.reidentify import EPS_SCALE_RAD
from fourrrr.errors import CSVFormatError, InputError
from fourrrr.evaluation.floor import (
    fit_floor,
    noise_free_copy,
    oracle_compensator,
    score,
    transmission_basis,
    true_basis,
)
from fourrrr.measure import (
    TEST_POINTS,
    LaserTracker,
    direction_varied_plan,
    plan,
    plan_approaches,
    read_csv,
    run_campaign,
    write_csv,
)
from fourrrr.model.description import DEFAULT_ROBOT
from fourrrr.model.geometry import Geometry
from fourrrr.model.joint_basis import (
    DIRECTION_KEY,
    DirectedFeatures,
    PeriodicFeatures,
    approach_direction,
    features_from_dict,
)
from fourrrr.model.kinematics import inverse
from fourrrr.robots.presets import make_robot


def _campaign(preset: str, plan_name: str, robot_seed: int = 0, seed: int = 0, backend: str = "analytic"):
    sim = make_robot(preset, backend=backend, seed=seed, robot_seed=robot_seed)
    m = run_campaign(
        sim,
        LaserTracker(seed=[seed, 1]),
        plan(plan_name),
        progress=False,
        approach_from=plan_approaches(plan_name),
    )
    return sim, m


# --- the basis ---------------------------------------------------------------------------------


@settings(max_examples=40, deadline=None)
@given(st.lists(st.floats(-3.0, 3.0), min_size=4, max_size=4), st.lists(st.floats(-3.0, 3.0), min_size=4, max_size=4))
def test_approach_direction_is_the_sign_of_the_move(cmd, start):
    s = approach_direction(np.array(cmd), np.array(start))
    d = np.array(cmd) - np.array(start)
    assert np.array_equal(s, np.where(d > 1e-9, 1.0, np.where(d < -1e-9, -1.0, 0.0)))
    # a move and its way back go opposite ways, joint by joint
    assert np.array_equal(approach_direction(np.array(start), np.array(cmd)), -s)


def test_directed_basis_appends_the_direction_and_round_trips():
    base = PeriodicFeatures.of_count(24, 2)
    f = DirectedFeatures(base)
    alpha = np.linspace(-1, 1, 12).reshape(3, 4)
    s = np.sign(alpha)
    phi = f(alpha, s)
    assert phi.shape == (3, 4, base.width + 1) and f.width == base.width + 1
    assert np.array_equal(phi[..., :-1], base(alpha)) and np.array_equal(phi[..., -1], s)
    d = f.to_dict()
    assert DIRECTION_KEY in d and features_from_dict(d) == f
    assert features_from_dict(base.to_dict()) == base
    with pytest.raises(InputError, match="approach direction"):
        f(alpha)


# --- the re-identification recovers a planted dead band -------------------------------------------


def test_reidentify_recovers_the_dead_band_from_a_direction_varied_plan():
    """Noise off: the backlash robot measured on the direction-varied plan; the true model class (its
    transmission harmonics and the backlash column) refitted from our geometric calibration gives
    each chain's b_n = -w_n / 2 to within a few percent of the dead band (the encoder's count, 6 µrad,
    and the clearance's ±2 µm are what is left)."""
    from fourrrr.compensation.calibrate import calibrate

    sim = make_robot("paper", backend="analytic", seed=0, nongeometric=True)
    quiet = noise_free_copy(sim)
    m = run_campaign(
        quiet, LaserTracker(seed=[0, 1]), plan("direction-varied"), progress=False,
        approach_from=plan_approaches("direction-varied"),
    )  # fmt: skip
    geo = calibrate(m.targets, m.alpha_cmd, m.measured_poses, "geometric", Geometry.nominal()).geometry
    basis = true_basis(sim.nongeometric)
    s = approach_direction(m.alpha_cmd, m.approach_cmd)
    fit = reidentify(geo, m.alpha_cmd, m.true_poses, basis, direction=s)
    b = fit.coef[:, -1] * EPS_SCALE_RAD  # [rad]
    want = -0.5 * sim.nongeometric.backlash_rad
    np.testing.assert_allclose(b, want, atol=0.1 * float(np.max(np.abs(want))))


# --- the plan -----------------------------------------------------------------------------------


def test_direction_varied_plan_approaches_every_pose_from_both_sides():
    rows = direction_varied_plan()
    assert rows.shape == (48, 6)
    t, via = plan("direction-varied"), plan_approaches("direction-varied")
    assert np.array_equal(t, rows[:, :3]) and np.array_equal(via, rows[:, 3:])
    assert np.array_equal(t[0::2], t[1::2]) and len(np.unique(t, axis=0)) == 24
    assert plan_approaches("paper48") is None
    nominal = Geometry.nominal()
    cmd, start = inverse(nominal, t), inverse(nominal, via)
    # every joint of every target reached once from each side (the nominal robot's commands)
    assert both_sides(t, cmd, start).all()


def test_campaign_records_where_each_pose_came_from():
    sim, m = _campaign("paper", "direction-varied")
    nominal = Geometry.nominal()
    np.testing.assert_array_equal(m.approach_cmd[0::2], np.broadcast_to(inverse(nominal, np.zeros(3)), (24, 4)))
    np.testing.assert_array_equal(m.approach_cmd[1::2], inverse(nominal, plan_approaches("direction-varied")[1::2]))
    # a target approached from both sides is two poses, not a repeat: a dead band acts between them
    assert m.repeatability() is None
    _, home = _campaign("paper", "paper48")
    assert home.approach_cmd is None  # from home: the paper's protocol, recorded as before
    # the two approaches of one target differ by the dead band's lag: tens of µm (the repeat scatter is ~3)
    gap = np.hypot(*(m.true_poses[0::2, :2] - m.true_poses[1::2, :2]).T) * 1e3
    assert np.median(gap) > 10.0, np.median(gap)


def test_approach_statement_says_what_the_plan_separates():
    _, m = _campaign("paper", "direction-varied")
    assert approach_statement(m.targets, m.alpha_cmd, None).startswith("approach: every pose from home")
    text = approach_statement(m.targets, m.alpha_cmd, m.approach_cmd)
    assert text.startswith("approach: 24 of 24 targets reached from both sides")


# --- the files ----------------------------------------------------------------------------------


def test_measurement_csv_carries_the_approach(tmp_path):
    _, m = _campaign("paper", "direction-varied")
    path = tmp_path / "dv.csv"
    write_csv(path, m)
    header = path.read_text().splitlines()[0]
    assert header.endswith("from_alpha1_deg,from_alpha2_deg,from_alpha3_deg,from_alpha4_deg")
    back = read_csv(path)
    np.testing.assert_array_equal(back.approach_cmd, m.approach_cmd)
    np.testing.assert_array_equal(back.alpha_cmd, m.alpha_cmd)
    # a from-home campaign's file keeps the SPEC §10 header
    _, home = _campaign("paper-no-backlash", "paper48")
    write_csv(tmp_path / "home.csv", home)
    assert read_csv(tmp_path / "home.csv").approach_cmd is None
    # a bad approach angle is named by row and column
    lines = path.read_text().splitlines()
    cells = lines[3].split(",")
    cells[-2] = "1e9"
    lines[3] = ",".join(cells)
    (tmp_path / "bad.csv").write_text("\n".join(lines) + "\n")
    with pytest.raises(CSVFormatError, match=r"row 3.*from_alpha3_deg"):
        read_csv(tmp_path / "bad.csv")


# --- the yardsticks -----------------------------------------------------------------------------


def test_oracle_and_floor_know_the_dead_band():
    """On the noise-free backlash robot the oracle (true geometry, transmission and dead band) leaves
    only the encoder's rounding and the clearance (< 3 µm at P1..P8); without the dead band the same
    truth leaves its lag, ~10 µm."""
    from fourrrr.evaluation.floor import JointErrorCompensator

    sim = make_robot("paper", backend="analytic", seed=0)
    quiet = noise_free_copy(sim)
    oracle = score(quiet, oracle_compensator(quiet), TEST_POINTS, 0, bias=False).rms_um()
    blind = JointErrorCompensator(quiet.geometry, lambda link, s: quiet.nongeometric.transmission(link))
    without = score(quiet, blind, TEST_POINTS, 0, bias=False).rms_um()
    assert oracle < 3.0 and without > 3 * oracle, (oracle, without)
    assert isinstance(true_basis(sim.nongeometric), DirectedFeatures)
    assert true_basis(make_robot("paper-no-backlash", backend="analytic").nongeometric) == transmission_basis(
        sim.nongeometric
    )


# --- the cross-validation decides, and the compensator takes the approach -----------------------------


@pytest.fixture(scope="module")
def trained():
    """The structured model trained on robot 0 of the backlash and of the paper preset (paper48, from
    home), fewer epochs than the default (the choice is the linear fits', the MLP only competes)."""
    pytest.importorskip("torch")
    from fourrrr.compensation.registry import FitContext, fit_methods
    from fourrrr.compensation.residual_mlp import MLPTrainConfig

    out = {}
    for preset in ("paper", "paper-no-backlash"):
        sim, m = _campaign(preset, "paper48")
        cfg = MLPTrainConfig(variant="structured", seed=0, epochs=300, progress=False)
        out[preset] = (sim, m, fit_methods(FitContext(m, {"structured": cfg})))
    return out


def test_cross_validation_takes_the_term_only_where_the_robot_has_a_dead_band(trained):
    chosen = {k: v[2]["mlp-structured"].meta["training"]["cross_validation"] for k, v in trained.items()}
    assert chosen["paper"]["backlash"] and chosen["paper"]["chosen"].endswith("+backlash")
    assert not chosen["paper-no-backlash"]["backlash"], chosen["paper-no-backlash"]["chosen"]
    # the paper robot's twins were scored, and held back by the one-standard-error rule
    assert any(c["candidate"].endswith("+backlash") for c in chosen["paper-no-backlash"]["curve"])
    assert not trained["paper-no-backlash"][2]["mlp-structured"].direction_dependent
    # the report says why: the term's own win, or the twins held back
    assert "backlash term beat the same basis" in chosen["paper"]["why"] or chosen["paper"]["chosen"] == "mlp"
    assert chosen["paper-no-backlash"]["held_back"] and "held back" in chosen["paper-no-backlash"]["why"]


def test_the_fallback_is_said_when_no_learned_candidate_beats_it():
    from fourrrr.compensation.residual_mlp import selection as sel
    from fourrrr.compensation.residual_mlp.cross_validation import why_chosen

    assert "fallback commands everywhere" in why_chosen(sel.Candidate(sel.BASELINE), set())
    assert why_chosen(sel.Candidate("linear-h8", 8), set()) == "the lowest left-out score"
    # a twin stands only by more than one standard error of its basis's score
    assert sel.backlash_stands({"score": 1.0}, {"score": 2.0, "se": 0.5})
    assert not sel.backlash_stands({"score": 1.6}, {"score": 2.0, "se": 0.5})


def test_learned_model_is_near_its_floor_and_better_than_geometric_idw(trained):
    """Backlash robot 0, from home: within 1.3× the fit floor (the true class, dead band included) on
    P1..P8's bias and never worse than geometric + IDW."""
    sim, m, comps = trained["paper"]
    quiet = noise_free_copy(sim)
    floor = fit_floor(comps["geometric"].geometry, m.alpha_cmd, m.measured_poses, sim.nongeometric)
    b = {k: score(sim, c, TEST_POINTS, 0, 1, noise_free=quiet).rms_um("bias") for k, c in
         {"learned": comps["mlp-structured"], "floor": floor, "idw": comps["geometric+idw"]}.items()}  # fmt: skip
    assert b["learned"] <= 1.3 * b["floor"] + 0.5 and b["learned"] < b["idw"], b


def test_commands_depend_on_the_approach_and_survive_the_model_file(trained, tmp_path):
    from fourrrr.compensation import load_compensator

    comp = trained["paper"][2]["mlp-structured"]
    assert comp.direction_dependent
    t = np.array([[50.0, 0.0, 0.0], [10.0, 0.0, 0.0], [-20.0, 25.0, 0.0]])
    home = comp.command(t)
    prev = comp.command(t, approach="previous")
    np.testing.assert_array_equal(home[0], prev[0])  # row 1 from home either way
    # moved in order on the noise-free robot (row 2 comes from (50, 0): every joint reverses), the
    # commands that know it land closer than those made for a move from home
    sim = trained["paper"][0]
    err = {}
    for name, cmds in (("home", home), ("previous", prev)):
        quiet = noise_free_copy(sim)
        m = run_campaign(quiet, LaserTracker(seed=[0, 1]), t, commands=cmds, return_home=False, progress=False)
        err[name] = np.hypot(*(m.true_poses[1:, :2] - t[1:, :2]).T) * 1e3  # [µm]
    assert err["home"][0] > 5.0 and err["previous"][0] < 0.5 * err["home"][0], err
    # an explicit start is the same as the previous row's command
    np.testing.assert_array_equal(comp.command(t[1:2], approach=prev[0])[0], prev[1])
    comp.save(tmp_path / "m.json")
    back = load_compensator(tmp_path / "m.json")
    np.testing.assert_array_equal(back.command(t, approach="previous"), prev)
    with pytest.raises(InputError, match="approach must be one of"):
        comp.command(t, approach="sideways")
    # a model without the term commands the same whatever the approach
    plain = trained["paper-no-backlash"][2]["mlp-structured"]
    np.testing.assert_array_equal(plain.command(t), plain.command(t, approach="previous"))
    assert "does not depend" in plain.approach_line("previous")


def test_compensate_cli_says_the_approach(trained, tmp_path, capsys):
    from fourrrr.cli import main
    from fourrrr.measure import read_commands_csv, write_targets_csv

    comp = trained["paper"][2]["mlp-structured"]
    comp.save(tmp_path / "m.json")
    write_targets_csv(tmp_path / "t.csv", np.array([[50.0, 0.0, 0.0], [10.0, 0.0, 0.0]]))
    outs = {}
    for a in ("home", "previous"):
        assert main(["compensate", "--model", str(tmp_path / "m.json"), "--targets", str(tmp_path / "t.csv"),
                     "-o", str(tmp_path / f"{a}.csv"), "--approach", a, "--targets-frame", "base"]) == 0  # fmt: skip
        outs[a] = read_commands_csv(tmp_path / f"{a}.csv")[1]
    text = capsys.readouterr().out
    assert "approach: every target from home" in text and "approach: each row from the previous row" in text
    assert not np.array_equal(outs["home"][1], outs["previous"][1])
    assert math.isclose(float(np.max(np.abs(outs["home"][0] - outs["previous"][0]))), 0.0)


def test_env_commands_a_direction_dependent_base_along_the_episode(trained, tmp_path):
    """An episode's targets are visited in order: a base with the backlash term commands each from the
    row before (the first from home), as a robot moving through them comes; both checkers pass."""
    import gymnasium as gym
    from gymnasium.utils.env_checker import check_env

    import fourrrr  # noqa: F401  registers the ids

    comp = trained["paper"][2]["mlp-structured"]
    comp.save(tmp_path / "b.json")
    env = gym.make("FourRRR-Backlash-v0", backend="analytic", base_compensator=str(tmp_path / "b.json"))
    env.reset(seed=3)
    inner = env.unwrapped
    # row 0 comes from the home move's command, the base's own of home (the robot is there)
    want = inner.base_compensator.command(inner._targets, approach="previous", first=inner._home_cmd)
    np.testing.assert_array_equal(inner._base_cmds, want)
    assert not np.array_equal(want, inner.base_compensator.command(inner._targets))
    check_env(gym.make("FourRRR-Backlash-v0", backend="analytic", base_compensator=str(tmp_path / "b.json")).unwrapped)


def test_a_framed_model_and_the_rl_protocol_pass_the_approach_on(trained):
    """A direction-dependent model inside a framed one (calibrated with an instrument) takes the
    approach through it; the protocol's sequences are moved in order, so they are commanded so."""
    from fourrrr.compensation.framed import FramedCompensator
    from fourrrr.measure.instrument import DEFAULT_INSTRUMENT
    from fourrrr.rl.evaluation import _commands

    comp = trained["paper"][2]["mlp-structured"]
    framed = FramedCompensator(comp, DEFAULT_INSTRUMENT, None)
    t = np.array([[50.0, 0.0, 0.0], [10.0, 0.0, 0.0]])
    np.testing.assert_array_equal(framed.command(t, "base", approach="previous"), comp.command(t, approach="previous"))
    np.testing.assert_array_equal(_commands(framed, t, DEFAULT_ROBOT), comp.command(t, approach="previous"))
    sigma = {a: comp.predict_sigma(t, approach=a) for a in ("home", "previous")}
    assert np.all(np.isfinite(sigma["previous"])) and sigma["previous"].shape == (2, 3)


def test_a_campaign_without_returning_home_records_its_first_pose_as_centred():
    """Not returned home, the first pose was approached from nowhere the campaign knows: recorded from
    itself (a direction of 0, centred, as the simulator assembles its robot); the rest from the row before."""
    sim = make_robot("paper", backend="analytic", seed=0)
    t = plan("paper48")[:5]
    m = run_campaign(sim, LaserTracker(seed=[0, 1]), t, return_home=False, progress=False)
    np.testing.assert_array_equal(m.approach_cmd[0], m.alpha_cmd[0])
    np.testing.assert_array_equal(m.approach_cmd[1:], m.alpha_cmd[:-1])
    assert not approach_direction(m.alpha_cmd[0], m.approach_cmd[0]).any()


def test_a_held_back_twin_never_becomes_the_model(monkeypatch):
    """On a robot without a dead band the +backlash twins are held back; when the MLP (here forced) or
    the fallback is chosen, the linear model under it is still the one the rule chose, not a twin."""
    pytest.importorskip("torch")
    from fourrrr.compensation.registry import FitContext, fit_methods
    from fourrrr.compensation.residual_mlp import MLPTrainConfig
    from fourrrr.compensation.residual_mlp import selection as sel

    monkeypatch.setattr(sel, "mlp_stands", lambda *a, **k: True)
    _, m = _campaign("paper-no-backlash", "paper48")
    cfg = MLPTrainConfig(variant="structured", seed=0, epochs=100, progress=False)
    comp = fit_methods(FitContext(m, {"structured": cfg}))["mlp-structured"]
    cv = comp.meta["training"]["cross_validation"]
    assert cv["chosen"] == "mlp" and cv["held_back"], cv
    assert not comp.direction_dependent and DIRECTION_KEY not in comp.meta["training"]["basis"]


def test_a_poorly_conditioned_fit_saves_a_symmetric_covariance(tmp_path):
    """Backlash robot 2 (paper48, noise seed 2) chooses 12 harmonics with the backlash column, 128
    parameters: the sandwich covariance came out 1e-7 asymmetric by rounding, and the saved model
    could not be loaded (found by ``fourrrr report --preset backlash``). It is symmetrised."""
    pytest.importorskip("torch")
    from fourrrr.compensation import load_compensator
    from fourrrr.compensation.registry import FitContext, fit_methods
    from fourrrr.compensation.residual_mlp import MLPTrainConfig

    _, m = _campaign("paper", "paper48", robot_seed=2, seed=2)
    cfg = MLPTrainConfig(variant="structured", seed=2, progress=False)
    comp = fit_methods(FitContext(m, {"structured": cfg}))["mlp-structured"]
    assert comp.covariance.shape[0] > 100, comp.meta["training"]["cross_validation"]["chosen"]
    np.testing.assert_array_equal(comp.covariance, comp.covariance.T)
    comp.save(tmp_path / "m.json")
    t = np.array([[30.0, 0.0, 0.0], [0.0, 30.0, 0.0]])
    np.testing.assert_array_equal(load_compensator(tmp_path / "m.json").command(t), comp.command(t))
