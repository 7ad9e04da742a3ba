"""Learned residual compensator: formulation, no-harm on planted errors, files, determinism."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

torch = pytest.importorskip("torch")

import fourrrr.compensation as compensation  # noqa: E402
from fourrrr.compensation import calibrate  # noqa: E402
from fourrrr.compensation import residual_mlp as learned  # noqa: E402
from fourrrr.compensation.registry import BEFORE, LEARNED_METHODS, REFERENCE, FitContext, fit_methods  # noqa: E402
from fourrrr.io import model_file  # noqa: E402
from fourrrr.measure import TEST_POINTS, LaserTracker, plan, run_campaign, test_points  # noqa: E402
from fourrrr.model.description import paper_robot, shipped_robot  # noqa: E402
from fourrrr.model.geometry import Geometry, random_errors  # noqa: E402
from fourrrr.model.nongeometric import NonGeometric  # noqa: E402
from fourrrr.robots.analytic import AnalyticRobot  # noqa: E402
from fourrrr.studies.story import evaluate  # noqa: E402

# its module fixtures are built once: the whole file runs on one pytest-xdist worker
pytestmark = pytest.mark.xdist_group("test_learned")

FAST = dict(epochs=400, ensemble=3, hidden=8, harmonics=10)
NOISE_FLOOR_MM = 3 * np.sqrt(2) * 1.06e-3  # 3 σ of a tracker position error |δ(x, y)| (σ 1.06 µm per axis) [mm]


def _robot(transmission: bool, seed: int = 3) -> AnalyticRobot:
    rng = np.random.default_rng(seed)
    geom = Geometry.from_errors(random_errors(rng, np.radians(0.05), 0.05, 4))
    if transmission:  # planted reducer errors: period 12° (not the preset's 15°), two harmonics per chain
        ng = NonGeometric(
            encoder_on=False,
            noise_on=False,
            clearance_on=False,
            transmission_amp_rad=np.array([[8e-4, 5e-5]] * 4),
            transmission_phase_rad=rng.uniform(0, 2 * np.pi, (4, 2)),
            transmission_period_rad=np.radians(12.0),
        )
    else:
        ng = NonGeometric.off()
    return AnalyticRobot(geom, ng, seed=0)


def _fit(robot, variant="structured", seed=0):
    m = run_campaign(robot, LaserTracker(seed=[0, 1]), plan("paper48"), progress=False)
    geo = calibrate(m.targets, m.alpha_cmd, m.measured_poses, "geometric")
    ident = geo.identification
    res = learned.train(
        ident.geometry, m.alpha_cmd, m.measured_poses, learned.MLPTrainConfig(variant=variant, seed=seed, **FAST)
    )
    return m, geo, res.compensator


@pytest.fixture(scope="module")
def planted():
    robot = _robot(transmission=True)
    m, geo, comp = _fit(robot)
    return robot, m, geo, comp


def test_structured_learns_planted_transmission_and_never_harms(planted):
    robot, _, geo, comp = planted
    e_geo = evaluate(robot, geo)["true"]
    e_mlp = evaluate(robot, comp)["true"]
    pos_geo, pos_mlp = np.hypot(e_geo[:, 0], e_geo[:, 1]), np.hypot(e_mlp[:, 0], e_mlp[:, 1])
    assert np.all(pos_mlp <= pos_geo + NOISE_FLOOR_MM), (pos_mlp, pos_geo)
    assert np.sqrt(np.mean(pos_mlp**2)) < 0.25 * np.sqrt(np.mean(pos_geo**2))


def test_no_harm_without_nongeometric_errors():
    robot = _robot(transmission=False)
    _, geo, comp = _fit(robot)
    e_geo = evaluate(robot, geo)["true"]
    e_mlp = evaluate(robot, comp)["true"]
    pos_geo, pos_mlp = np.hypot(e_geo[:, 0], e_geo[:, 1]), np.hypot(e_mlp[:, 0], e_mlp[:, 1])
    assert np.all(pos_mlp <= pos_geo + NOISE_FLOOR_MM), (pos_mlp, pos_geo)


def test_predistortion_reaches_fixed_point(planted):
    comp = planted[3]
    x = comp.predistort(TEST_POINTS.copy())
    np.testing.assert_allclose(x + comp.predict_error(x), TEST_POINTS, atol=1e-6)
    std = comp.predict_std(TEST_POINTS)
    assert std.shape == (8, 3) and np.all(np.isfinite(std)) and np.all(std >= 0)


def test_save_load_round_trip_via_compensation_load(planted, tmp_path):
    comp = planted[3]
    weights = comp.save(tmp_path / "m.json")
    assert weights.parent == tmp_path and weights.name.startswith("m-") and weights.suffix == ".pt"
    loaded = compensation.load_compensator(tmp_path / "m.json")
    assert isinstance(loaded, learned.LearnedCompensator)
    np.testing.assert_array_equal(loaded.command(TEST_POINTS), comp.command(TEST_POINTS))
    doc = json.loads((tmp_path / "m.json").read_text())
    p = doc["payload"]
    for key in ("geometry", "features", "normalisation", "training_data_sha256", "versions", "weights_sha256"):
        assert key in p
    assert set(p["versions"]) >= {"torch", "numpy", "fourrrr"}


def test_corrupt_or_missing_weights_refused(planted, tmp_path):
    comp = planted[3]
    w = comp.save(tmp_path / "m.json")
    data = bytearray(w.read_bytes())
    data[len(data) // 2] ^= 0xFF
    w.write_bytes(bytes(data))
    with pytest.raises(compensation.ModelFileError, match="SHA-256"):
        compensation.load_compensator(tmp_path / "m.json")
    w.unlink()
    with pytest.raises(compensation.ModelFileError, match="no such weights file"):
        compensation.load_compensator(tmp_path / "m.json")


def test_the_screen_finds_a_planted_reducer_period(planted):
    """The planted reducers' period is 12° of joint angle (360°/30), not the preset's 15° (360°/24):
    the period screen ranks it first, the cross-validation keeps it over every half-range basis,
    and the model file carries the periodic basis that recovers the planted error to below the
    tracker's noise at P1..P8."""
    robot, m, geo, comp = planted
    from fourrrr.compensation.residual_mlp import selection as sel
    from fourrrr.compensation.residual_mlp.folds import target_groups

    groups = target_groups(m.targets)
    noise = learned.noise_sigma()
    top = sel.screen_periods(geo.geometry, m.alpha_cmd, m.measured_poses, noise, groups, 1.0)
    assert top[0].period_count == 30
    cv = comp.meta["training"]["cross_validation"]
    assert cv["period_count"] == 30, cv["chosen"]
    assert isinstance(comp.features, learned.PeriodicFeatures)
    assert comp.features.period_rad == pytest.approx(np.radians(12.0), rel=1e-12)
    e = evaluate(robot, comp)["true"]
    assert np.sqrt(np.mean(e[:, 0] ** 2 + e[:, 1] ** 2)) < NOISE_FLOOR_MM


