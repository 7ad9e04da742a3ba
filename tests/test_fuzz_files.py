"""Fuzzing the description files (issue 28): arbitrary text, and a valid robot or instrument file with any
one value replaced by any TOML value, is a description or one line naming the file; never a traceback."""

from __future__ import annotations

import re

from hypothesis import given, settings
from hypothesis import strategies as st

from fourrrr.errors import InputError
from fourrrr.measure.instrument import instrument_text, parse_instrument_toml, shipped_instrument
from fourrrr.model.description import parse_robot_toml, robot_text, shipped_robot

ROBOT = robot_text(shipped_robot("3rrr-120"))
INSTRUMENT = instrument_text(shipped_instrument("camera-3marker"))
_VALUE_LINE = re.compile(r"^(\s*[A-Za-z_][A-Za-z0-9_]*\s*=\s*)(.+)$", re.M)

toml_values = st.one_of(
    st.integers(min_value=-(10**600), max_value=10**600).map(str),
    st.integers(min_value=4300, max_value=6000).map(lambda n: "1" + "0" * n),  # past Python's int() digit limit
    st.floats(allow_nan=True, allow_infinity=True).map(repr),  # inf / nan are TOML too
    st.booleans().map(lambda b: str(b).lower()),
    st.text(max_size=20).map(lambda t: '"' + t.replace("\\", "\\\\").replace('"', '\\"') + '"'),
    st.lists(st.floats(allow_nan=False, allow_infinity=False, width=32), max_size=4).map(
        lambda xs: "[" + ", ".join(repr(float(x)) for x in xs) + "]"
    ),
    st.just("[]"),
    st.just("{}"),
)


def _one_line_or_parsed(parse, text: str) -> None:
    try:
        parse(text, "fuzzed file")
    except InputError as exc:
        msg = str(exc)
        assert "\n" not in msg and msg.startswith("fuzzed file"), msg


@settings(max_examples=150, deadline=None)
@given(st.text(max_size=300))
def test_any_text_as_a_robot_or_instrument_file(text):
    _one_line_or_parsed(parse_robot_toml, text)
    _one_line_or_parsed(parse_instrument_toml, text)


@settings(max_examples=300, deadline=None)
@given(st.data())
def test_a_valid_file_with_one_value_replaced_by_any_toml_value(data):
    for base, parse in ((ROBOT, parse_robot_toml), (INSTRUMENT, parse_instrument_toml)):
        lines = list(_VALUE_LINE.finditer(base))
        m = lines[data.draw(st.integers(0, len(lines) - 1))]
        value = data.draw(toml_values)
        text = base[: m.start(2)] + value + base[m.end(2) :]
        _one_line_or_parsed(parse, text)
