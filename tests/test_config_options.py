"""A config dataclass as a command's options (``fourrrr.console.parse_config``), the one style of
every command with a training or study config: each field an option with its docstring as help,
typed by its annotation, a usage error one line naming the option (exit 2)."""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Annotated, Literal

import pytest

from fourrrr.console import Option, field_docs, parse_config
from fourrrr.errors import InputError


@dataclass(frozen=True)
class Base:
    epochs: int = 1500
    """full-batch Adam steps"""


@dataclass(frozen=True)
class Toy(Base):
    lr: float = 1e-2
    """learning
    rate"""
    robot: str | None = None
    """a robot file"""
    seed_of: int | None = None
    """a seed, or None"""
    select: bool = True
    """cross-validate"""
    budgets: tuple[int, ...] = (48, 100)
    """budgets [poses]"""
    variant: Literal["structured", "pose"] = "structured"
    """which network"""
    out: Annotated[str, Option(aliases=("-o",))] = "runs/x.json"
    """where it goes"""
    hidden_one: Annotated[int, Option(hidden=True)] = 7


def test_every_field_is_an_option_of_its_type():
    assert parse_config(Toy, [], "toy", "") == Toy()
    got = parse_config(
        Toy,
        ["--epochs", "3", "--lr", "0.5", "--robot", "r.toml", "--seed-of", "None", "--no-select"]
        + ["--budgets", "24", "48", "--variant", "pose", "-o", "m.json"],
        "toy",
        "",
    )
    assert got == Toy(3, 0.5, "r.toml", None, False, (24, 48), "pose", "m.json", 7)
    assert parse_config(Toy, ["--seed-of", "5"], "toy", "").seed_of == 5


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--epochs", "abc"], "argument --epochs: 'abc' is not an integer"),
        (["--lr", "fast"], "argument --lr: 'fast' is not a number"),
        (["--variant", "lstm"], "argument --variant: invalid choice: 'lstm'"),
        (["--hidden-one", "3"], "unrecognized arguments: --hidden-one 3"),
        (["--budgets"], "argument --budgets: expected at least one argument"),
    ],
)
def test_a_bad_option_is_one_line_naming_it(capsys, argv, message):
    with pytest.raises(SystemExit) as exc:
        parse_config(Toy, argv, "toy", "")
    err = capsys.readouterr().err
    assert exc.value.code == 2 and err.count("\n") == 1 and err.startswith(f"toy: error: {message}"), err


def test_the_help_is_each_fields_docstring_and_default(capsys):
    assert field_docs(Toy)["lr"] == "learning rate" and field_docs(Toy)["epochs"] == "full-batch Adam steps"
    with pytest.raises(SystemExit):
        parse_config(Toy, ["--help"], "toy", "the toy")
    text = " ".join(capsys.readouterr().out.split())
    for part in ("full-batch Adam steps (default: 1500)", "budgets [poses] (default: 48 100)", "-o STR"):
        assert part in text, part
    assert "hidden-one" not in text


@pytest.mark.parametrize(
    "make, needle",
    [
        (lambda: __import__("fourrrr.rl.config", fromlist=["x"]).RLSettings(gamma=2.0), "gamma (--gamma) is 2.0"),
        (
            lambda: __import__("fourrrr.rl.config", fromlist=["x"]).RLSettings(net_arch=(64, 0)),
            "net_arch (--net-arch) is 0",
        ),
        (lambda: __import__("fourrrr.rl.config", fromlist=["x"]).RLSettings(seed=2**40), "seed (--seed) is"),
        (lambda: __import__("fourrrr.rl.config", fromlist=["x"]).RLSettings(ent_coef="-1"), "ent_coef (--ent-coef)"),
        (lambda: __import__("fourrrr.rl.config", fromlist=["x"]).RLSettings(total_timesteps=10**40), "a huge integer"),
        (lambda: __import__("fourrrr.compensation.residual_mlp", fromlist=["x"]).Hyperparameters(lr=9e39), "lr (--lr)"),
        (
            lambda: __import__("fourrrr.compensation.residual_mlp", fromlist=["x"]).Hyperparameters(
                weight_decay=float("inf")
            ),
            "weight_decay",
        ),
    ],
)
def test_a_config_out_of_its_declared_range_is_refused_through_the_api_too(make, needle):
    """Issue 28, class 5: the ranges live on the fields (console.Option low/high), checked where the config
    is made, so the library's callers get the same refusal as the CLI (each of these was accepted before)."""
    with pytest.raises(InputError, match=re.escape(needle)):
        make()


@pytest.mark.parametrize("raw", ["0", "-2", "2.5", "two", "1e3", "³", " 0 ", "1025"])
def test_a_workers_variable_that_is_no_process_count_is_refused_by_name(monkeypatch, raw):
    from fourrrr.console import WORKERS_VAR, default_workers
    from fourrrr.errors import InputError

    monkeypatch.setenv(WORKERS_VAR, raw)
    with pytest.raises(InputError, match=r"^\$FOURRRR_WORKERS is .*: expected a whole number of processes >= 1"):
        default_workers()


def test_the_workers_variable_sets_the_local_pools_default(monkeypatch):
    """$FOURRRR_WORKERS where set (blanks around it allowed), else one process per CPU core; the study's
    local engine opens that many, never more than it has jobs."""
    import os

    from fourrrr.console import WORKERS_VAR, default_workers
    from fourrrr.studies import engines

    monkeypatch.setenv(WORKERS_VAR, " 3 ")
    assert default_workers() == 3
    with engines.open_engine("local", n_jobs=2) as eng:
        assert eng.workers == 2
    monkeypatch.setenv(WORKERS_VAR, "")
    assert default_workers() == (os.cpu_count() or 1)
    monkeypatch.delenv(WORKERS_VAR)
    assert default_workers() == (os.cpu_count() or 1)
