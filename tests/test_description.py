"""Robot description files (SPEC §11): the shipped robots, the paper's numbers, identity and
serialisation, and every malformed file refused with one line naming the key or chain."""

from __future__ import annotations

import copy
import math
import pickle
from importlib import resources
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fourrrr.errors import InputError
from fourrrr.model.description import (
    MAX_CHAINS,
    MAX_ROBOT_FILE_BYTES,
    ROBOT_FILES,
    ROBOT_FILES_FOLDER,
    ROBOT_FILES_PACKAGE,
    RobotDescription,
    load_robot,
    paper_robot,
    parse_robot,
    parse_robot_toml,
    read_robot_file,
    robot_from_dict,
    robot_text,
    shipped_robot,
)
from fourrrr.model.geometry import Geometry, random_errors

# The shipped files: robots/ at the top of a checkout (a link to the package's folder), else the package's own.
TOP_LEVEL_ROBOTS = Path(__file__).resolve().parents[1] / "robots"
if not TOP_LEVEL_ROBOTS.is_dir():
    TOP_LEVEL_ROBOTS = Path(str(resources.files(ROBOT_FILES_PACKAGE) / ROBOT_FILES_FOLDER))
CHAIN_KEYS = ("base_xy_mm", "platform_radius_mm", "platform_angle_deg", "L1_mm", "L2_mm", "mode")
LENGTH_KEYS = ("platform_radius_mm", "L1_mm", "L2_mm")
WORKSPACE_KEYS = ("half_width_mm", "calibration_half_width_mm", "phi_half_range_deg")


def paper_dict() -> dict:
    return copy.deepcopy(paper_robot().to_dict())


def refusal(data: object) -> str:
    """The one-line message with which ``parse_robot`` refuses ``data``."""
    with pytest.raises(InputError) as exc:
        parse_robot(data, "robot file x.toml")
    return one_line(exc.value)


def one_line(exc: BaseException) -> str:
    msg = str(exc)
    assert "\n" not in msg and "\r" not in msg, msg
    assert msg.strip() == msg and msg, msg
    return msg


def toml_refusal(text: str) -> str:
    with pytest.raises(InputError) as exc:
        parse_robot_toml(text, "robot file x.toml")
    return one_line(exc.value)


# --- the shipped robots and the paper's numbers ----------------------------------------------
@pytest.mark.parametrize("name", sorted(ROBOT_FILES))
def test_shipped_files_load(name):
    robot = shipped_robot(name)
    assert robot.name == name and robot.n_chains >= 3 and robot.n_params == 7 * robot.n_chains
    assert load_robot(name) is robot
    path = TOP_LEVEL_ROBOTS / ROBOT_FILES[name]
    assert read_robot_file(path) == robot and load_robot(path) == robot and load_robot(str(path)) == robot
    assert robot_text(robot) == path.read_text("utf-8")
    assert parse_robot_toml(robot_text(robot)) == robot
    assert robot.home_alpha().shape == (robot.n_chains,) and np.all(np.isfinite(robot.home_alpha()))


def test_shipped_examples():
    r3, ra = shipped_robot("3rrr-120"), shipped_robot("4rrr-asym")
    assert r3.n_chains == 3
    np.testing.assert_allclose(np.degrees(np.arctan2(r3.base[:, 1], r3.base[:, 0])) % 360, [90, 210, 330], atol=1e-6)
    assert ra.n_chains == 4 and list(ra.mode) == [1, 1, -1, 1] and list(ra.stiffness) == [1.0, 1.3, 0.8, 1.0]
    assert len(set(ra.L1)) > 1 and len(set(ra.radius)) > 1


