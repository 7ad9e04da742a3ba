"""Geometry: nominal dimensions, error vector handling, presets, validation, serialisation."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from fourrrr.model.geometry import (
    BETA_RAD,
    CHAIN_PARAMS,
    GEOMETRY_VERSION,
    IS_ANGLE,
    N_PARAMS,
    PARAM_NAMES,
    Geometry,
    param_index,
    random_errors,
)

small = st.floats(-0.5, 0.5, allow_nan=False, allow_infinity=False)


def test_nominal_dimensions():
    g = Geometry.nominal()
    assert (g.L1_mm, g.L2_mm, g.L3_mm, g.L4_mm) == (245.0, 242.0, 112.0, 400.0)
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
    assert param_index("dalpha_3") == 14
    assert IS_ANGLE.sum() == 8 and IS_ANGLE[[0, 2, 7, 9]].all()
    with pytest.raises(ValueError, match="dalpha_5"):
        param_index("dalpha_5")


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
    d[param_index(name)] = bad
    with pytest.raises(ValueError, match=rf"\b{name}\b"):
        Geometry.from_errors(d)


def test_wrong_error_count():
    with pytest.raises(ValueError, match="28"):
        Geometry.from_errors(np.zeros(27))


@pytest.mark.parametrize("field", ["L1_mm", "L2_mm", "L3_mm", "L4_mm"])
@pytest.mark.parametrize("value", [0.0, -5.0, np.nan])
def test_nonpositive_nominal_length_names_field(field, value):
    with pytest.raises(ValueError, match=field):
        Geometry(**{field: value})


@pytest.mark.parametrize("chain", [1, 2, 3, 4])
@pytest.mark.parametrize("kind,label", [("dL1", "L1"), ("dL2", "L2"), ("dL3", "L3")])
def test_nonpositive_chain_length_names_chain(chain, kind, label):
    d = np.zeros(28)
    d[param_index(f"{kind}_{chain}")] = -500.0
    with pytest.raises(ValueError, match=rf"chain {chain}: {label}"):
        Geometry.from_errors(d)


@pytest.mark.parametrize("chain", [1, 2, 3, 4])
def test_cannot_assemble_names_chain(chain):
    # L2 shortened to 42 mm: |C-O| = 288 mm > L1 + L2 = 287 mm, the chain cannot close.
    d = np.zeros(28)
    d[param_index(f"dL2_{chain}")] = -200.0
    with pytest.raises(ValueError, match=rf"chain {chain}: cannot assemble"):
        Geometry.from_errors(d)
    # Base joint moved 300 mm outwards: |C-O| = 588 mm > 487 mm.
    d = np.zeros(28)
    d[param_index(f"dXO_{chain}")] = 300 * np.cos(BETA_RAD[chain - 1])
    d[param_index(f"dYO_{chain}")] = 300 * np.sin(BETA_RAD[chain - 1])
    with pytest.raises(ValueError, match=rf"chain {chain}: cannot assemble"):
        Geometry.from_errors(d)


def test_random_errors_scale():
    rng = np.random.default_rng(0)
    d = np.array([random_errors(rng, 1e-3, 0.05) for _ in range(2000)])
    np.testing.assert_allclose(d[:, IS_ANGLE].std(), 1e-3, rtol=0.05)
    np.testing.assert_allclose(d[:, ~IS_ANGLE].std(), 0.05, rtol=0.05)