def test_a_periodic_model_file_with_a_bad_period_is_refused(planted, tmp_path):
    comp = planted[3]
    comp.save(tmp_path / "m.json")
    doc = json.loads((tmp_path / "m.json").read_text())
    assert doc["payload"]["features"]["kind"] == "fourier-periodic"
    for bad, why in ((0.0, "period_rad"), (None, "period_rad")):
        d = json.loads(json.dumps(doc))
        if bad is None:
            del d["payload"]["features"]["period_rad"]
        else:
            d["payload"]["features"]["period_rad"] = bad
        d["sha256"] = model_file._digest(d)  # a well-formed file: the loader's checks, not the checksum, refuse it
        (tmp_path / "bad.json").write_text(json.dumps(d))  # beside m.json: it names the same weights file
        with pytest.raises(compensation.ModelFileError, match=why):
            compensation.load_compensator(tmp_path / "bad.json")


def test_same_seed_same_bytes(planted):
    _, m, geo, comp = planted
    again = learned.train(
        geo.geometry, m.alpha_cmd, m.measured_poses, learned.MLPTrainConfig(variant="structured", seed=0, **FAST)
    ).compensator
    assert again.weights_bytes() == comp.weights_bytes()


def test_training_steps_are_torch_adams_to_the_byte_without_importing_dynamo(planted, monkeypatch):
    """residual_mlp.adam.ForeachAdam replays torch.optim.Adam(foreach=True) without torch.optim (whose
    first call imports torch._dynamo, 1.7 s per process that trains): the same weights, byte for byte,
    on the structured and the pose variant."""
    import subprocess
    import sys

    import torch

    from fourrrr.compensation.residual_mlp import adam

    _, m, geo, _ = planted

    class TorchAdam:
        def __init__(self, params, lr):
            self.opt = torch.optim.Adam(params, lr=lr, foreach=True)

        def zero_grad(self):
            self.opt.zero_grad()

        def step(self):
            self.opt.step()

    for variant in ("structured", "pose"):
        cfg = learned.MLPTrainConfig(variant=variant, seed=3, **{**FAST, "epochs": 150})
        ours = learned.train(geo.geometry, m.alpha_cmd, m.measured_poses, cfg).compensator.weights_bytes()
        with monkeypatch.context() as mp:
            mp.setattr(adam, "ForeachAdam", TorchAdam)
            theirs = learned.train(geo.geometry, m.alpha_cmd, m.measured_poses, cfg).compensator.weights_bytes()
        assert ours == theirs, variant
    # and a process that trains never imports the compiler stack
    code = (
        "import sys, numpy as np; from fourrrr.compensation.residual_mlp.network import MLPTrainConfig, fit_ensemble;"
        "fit_ensemble('pose', np.zeros((8, 3)), None, np.zeros((8, 3)), MLPTrainConfig(epochs=3, ensemble=1));"
        "print('torch._dynamo' in sys.modules)"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.stdout.strip() == "False", r.stderr[-2000:]


def test_pose_variant_trains_and_predicts(planted):
    _, m, geo, _ = planted
    comp = learned.train(
        geo.geometry, m.alpha_cmd, m.measured_poses, learned.MLPTrainConfig(variant="pose", **{**FAST, "epochs": 100})
    ).compensator
    assert comp.command(TEST_POINTS).shape == (8, 4)


def test_away_from_the_data_falls_back_to_geometric_idw(planted, tmp_path):
    """Farther than the margin plus the ramp from the training targets' convex hull, the command is
    the fallback's (the geometric calibration + IDW of the same poses); inside it, the learned
    model's; across the ramp it moves continuously. Margin and ramp are the plan's largest
    nearest-neighbour spacing (20 mm on the paper's grid)."""
    robot, m, geo, comp = planted
    dom = comp.domain
    assert isinstance(dom, learned.Support) and dom.fallback.kind == "geometric+idw"
    assert dom.ramp_mm == pytest.approx(20.0, abs=1e-9) and dom.radius_mm == dom.ramp_mm
    np.testing.assert_array_equal(dom.distance(plan("paper48") * [0.999, 0.999, 1.0]), 0.0)
    corners = np.array([[100.0, 100.0, 0.0], [-100.0, 105.0, 0.0], [0.0, -105.0, 0.0]])
    assert np.all(dom.distance(corners) >= dom.radius_mm + dom.ramp_mm)
    np.testing.assert_array_equal(comp.command(corners), dom.fallback.command(corners))
    inside = TEST_POINTS
    np.testing.assert_array_equal(dom.weight(inside), 1.0)
    np.testing.assert_array_equal(comp.command(inside), comp.base.command(comp.predistort(inside)))
    # along a ray out of the plan the weight falls monotonically from 1 to 0, the command without a jump
    xs = np.linspace(60.0, 60.0 + dom.radius_mm + dom.ramp_mm + 1.0, 800)
    ray = np.column_stack([xs, np.zeros_like(xs), np.zeros_like(xs)])
    w = dom.weight(ray)
    assert w[0] == 1.0 and w[-1] == 0.0 and np.all(np.diff(w) <= 0)
    steps = np.abs(np.diff(comp.command(ray), axis=0)).max()
    assert steps < 1e-3  # rad per 0.1 mm step: no jump at either end of the ramp
    # the fallback survives a save/load
    comp.save(tmp_path / "m.json")
    back = compensation.load_compensator(tmp_path / "m.json")
    np.testing.assert_array_equal(back.command(corners), comp.command(corners))
    np.testing.assert_array_equal(back.predict_sigma(inside), comp.predict_sigma(inside))


def test_weights_do_not_depend_on_blas_threads(planted):
    """A multi-threaded BLAS sums blocks in a thread-count-dependent order; training pins one thread."""
    from threadpoolctl import threadpool_limits

    _, m, geo, _ = planted
    out = []
    for threads in (1, 2):
        with threadpool_limits(limits=threads):
            ident = calibrate(m.targets, m.alpha_cmd, m.measured_poses, "geometric").identification
            res = learned.train(
                ident.geometry,
                m.alpha_cmd,
                m.measured_poses,
                learned.MLPTrainConfig(variant="structured", seed=0, **FAST),
            )
        out.append(res.compensator.weights_bytes())
    assert out[0] == out[1]


# --- other robots (issue 14) -----------------------------------------------------------------------


@pytest.fixture(scope="module", params=["3rrr-120", "4rrr-asym"])
def other_robot(request):
    """A shipped robot of the paper's kind (its errors drawn with the paper's tolerances, its
    transmission errors of the paper's size), its 48-pose campaign, and every model-based method plus
    the structured MLP fitted on it."""
    from fourrrr.robots.presets import make_robot

    robot = shipped_robot(request.param)
    sim = make_robot("paper", backend="analytic", seed=0, robot=robot)
    m = run_campaign(sim, LaserTracker(seed=[0, 1]), plan("paper48", robot=robot), progress=False)
    cfg = learned.MLPTrainConfig(variant="structured", seed=0, **FAST)
    return robot, sim, fit_methods(FitContext(m, {"structured": cfg}, robot=robot))


def test_structured_mlp_beats_the_paper_on_another_robot(other_robot):
    """On the held-out points of the robot's own workspace (P1..P8 at ± half its calibration half
    width) the structured MLP (one network per chain) leaves at most half the paper's method's (linear
    identification + IDW) largest position error, and a quarter of the uncalibrated robot's."""
    robot, sim, comps = other_robot
    worst = {}
    for k in (BEFORE, REFERENCE, LEARNED_METHODS["structured"]):
        e = evaluate(sim, comps[k], test_points(robot))["true"]
        worst[k] = np.hypot(e[:, 0], e[:, 1]).max()
    mlp = worst[LEARNED_METHODS["structured"]]
    assert mlp < 0.5 * worst[REFERENCE] and mlp < 0.25 * worst[BEFORE], worst


def test_another_robot_s_mlp_saves_loads_and_refuses_other_robots(other_robot, tmp_path):
    robot, _, comps = other_robot
    comp = comps[LEARNED_METHODS["structured"]]
    assert comp.params["w1"].shape[1] == robot.n_chains and comp.params["prior"].shape[0] == robot.n_chains
    comp.save(tmp_path / "m.json")
    back = compensation.load_compensator(tmp_path / "m.json", robot=robot)
    pts = test_points(robot)
    assert back.command(pts).shape == (8, robot.n_chains)
    np.testing.assert_array_equal(back.command(pts), comp.command(pts))
    assert compensation.recorded_robot(tmp_path / "m.json") == robot
    with pytest.raises(compensation.ModelFileError, match=f"calibrated for robot '{robot.name}'.*not 'paper-4rrr'"):
        compensation.load_compensator(tmp_path / "m.json", robot=paper_robot())


FORMAT2_MODEL = Path(__file__).parent / "data" / "format2" / "residual_mlp.json"


def test_a_model_file_of_before_robot_files_reads_as_the_paper_robot():
    """A residual model from before robot files (format 2, geometry version 1, a box domain; the
    shipped model until the cross-validated one, kept in tests/data): read as the paper's, and it
    still commands (its box domain and geometric fallback)."""
    path = FORMAT2_MODEL
    assert compensation.read_model_envelope(path).robot is None
    assert isinstance(compensation.load_compensator(path).domain, learned.Domain)
    comp = compensation.load_compensator(path, robot=shipped_robot("paper-4rrr"))
    assert comp.geometry.robot == paper_robot() and comp.command(TEST_POINTS).shape == (8, 4)
    with pytest.raises(compensation.ModelFileError, match="not '3rrr-120'"):
        compensation.load_compensator(path, robot=shipped_robot("3rrr-120"))


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 10_000), st.integers(2, 60))
def test_support_ramp_is_the_largest_nearest_neighbour_spacing(seed, n):
    """The support's ramp is the plan's largest nearest-target spacing in (x, y, r phi) (at least
    its minimum), as the m x m distances give it; found with a tree, so 100,000 targets fit."""
    from fourrrr.compensation.residual_mlp.domain import SUPPORT_MIN_MM

    rng = np.random.default_rng(seed)
    pts = np.column_stack([rng.uniform(-60, 60, (n, 2)), np.radians(rng.uniform(-2, 2, n))])
    fb = compensation.GeometricCompensator(Geometry.nominal(paper_robot()))
    q = pts * np.array([1.0, 1.0, fb.geometry.orientation_arc_mm_per_rad])
    d = np.sqrt(np.sum((q[:, None] - q[None]) ** 2, axis=-1)) + np.diag(np.full(n, np.inf))
    dom = learned.Support.from_targets(pts, fb, (1e-3, 1e-3, 1e-5))
    assert dom.ramp_mm == pytest.approx(max(SUPPORT_MIN_MM, d.min(axis=1).max()), rel=1e-12)