def test_paper_robot_is_spec_section_1():
    """O_n = 400 e(beta_n) bit for bit, r_n = 112, b_n = beta_n, L1 = 245, L2 = 242, mode +1."""
    robot = paper_robot()
    assert load_robot(None) is robot and robot.name == "paper-4rrr" and robot.n_chains == 4
    beta = np.pi / 4 * (2 * np.arange(1, 5) - 1)  # 45°, 135°, 225°, 315°
    np.testing.assert_array_equal(robot.angle, beta)
    np.testing.assert_array_equal(robot.base, 400.0 * np.stack([np.cos(beta), np.sin(beta)], axis=1))
    np.testing.assert_array_equal(robot.radius, 112.0)
    np.testing.assert_array_equal(robot.L1, 245.0)
    np.testing.assert_array_equal(robot.L2, 242.0)
    np.testing.assert_array_equal(robot.mode, 1.0)
    np.testing.assert_array_equal(robot.stiffness, 1.0)
    assert robot.orientation_arc_mm_per_rad == 112.0
    ws = robot.workspace
    assert (ws.half_width_mm, ws.calibration_half_width_mm, ws.phi_half_range_deg) == (80.0, 60.0, 10.0)
    np.testing.assert_allclose(np.degrees(robot.home_alpha()), [-81.73, 8.27, 98.27, 188.27], atol=0.005)
    with pytest.raises(ValueError):
        robot.base[0, 0] = 0.0  # read-only


def test_defaults():
    data = paper_dict()
    del data["workspace"], data["name"]
    for chain in data["chains"]:
        del chain["stiffness"]
    robot = parse_robot(data)
    assert robot == paper_robot()  # the paper's workspace and stiffness 1 are the defaults
    data["workspace"] = {"half_width_mm": 70.0}
    ws = parse_robot(data).workspace
    assert (ws.half_width_mm, ws.calibration_half_width_mm, ws.phi_half_range_deg) == (70.0, 60.0, 10.0)


# --- identity and serialisation ----------------------------------------------------------------
def test_sha256_ignores_name_formatting_and_comments():
    robot = paper_robot()
    text = robot_text(robot)
    variants = [
        robot.to_toml(),
        text.replace('name = "paper-4rrr"', 'name = "our lab robot"'),
        "# a comment\n" + text.replace(" = ", "=").replace("245.0", "245").replace("112.0", "1.12e2"),
        "\n".join(line.split("#")[0].rstrip() for line in text.splitlines()) + "\n\n",
    ]
    for v in variants:
        assert parse_robot_toml(v).sha256 == robot.sha256
    assert len(robot.sha256) == 64 and int(robot.sha256, 16) >= 0


def _number_paths(data: dict) -> list[tuple]:
    paths: list[tuple] = []
    for i, chain in enumerate(data["chains"]):
        paths += [("chains", i, "base_xy_mm", 0), ("chains", i, "base_xy_mm", 1)]
        paths += [("chains", i, k) for k in chain if k not in ("base_xy_mm", "mode")]
    return paths + [("workspace", k) for k in WORKSPACE_KEYS]


def _set(data: dict, path: tuple, fn) -> None:
    target = data
    for key in path[:-1]:
        target = target[key]
    target[path[-1]] = fn(target[path[-1]])


@pytest.mark.parametrize("name", sorted(ROBOT_FILES))
def test_sha256_changes_with_any_number(name):
    robot = shipped_robot(name)
    seen = {robot.sha256}
    for path in _number_paths(robot.to_dict()):
        data = robot.to_dict()
        _set(data, path, lambda v: float(np.nextafter(v, np.inf)))  # one ulp
        changed = parse_robot(data)
        assert changed != robot and changed.sha256 not in seen, path
        seen.add(changed.sha256)
    data = robot.to_dict()
    data["chains"] = data["chains"][1:] + data["chains"][:1]  # the chains' order is part of the robot
    assert parse_robot(data).sha256 != robot.sha256


small = st.floats(-1.0, 1.0, allow_nan=False)


@settings(max_examples=40, deadline=None)
@given(
    st.sampled_from(sorted(ROBOT_FILES)),
    st.lists(small, min_size=7 * 4, max_size=7 * 4),
    st.text(max_size=40).filter(str.strip),
)
def test_to_toml_round_trips_exactly(name, shifts, label):
    """Any description (here the shipped ones moved by up to 1 mm / 1°, odd names) is read back
    from its own TOML with every number bit for bit."""
    data = shipped_robot(name).to_dict()
    data["name"] = label
    it = iter(shifts)
    for chain in data["chains"]:
        chain["base_xy_mm"] = [v + next(it) for v in chain["base_xy_mm"]]
        for key in ("platform_radius_mm", "platform_angle_deg", "L1_mm", "L2_mm"):
            chain[key] += next(it)
        chain["stiffness"] *= 1 + 0.1 * next(it)
    robot = parse_robot(data)
    back = parse_robot_toml(robot.to_toml())
    assert back.to_dict() == robot.to_dict() and back == robot and back.name == label
    assert robot_from_dict(robot.to_dict()).to_dict() == robot.to_dict()
    for key in ("base", "radius", "angle", "L1", "L2", "mode", "stiffness"):
        np.testing.assert_array_equal(getattr(back, key), getattr(robot, key))


