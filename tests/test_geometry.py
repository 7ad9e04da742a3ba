"""Geometry: nominal dimensions, error vector handling, presets, validation, serialisation."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from fourrrr.model.description import paper_robot, parse_robot, shipped_robot
from fourrrr.model.geometry import (
    CHAIN_PARAMS,
    GEOMETRY_VERSION,
    Geometry,
    is_angle,
    param_index,
    param_names,
    random_errors,
)

PAPER = paper_robot()
N_PARAMS = PAPER.n_params  # the paper's 4RRR: 7 x 4 = 28
PARAM_NAMES = param_names(PAPER.n_chains)
IS_ANGLE = is_angle(PAPER.n_chains)
BETA_RAD = PAPER.angle  # the paper's beta_n [rad]

small = st.floats(-0.5, 0.5, allow_nan=False, allow_infinity=False)


def test_nominal_dimensions():
    g = Geometry.nominal()
    assert g.robot == PAPER and g.n_chains == 4 and g.n_params == 28
    assert g.orientation_arc_mm_per_rad == 112.0
    np.testing.assert_array_equal(PAPER.L1, 245.0)
    np.testing.assert_array_equal(PAPER.L2, 242.0)
    np.testing.assert_array_equal(PAPER.radius, 112.0)
    np.testing.assert_allclose(np.degrees(BETA_RAD), [45, 135, 225, 315], atol=1e-12)
    np.testing.assert_allclose(g.L1, 245.0)
    np.testing.assert_allclose(g.L2, 242.0)
    np.testing.assert_allclose(g.L3, 112.0)
    np.testing.assert_allclose(np.linalg.norm(g.base, axis=1), 400.0)
    np.testing.assert_allclose(np.degrees(np.arctan2(g.base[:, 1], g.base[:, 0])) % 360, [45, 135, 225, 315])
    c = g.platform_joints(np.zeros(3))[0]
    np.testing.assert_allclose(np.linalg.norm(c, axis=1), 112.0)
    assert not g.errors.any()


def test_param_names_and_units():
    assert len(PARAM_NAMES) == N_PARAMS == 28 and len(set(PARAM_NAMES)) == 28
    assert CHAIN_PARAMS == ("dalpha", "dL1", "dbeta", "dL3", "dXO", "dYO", "dL2")
    # Paper order per chain, chains stacked: chain 2's dL1 is "dL1_2", chain 1's dL2 is "dL2_1".
    assert PARAM_NAMES[:7] == ("dalpha_1", "dL1_1", "dbeta_1", "dL3_1", "dXO_1", "dYO_1", "dL2_1")
    assert PARAM_NAMES[7 + 1] == "dL1_2"
    assert param_index("dalpha_3", 4) == 14
    assert IS_ANGLE.sum() == 8 and IS_ANGLE[[0, 2, 7, 9]].all()
    with pytest.raises(ValueError, match="dalpha_5"):
        param_index("dalpha_5", 4)
    g = Geometry.nominal()
    assert g.param_names == PARAM_NAMES and g.param_units == ("rad", "mm", "rad", "mm", "mm", "mm", "mm") * 4
    np.testing.assert_array_equal(g.is_angle, IS_ANGLE)
    np.testing.assert_array_equal(g.dalpha_index, [0, 7, 14, 21])


@pytest.mark.parametrize("n", [3, 4, 5, 16])
def test_param_names_for_n_chains(n):
    names = param_names(n)
    assert len(names) == len(set(names)) == 7 * n
    assert names[7 * (n - 1)] == f"dalpha_{n}" and names[-1] == f"dL2_{n}"
    assert is_angle(n).sum() == 2 * n
    assert param_index(f"dL2_{n}", n) == 7 * n - 1
    with pytest.raises(ValueError, match=f"dalpha_{n + 1}"):
        param_index(f"dalpha_{n + 1}", n)


@pytest.mark.parametrize("name", ["3rrr-120", "4rrr-asym"])
def test_geometry_of_shipped_robot(name):
    robot = shipped_robot(name)
    n = robot.n_chains
    g = Geometry.nominal(robot)
    assert g.robot is robot and g.n_chains == n and g.n_params == 7 * n and len(g.param_names) == 7 * n
    np.testing.assert_array_equal(g.L1, robot.L1)
    np.testing.assert_array_equal(g.L2, robot.L2)
    np.testing.assert_array_equal(g.L3, robot.radius)
    np.testing.assert_array_equal(g.beta, robot.angle)
    np.testing.assert_array_equal(g.base, robot.base)
    np.testing.assert_array_equal(g.mode, robot.mode)
    np.testing.assert_array_equal(g.stiffness, robot.stiffness)
    assert g.orientation_arc_mm_per_rad == pytest.approx(np.mean(robot.radius), rel=1e-15)
    d = random_errors(np.random.default_rng(1), 1e-3, 0.05, n)
    g2 = Geometry.from_errors(d, robot=robot)
    assert Geometry.from_dict(g2.to_dict()) == g2 and g2.nominal_of() == g
    assert g2 != g and hash(g2) != hash(g)
    with pytest.raises(ValueError, match=f"{7 * n} values"):
        Geometry.from_errors(np.zeros(28 if n != 4 else 21), robot=robot)


@settings(max_examples=40, deadline=None)
@given(arrays(np.float64, N_PARAMS, elements=small))
def test_from_errors_round_trip(d):
    g = Geometry.from_errors(d)
    np.testing.assert_array_equal(g.errors, d)
    assert g.describe() == dict(zip(PARAM_NAMES, map(float, d), strict=False))
    # the per-chain views pick the right entries
    blk = d.reshape(4, 7)
    np.testing.assert_array_equal(g.dalpha, blk[:, 0])
    np.testing.assert_allclose(g.L1, 245.0 + blk[:, 1], rtol=0, atol=1e-12)
    np.testing.assert_allclose(g.beta, BETA_RAD + blk[:, 2], rtol=0, atol=1e-15)
    np.testing.assert_allclose(g.L3, 112.0 + blk[:, 3], rtol=0, atol=1e-12)
    np.testing.assert_allclose(g.L2, 242.0 + blk[:, 6], rtol=0, atol=1e-12)
    np.testing.assert_allclose(g.base - Geometry.nominal().base, blk[:, 4:6], rtol=0, atol=1e-12)
    assert g.with_errors(np.zeros(28)) == Geometry.nominal() == g.nominal_of()


def test_errors_are_immutable_copies():
    d = np.zeros(28)
    g = Geometry.from_errors(d)
    d[0] = 1.0
    assert g.errors[0] == 0.0
    with pytest.raises(ValueError):
        g.errors[0] = 1.0


@settings(max_examples=30, deadline=None)
@given(arrays(np.float64, N_PARAMS, elements=small))
def test_to_dict_from_dict_round_trip(d):
    g = Geometry.from_errors(d)
    data = g.to_dict()
    assert data["version"] == GEOMETRY_VERSION
    g2 = Geometry.from_dict(data)
    assert g2 == g and hash(g2) == hash(g)
    np.testing.assert_array_equal(g2.errors, g.errors)


def test_from_dict_refuses_version_mismatch():
    data = Geometry.nominal().to_dict()
    data["version"] = GEOMETRY_VERSION + 1
    with pytest.raises(ValueError, match="version"):
        Geometry.from_dict(data)
    del data["version"]
    with pytest.raises(ValueError, match="version"):
        Geometry.from_dict(data)


@pytest.mark.parametrize("name", ["dalpha_1", "dL1_2", "dL2_1", "dYO_4", "dL2_4"])
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_nonfinite_error_names_the_parameter(name, bad):
    d = np.zeros(28)
    d[param_index(name, 4)] = bad
    with pytest.raises(ValueError, match=rf"\b{name}\b"):
        Geometry.from_errors(d)


def test_wrong_error_count():
    with pytest.raises(ValueError, match="28"):
        Geometry.from_errors(np.zeros(27))


@pytest.mark.parametrize("field", ["L1_mm", "L2_mm", "platform_radius_mm"])
@pytest.mark.parametrize("value", [0.0, -5.0, np.nan])
def test_nonpositive_nominal_length_names_field(field, value):
    """The nominal lengths now come from the robot description, which refuses them by key."""
    data = PAPER.to_dict()
    data["chains"][1][field] = value
    with pytest.raises(ValueError, match=rf"chains\[2\]\.{field}"):
        parse_robot(data, "robot")


@pytest.mark.parametrize("field", ["L1_mm", "L2_mm", "L3_mm", "L4_mm"])
@pytest.mark.parametrize("value", [0.0, -5.0, np.nan])
def test_version_1_nonpositive_length_names_field(field, value):
    """A version-1 geometry (the paper's 4RRR by its four lengths) with a non-positive length is refused by name."""
    data = {"version": 1, "L1_mm": 245.0, "L2_mm": 242.0, "L3_mm": 112.0, "L4_mm": 400.0, "errors": [0.0] * 28}
    data[field] = value
    with pytest.raises(ValueError, match=field):
        Geometry.from_dict(data)


@pytest.mark.parametrize("chain", [1, 2, 3, 4])
@pytest.mark.parametrize("kind,label", [("dL1", "L1"), ("dL2", "L2"), ("dL3", "L3")])
def test_nonpositive_chain_length_names_chain(chain, kind, label):
    d = np.zeros(28)
    d[param_index(f"{kind}_{chain}", 4)] = -500.0
    with pytest.raises(ValueError, match=rf"chain {chain}: {label}"):
        Geometry.from_errors(d)


@pytest.mark.parametrize("chain", [1, 2, 3, 4])
def test_cannot_assemble_names_chain(chain):
    # L2 shortened to 42 mm: |C-O| = 288 mm > L1 + L2 = 287 mm, the chain cannot close.
    d = np.zeros(28)
    d[param_index(f"dL2_{chain}", 4)] = -200.0
    with pytest.raises(ValueError, match=rf"chain {chain}: cannot assemble"):
        Geometry.from_errors(d)
    # Base joint moved 300 mm outwards: |C-O| = 588 mm > 487 mm.
    d = np.zeros(28)
    d[param_index(f"dXO_{chain}", 4)] = 300 * np.cos(BETA_RAD[chain - 1])
    d[param_index(f"dYO_{chain}", 4)] = 300 * np.sin(BETA_RAD[chain - 1])
    with pytest.raises(ValueError, match=rf"chain {chain}: cannot assemble"):
        Geometry.from_errors(d)


def test_random_errors_scale():
    rng = np.random.default_rng(0)
    d = np.array([random_errors(rng, 1e-3, 0.05, 4) for _ in range(2000)])
    np.testing.assert_allclose(d[:, IS_ANGLE].std(), 1e-3, rtol=0.05)
    np.testing.assert_allclose(d[:, ~IS_ANGLE].std(), 0.05, rtol=0.05)
