"""One robot value (``fourrrr.model.description``): the edges (the CLI, the envs, the training
scripts) resolve a robot argument once, with ``load_robot``, into a ``RobotDescription``; below them
every ``robot`` parameter takes that object (default the paper's 4RRR), and a name or a path handed
to the library is refused with a TypeError that says where and what to call instead."""

from __future__ import annotations

import numpy as np
import pytest

from fourrrr.measure import plan, test_points
from fourrrr.model import description
from fourrrr.model.description import DEFAULT_ROBOT, load_robot, paper_robot, shipped_robot
from fourrrr.model.geometry import Geometry
from fourrrr.robots.presets import make_robot, robot_spec


def test_the_default_robot_is_the_papers_description():
    assert DEFAULT_ROBOT is paper_robot() and load_robot(None) is DEFAULT_ROBOT
    assert Geometry.nominal().robot is DEFAULT_ROBOT
    np.testing.assert_array_equal(plan("paper48"), plan("paper48", robot=shipped_robot("paper-4rrr")))


@pytest.mark.parametrize("bad", ["3rrr-120", "robots/my.toml", None])
@pytest.mark.parametrize(
    "call, where",
    [
        (lambda r: plan("paper48", robot=r), "plan 'paper48'"),
        (lambda r: test_points(r), "test_points"),
        (lambda r: make_robot("paper", backend="analytic", robot=r), "robot_spec 'paper'"),
        (lambda r: robot_spec("nominal", robot=r), "robot_spec 'nominal'"),
        (lambda r: Geometry.nominal(r), "Geometry"),
    ],
)
def test_a_name_path_or_none_below_the_edges_is_refused_naming_the_resolver(call, where, bad):
    with pytest.raises(TypeError, match=rf"^{where}: robot must be a RobotDescription, got .*fourrrr\.load_robot"):
        call(bad)


def test_a_cli_command_resolves_its_robot_once(tmp_path, monkeypatch):
    """``fourrrr measure --robot 3rrr-120``: one ``load_robot`` call, at the edge; the library gets the
    description (a second resolution anywhere below would count here)."""
    from fourrrr import cli

    calls: list[object] = []
    real = description.load_robot

    def counting(arg):
        calls.append(arg)
        return real(arg)

    monkeypatch.setattr(description, "load_robot", counting)
    out = tmp_path / "m.csv"
    argv = ["measure", "--robot", "3rrr-120", "--backend", "analytic", "-o", str(out), "--no-progress"]
    assert cli.main(argv) == 0
    assert calls == ["3rrr-120"]
    assert out.read_text().splitlines()[0].count("alpha") == 3  # the 3RRR's three joint-angle columns


def test_the_main_job_resolves_its_robot_once(tmp_path, monkeypatch, capsys):
    """``train_residual.py --robot 3rrr-120``: campaign, calibration, training, evaluation and the saved
    model all work from the one description ``check_args`` resolved."""
    pytest.importorskip("torch")
    from fourrrr.compensation import recorded_robot
    from fourrrr.studies import train_residual

    calls: list[object] = []
    real = description.load_robot
    monkeypatch.setattr(description, "load_robot", lambda arg: calls.append(arg) or real(arg))
    out = tmp_path / "three.json"
    tiny = ["--backend", "analytic", "--epochs", "30", "--ensemble", "2", "--hidden", "4", "--no-select"]
    argv = [*tiny, "--harmonics", "4", "--no-progress", "--robot", "3rrr-120", "--out", str(out)]
    assert train_residual.cli(argv) == 0
    assert calls == ["3rrr-120"]
    assert recorded_robot(out) == shipped_robot("3rrr-120") and "campaign (3rrr-120," in capsys.readouterr().out