@pytest.mark.parametrize("name", sorted(ROBOT_FILES))
def test_pickle_round_trips(name):
    robot = shipped_robot(name)
    d = random_errors(np.random.default_rng(2), 1e-3, 0.05, robot.n_chains)
    g = Geometry.from_errors(d, robot=robot)
    for obj in (robot, g):
        back = pickle.loads(pickle.dumps(obj))
        assert back == obj and hash(back) == hash(obj) and type(back) is type(obj)
    g2 = pickle.loads(pickle.dumps(g))
    np.testing.assert_array_equal(g2.errors, g.errors)
    assert g2.robot.name == robot.name and g2.robot.to_dict() == robot.to_dict()


def test_geometry_version_1_reads_as_the_paper_robot():
    d = random_errors(np.random.default_rng(4), 1e-3, 0.05, 4)
    v1 = {"version": 1, "L1_mm": 245.0, "L2_mm": 242.0, "L3_mm": 112.0, "L4_mm": 400.0, "errors": list(d)}
    g = Geometry.from_dict(v1)
    assert g.robot == paper_robot() and g == Geometry.from_errors(d)
    np.testing.assert_array_equal(g.base, Geometry.from_errors(d).base)
    v2 = g.to_dict()
    assert v2["version"] == 2 and v2["robot"] == paper_robot().to_dict()
    other = Geometry.from_dict(dict(v1, L1_mm=250.0))  # another 4RRR of the paper's layout
    assert other.robot != paper_robot() and float(other.L1[0]) == 250.0 + d[1]


def test_robot_text_of_an_unshipped_robot_is_its_toml():
    data = paper_dict()
    data["chains"][0]["L1_mm"] = 246.0
    robot = parse_robot(data)
    assert robot_text(robot) == robot.to_toml() and parse_robot_toml(robot_text(robot)) == robot


def test_robot_description_refuses_chain_count_directly():
    chains = paper_robot().chains
    with pytest.raises(InputError, match="3 to"):
        RobotDescription("two", chains[:2])


# --- refusals: one line naming the key or the chain -------------------------------------------
def test_missing_top_level_chains():
    data = paper_dict()
    del data["chains"]
    assert "missing key 'chains'" in refusal(data)
    assert "x.toml" in refusal(data)


@pytest.mark.parametrize("chain", [1, 3])
@pytest.mark.parametrize("key", CHAIN_KEYS)
def test_missing_chain_key(key, chain):
    data = paper_dict()
    del data["chains"][chain - 1][key]
    msg = refusal(data)
    assert f"chains[{chain}]" in msg and f"missing key '{key}'" in msg


@pytest.mark.parametrize(
    "where,label",
    [((), "colour"), (("chains", 1), "lenght_mm"), (("workspace",), "half_width"), (("chains", 0), "Mode")],
)
def test_unknown_key(where, label):
    data = paper_dict()
    target = data
    for k in where:
        target = target[k]
    target[label] = 1.0
    msg = refusal(data)
    assert f"unknown key '{label}'" in msg
    if where[:1] == ("chains",):
        assert f"chains[{where[1] + 1}]" in msg
    if where == ("workspace",):
        assert "workspace" in msg


@pytest.mark.parametrize("value", [0.0, -1.0, -245.0, 1e5])
@pytest.mark.parametrize("key", LENGTH_KEYS)
def test_nonpositive_chain_length(key, value):
    data = paper_dict()
    data["chains"][2][key] = value
    assert f"chains[3].{key}" in refusal(data)


@pytest.mark.parametrize("value", [0.0, -10.0])
@pytest.mark.parametrize("key", ["half_width_mm", "calibration_half_width_mm"])
def test_nonpositive_workspace_width(key, value):
    data = paper_dict()
    data["workspace"][key] = value
    assert f"workspace.{key}" in refusal(data)


@pytest.mark.parametrize("value", [-1.0, 90.5, 400.0])
def test_phi_range_out_of_bounds(value):
    data = paper_dict()
    data["workspace"]["phi_half_range_deg"] = value
    assert "workspace.phi_half_range_deg" in refusal(data)


