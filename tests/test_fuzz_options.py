"""Fuzz of every numeric option of the CLI and the training scripts (issue 28): any text given to one
is either refused as a usage error (exit 2, one line naming the option, nothing written) or read as
a finite number in ASCII decimal that the command's own checks accept. The command's work is
replaced by a recorder, so an accepted value starts nothing; what is fuzzed is everything before it."""

from __future__ import annotations

import argparse
import math
import os

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import fourrrr.cli as cli
import fourrrr.cli.parser as cli_parser
from fourrrr import console
from fourrrr.console import DECIMAL, INTEGER

TRAINING = {"train-residual": "fourrrr.studies.train_residual", "train-rl": "fourrrr.rl.train_cli"}


def _numeric_options() -> list[tuple[str, str]]:
    """(command, option) for every option whose argparse type is a number, CLI and training scripts."""
    out = []
    parser = cli.build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    for name, p in sub.choices.items():
        if name in TRAINING:
            import importlib

            module = importlib.import_module(TRAINING[name])
            p = console.OneLineParser(prog=name)
            console.add_config_options(p, module.Args)
        for a in p._actions:
            numeric = str(a.metavar).split("|")[0] in ("INT", "FLOAT") or "counting_int" in getattr(
                a.type, "__qualname__", ""
            )
            if a.option_strings and numeric:
                out.append((name, a.option_strings[0]))
    return out


OPTIONS = _numeric_options()

HOSTILE = st.one_of(
    st.text(max_size=30),
    st.floats().map(repr),
    st.integers(-(10**40), 10**40).map(str),
    st.sampled_from(
        ["1_0", "１０", "١٠", " 5", "5 ", "0x10", "1e400", "-0", "nan", "inf", "-inf", "9" * 5000, "1e", ".", "+"]
    ),
)


def test_the_options_are_found():
    names = {o for _, o in OPTIONS}
    assert {"--seed", "--epochs", "--lr", "--total-timesteps", "--robots", "--grid", "--cycles"} <= names, names
    assert len(OPTIONS) >= 40, len(OPTIONS)


@settings(max_examples=600, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.sampled_from(OPTIONS), HOSTILE)
def test_any_text_for_a_numeric_option_is_refused_in_one_line_or_a_finite_ascii_number(
    tmp_path, monkeypatch, capsys, option, text
):
    command, flag = option
    seen: list = []

    def recorder(prog, handler, args):
        seen.append(args)
        return 0

    monkeypatch.setattr(cli_parser, "run_reporting_errors", recorder)  # what cli.main calls
    monkeypatch.setattr(console, "run_reporting_errors", recorder)  # the training scripts import it when called
    monkeypatch.chdir(tmp_path)
    needs = {"measure": ["-o", "x.csv"], "sensitivity": ["-o", "s"]}  # the commands' required options
    argv = [command, *needs.get(command, []), f"{flag}={text}"]
    try:
        rc = cli.main(argv)
    except SystemExit as exc:
        rc = exc.code
    err = capsys.readouterr().err.strip()
    assert os.listdir(tmp_path) == [], "an option's parse wrote a file"
    if rc == 2:
        assert len(err.splitlines()) == 1 and "Traceback" not in err, err
        assert flag in err or flag.lstrip("-") in err, (flag, err)
        return
    assert rc == 0 and seen, (rc, err)
    # accepted: the text is a number as the docs write them, and finite
    assert DECIMAL.fullmatch(text) or INTEGER.fullmatch(text), repr(text)
    assert math.isfinite(float(text))


@pytest.mark.parametrize("text", ["1_0", "１０", "١٠", " 5", "nan", "inf", "1e400", "9" * 5000])
def test_numbers_python_reads_but_a_user_does_not_type_are_refused(text):
    for parse in (console.integer_text, console.decimal_text):
        with pytest.raises(argparse.ArgumentTypeError):
            parse(text)
