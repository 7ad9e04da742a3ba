"""Print a pip constraints file that pins every dependency of the package and of its test extra to the
lowest version pyproject.toml declares (``name>=X`` -> ``name==X``), for CI's lowest-versions job: a
floor that does not work is found there, not by a user.

    python .ci/lowest.py > lowest.txt && pip install -c lowest.txt -e ".[test]"
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

ROOT = Path(__file__).resolve().parents[1]
FLOOR = re.compile(r"^\s*([A-Za-z0-9_.-]+)(?:\[[^\]]*\])?\s*>=\s*([0-9][^,;\s]*)\s*(?:;(.*))?$")


def floors(pyproject: Path = ROOT / "pyproject.toml") -> dict[str, str]:
    """name -> its declared floor, for the dependencies and the test extra (markers kept out)."""
    project = tomllib.loads(pyproject.read_text())["project"]
    out: dict[str, str] = {}
    for req in [*project["dependencies"], *project["optional-dependencies"]["test"]]:
        m = FLOOR.match(req)
        if m is None:
            raise SystemExit(f"pyproject.toml: {req!r} has no '>=' floor; every dependency declares one")
        out[m.group(1).lower()] = m.group(2)
    return out


def main() -> int:
    for name, version in floors().items():
        print(f"{name}=={version}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