@pytest.mark.parametrize("mode", [0, 2, -2, True, False, "1", 0.5, 1.0, -1.0, [1], None])
def test_mode_not_plus_minus_one(mode):
    data = paper_dict()
    data["chains"][1]["mode"] = mode
    assert "chains[2].mode" in refusal(data)


@pytest.mark.parametrize("text", ["mode = 0", "mode = 2", "mode = -2", "mode = true", 'mode = "1"', "mode = 1.0"])
def test_mode_in_toml(text):
    toml = robot_text(paper_robot()).replace("mode = 1", text, 1)
    assert "chains[1].mode" in toml_refusal(toml)


@pytest.mark.parametrize("count", [0, 1, 2, MAX_CHAINS + 1, 40])
def test_chain_count(count):
    data = paper_dict()
    data["chains"] = [copy.deepcopy(data["chains"][k % 4]) for k in range(count)]
    msg = refusal(data)
    assert "chains" in msg and f"got {count}" in msg


def test_chain_count_in_toml():
    text = robot_text(paper_robot())
    first, *rest = text.split("[[chains]]")
    two = first + "[[chains]]" + "[[chains]]".join(rest[:2]) + "\n[workspace]\n"
    assert "got 2" in toml_refusal(two)
    assert "missing key 'chains'" in toml_refusal('name = "none"\n')
    assert "got 0" in toml_refusal('name = "none"\nchains = []\n')


@pytest.mark.parametrize("chain", [1, 2, 3, 4])
def test_chain_cannot_reach_home(chain):
    data = paper_dict()
    data["chains"][chain - 1]["L2_mm"] = 30.0  # |C - O| = 288 mm > L1 + L2 = 275 mm
    msg = refusal(data)
    assert f"chains[{chain}]" in msg and "home pose" in msg and "reach" in msg
    data = paper_dict()
    data["chains"][chain - 1]["base_xy_mm"] = [0.0, 0.0]  # O_n at M: |C - O| = 112 mm ...
    data["chains"][chain - 1]["L2_mm"] = 400.0  # ... below |L1 - L2| = 155 mm
    msg = refusal(data)
    assert f"chains[{chain}]" in msg and "home pose" in msg


@pytest.mark.parametrize("chain", [1, 4])
def test_home_near_serial_singularity(chain):
    """A chain stretched at home (L1 + L2 just above |C - O| = 288 mm) is at a serial singularity."""
    data = paper_dict()
    data["chains"][chain - 1]["L2_mm"] = 288.0 - 245.0 + 0.05  # |sin(theta - alpha)| = 0.05
    msg = refusal(data)
    assert f"chains[{chain}]" in msg and "serial singularity" in msg and "home pose" in msg
    data["chains"][chain - 1]["L2_mm"] = 245.0 + 288.0 - 0.2  # folded: L2 - L1 just below |C - O|, 0.03
    msg = refusal(data)
    assert f"chains[{chain}]" in msg and "serial singularity" in msg


def _chain_through(c: np.ndarray, theta: float, l1: float, l2: float) -> dict:
    """A chain whose follower link, at home, points along theta into C = c; driving link at right angles."""
    b = c - l2 * np.array([math.cos(theta), math.sin(theta)])
    alpha = theta - math.pi / 2
    o = b - l1 * np.array([math.cos(alpha), math.sin(alpha)])
    oc, ob = c - o, b - o
    mode = 1 if oc[0] * ob[1] - oc[1] * ob[0] > 0 else -1
    return {"base_xy_mm": [float(o[0]), float(o[1])], "L1_mm": l1, "L2_mm": l2, "mode": mode}


@pytest.mark.parametrize("n", [3, 4])
def test_home_at_parallel_singularity_concurrent(n):
    """Every follower link through the platform centre M: nothing holds the rotation (J1's phi column 0)."""
    chains = []
    for k in range(n):
        b = 2 * math.pi * k / n + 0.3
        c = 112.0 * np.array([math.cos(b), math.sin(b)])
        chain = _chain_through(c, b, 245.0, 242.0)  # theta = b: B, C, M collinear
        chains.append(dict(chain, platform_radius_mm=112.0, platform_angle_deg=math.degrees(b)))
    msg = refusal({"name": "concurrent", "chains": chains})
    assert "parallel singularity" in msg and "home pose" in msg and "chains" in msg


