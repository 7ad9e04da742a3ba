"""Every choice list comes from its registry: a plan and a preset registered at run time are offered
(in ``--help``) and accepted by every command that takes one; an unknown name is refused naming the
registered ones."""

from __future__ import annotations

import csv

import pytest

from fourrrr import cli
from fourrrr.errors import InputError
from fourrrr.measure import plans
from fourrrr.measure.choices import check_choice
from fourrrr.robots import presets

TOY_PLAN, TOY_PRESET = "toy-ring48", "toy-flawless"


def _toy_plan(robot=None):
    """a toy: the paper's grid at phi = +1 deg"""
    p = plans.grid_plan(plans.PLAN_GRID_SIDE, plans.PLAN_HALF_WIDTH_MM)
    p[:, 2] = 0.017453292519943295
    return p


@pytest.fixture
def toys(monkeypatch):
    monkeypatch.setitem(plans.PLANS, TOY_PLAN, _toy_plan)
    monkeypatch.setitem(presets.PRESETS, TOY_PRESET, presets.PRESETS["nominal"])


def _help(capsys, argv) -> str:
    with pytest.raises(SystemExit) as exc:
        cli.main(argv)
    assert exc.value.code == 0
    return capsys.readouterr().out


@pytest.mark.parametrize(
    "argv, offered",
    [
        (["measure", "--help"], (TOY_PLAN, TOY_PRESET)),
        (["evaluate", "--help"], (TOY_PLAN, TOY_PRESET)),
        (["repeatability", "--help"], (TOY_PRESET,)),
        (["report", "--help"], (TOY_PRESET,)),
        (["train-residual", "--help"], (TOY_PLAN, TOY_PRESET)),
        (["train-rl", "--help"], (TOY_PRESET,)),
    ],
)
def test_a_registered_plan_and_preset_are_offered(toys, capsys, argv, offered):
    text = " ".join(_help(capsys, argv).split())  # argparse wraps lines
    for name in offered:
        assert name in text, (argv, name)


def test_the_accuracy_study_offers_them(toys, capsys):
    from fourrrr.studies import accuracy

    with pytest.raises(SystemExit):
        accuracy.cli(["--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert TOY_PLAN in text and TOY_PRESET in text


def test_a_registered_plan_and_preset_are_accepted(toys, tmp_path):
    """``fourrrr measure`` runs the toy plan on the toy preset; the training scripts' checks take them."""
    from fourrrr.rl.train_cli import Args as RLArgs
    from fourrrr.rl.train_cli import check_args as rl_check
    from fourrrr.studies.train_residual import Args, check_args

    out = tmp_path / "m.csv"
    argv = ["measure", "--plan", TOY_PLAN, "--preset", TOY_PRESET, "--backend", "analytic", "--no-progress"]
    assert cli.main([*argv, "-o", str(out)]) == 0
    with out.open() as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 48 and {float(r["phi_deg"]) for r in rows} == {1.0}
    check_args(Args(plan=TOY_PLAN, preset=TOY_PRESET, out=""))
    rl_check(RLArgs(preset=TOY_PRESET, out=""))


@pytest.mark.parametrize("option, value", [("plan", "optimal-49"), ("preset", "papr"), ("backend", "mujoco")])
def test_an_unknown_name_is_refused_naming_the_registered_ones(toys, option, value):
    from fourrrr.studies.train_residual import Args, check_args

    with pytest.raises(InputError) as exc:
        check_args(Args(**{option: value, "out": ""}))
    msg = str(exc.value)
    registry = {"plan": plans.PLANS, "preset": presets.PRESETS, "backend": presets.BACKENDS}[option]
    assert f"--{option} {value!r}" in msg and all(k in msg for k in registry)


def test_optimal48_is_a_train_residual_plan():
    """The defect this guards: ``train-residual --plan optimal48`` was refused by a copied Literal."""
    from fourrrr.studies.train_residual import Args, check_args

    check_args(Args(plan="optimal48", out=""))
    check_choice("plan", ("paper48", "optimal48"))
    with pytest.raises(InputError, match="--plan 'nope'"):
        check_choice("plan", ("paper48", "nope"))