def test_home_at_parallel_singularity_parallel_links():
    """Every follower link parallel (horizontal): nothing holds the platform's y translation."""
    chains = []
    for k, b in enumerate((30.0, 150.0, 270.0)):
        c = 112.0 * np.array([math.cos(math.radians(b)), math.sin(math.radians(b))])
        theta = 0.0 if k % 2 == 0 else math.pi
        chain = _chain_through(c, theta, 245.0, 242.0)
        chains.append(dict(chain, platform_radius_mm=112.0, platform_angle_deg=b))
    msg = refusal({"name": "parallel", "chains": chains})
    assert "parallel singularity" in msg and "home pose" in msg


def test_the_singularity_builder_is_otherwise_sound():
    """The same construction with follower links at 60° to each other is a usable robot."""
    chains = []
    for k in range(3):
        b = 2 * math.pi * k / 3
        c = 112.0 * np.array([math.cos(b), math.sin(b)])
        chain = _chain_through(c, b + math.pi / 2, 245.0, 242.0)  # links tangent to the platform circle
        chains.append(dict(chain, platform_radius_mm=112.0, platform_angle_deg=math.degrees(b)))
    robot = parse_robot(
        {"name": "tangent", "chains": chains, "workspace": {"half_width_mm": 10.0, "calibration_half_width_mm": 5.0}}
    )
    assert robot.n_chains == 3


def test_invalid_toml():
    for text in ("name = ", "[[chains]\nL1_mm = 1", "L1_mm = 1\nL1_mm = 2", "x = [1, 2"):
        msg = toml_refusal(text)
        assert "not valid TOML" in msg and "x.toml" in msg


def test_file_refusals(tmp_path):
    good = robot_text(paper_robot())
    cases = {
        "latin1.toml": ("# caf\xe9\n" + good).encode("latin-1"),
        "bom-invalid.toml": b"\xff\xfe" + good.encode("utf-16-le"),
        "big.toml": good.encode() + b"#" * (2 * MAX_ROBOT_FILE_BYTES),
    }
    for name, raw in cases.items():
        (tmp_path / name).write_bytes(raw)
    assert "UTF-8" in file_refusal(tmp_path / "latin1.toml")
    assert "UTF-8" in file_refusal(tmp_path / "bom-invalid.toml")
    assert "bytes" in file_refusal(tmp_path / "big.toml")
    assert "regular file" in file_refusal(tmp_path)  # a directory
    assert "no such" in file_refusal(tmp_path / "missing.toml")
    assert "no such" in file_refusal(str(tmp_path / "missing.toml"))
    (tmp_path / "empty.toml").write_bytes(b"")
    assert "missing key 'chains'" in file_refusal(tmp_path / "empty.toml")
    (tmp_path / "ok.toml").write_text(good, "utf-8")
    assert read_robot_file(tmp_path / "ok.toml") == paper_robot()


def file_refusal(path) -> str:
    with pytest.raises(ValueError) as exc:
        load_robot(path)
    msg = one_line(exc.value)
    assert str(Path(path).name) in msg
    return msg


def test_unknown_shipped_name():
    msg = file_refusal("no-such-robot")
    assert "no such" in msg


@pytest.mark.parametrize("literal", ["nan", "inf", "-inf", "+nan"])
@pytest.mark.parametrize(
    "key", ["L1_mm", "L2_mm", "platform_radius_mm", "platform_angle_deg", "stiffness", "base_xy_mm"]
)
def test_nonfinite_chain_values(key, literal):
    data = paper_dict()
    value = float(literal)
    data["chains"][1][key] = [value, 282.0] if key == "base_xy_mm" else value
    assert f"chains[2].{key}" in refusal(data)
    text = robot_text(paper_robot())
    lines = text.splitlines()
    idx = [i for i, line in enumerate(lines) if line.startswith(key)][1] if key != "stiffness" else None
    if idx is not None:
        lines[idx] = f"{key} = [{literal}, 282.0]" if key == "base_xy_mm" else f"{key} = {literal}"
        assert f"chains[2].{key}" in toml_refusal("\n".join(lines))


@pytest.mark.parametrize("literal", ["nan", "inf", "-inf"])
@pytest.mark.parametrize("key", WORKSPACE_KEYS)
def test_nonfinite_workspace_values(key, literal):
    text = robot_text(paper_robot())
    lines = [f"{key} = {literal}" if line.startswith(key) else line for line in text.splitlines()]
    assert f"workspace.{key}" in toml_refusal("\n".join(lines))


@pytest.mark.parametrize(
    "key,value",
    [
        ("L1_mm", "245"),
        ("L2_mm", [242.0]),
        ("platform_radius_mm", True),
        ("platform_angle_deg", "45°"),
        ("stiffness", "1"),
        ("base_xy_mm", [1.0, 2.0, 3.0]),
        ("base_xy_mm", [282.0]),
        ("base_xy_mm", "282, 282"),
        ("base_xy_mm", ["282", 282.0]),
        ("base_xy_mm", {"x": 282.0, "y": 282.0}),
    ],
)
def test_wrong_types_in_chain(key, value):
    data = paper_dict()
    data["chains"][3][key] = value
    assert f"chains[4].{key}" in refusal(data)


def test_wrong_types_elsewhere():
    data = paper_dict()
    data["chains"] = {"base_xy_mm": [1, 2]}
    assert "chains" in refusal(data)
    data = paper_dict()
    data["chains"][1] = [1, 2, 3]
    assert "chains[2]" in refusal(data)
    data = paper_dict()
    data["workspace"] = 80.0
    assert "workspace" in refusal(data)
    data = paper_dict()
    data["workspace"]["half_width_mm"] = "80"
    assert "workspace.half_width_mm" in refusal(data)
    data = paper_dict()
    data["name"] = 5
    assert "name" in refusal(data)
    assert "table" in refusal([1, 2])
    assert "chains" in toml_refusal('chains = "four"\n')


def test_stiffness_refusals():
    for value, chain in ((0.0, 2), (-1.0, 3)):
        data = paper_dict()
        data["chains"][chain - 1]["stiffness"] = value
        assert f"chains[{chain}].stiffness" in refusal(data)
    data = paper_dict()
    data["chains"][2]["stiffness"] = 1e-4  # 1e4 x weaker than the others: not one robot's servos
    assert "chains[3].stiffness" in refusal(data)


def test_calibration_square_larger_than_study_square():
    data = paper_dict()
    data["workspace"]["calibration_half_width_mm"] = 90.0
    msg = refusal(data)
    assert "workspace.calibration_half_width_mm" in msg and "half_width_mm" in msg


@pytest.mark.parametrize("half_width", [200.0, 300.0])
def test_study_square_out_of_reach(half_width):
    data = paper_dict()
    data["workspace"]["half_width_mm"] = half_width
    msg = refusal(data)
    assert "workspace.half_width_mm" in msg and "chains[" in msg and "study-square" in msg


def test_study_square_of_one_chain_out_of_reach():
    """Only chain 2 is short: the refusal names the workspace key and that chain."""
    data = paper_dict()
    data["chains"][1]["L2_mm"] = 60.0  # L1 + L2 = 305 mm: home (|C - O| = 288 mm) is reached, the far corner not
    msg = refusal(data)
    assert "workspace.half_width_mm" in msg and "chains[2]" in msg


def test_turned_calibration_square_out_of_reach():
    """Plans that vary phi turn the platform by ±phi_half_range_deg on the calibration square:
    a range the chains cannot follow is refused naming that key and the chain."""
    data = paper_dict()
    data["workspace"]["phi_half_range_deg"] = 90.0
    msg = refusal(data)
    assert "workspace.phi_half_range_deg" in msg and "chains[" in msg and "phi 90°" in msg
    data["workspace"]["phi_half_range_deg"] = 0.0  # no turned plans: nothing more to check
    assert parse_robot(data).workspace.phi_half_range_deg == 0.0


@pytest.mark.parametrize("name", ["", "   ", "n" * 201, 5, ["a"]])
def test_a_blank_long_or_non_text_name_is_refused_as_an_instruments_is(name):
    """Issue 28 (the battery's one robot-file defect): a blank name was accepted for a robot, refused for an
    instrument; both now take 1 to MAX_NAME_CHARS characters of text, and the message stays short."""
    data = paper_dict()
    data["name"] = name
    msg = refusal(data)
    assert "name: expected text of 1 to 200 characters" in msg and len(msg) < 200
