"""A study's numbers without its wall-clock figures: what must not change when a job is recomputed
(shared by the study-cache and study-engine tests)."""

from __future__ import annotations

import re
from typing import Any

CLOCK_KEYS = frozenset({"timing", "timings", "wall_s"})  # keys whose values are wall-clock times
CLOCK_TEXT = re.compile(r"\(total [0-9.]+ s\)")  # the story table's "(total 5.4 s)" line


def without_clock(x: Any, keys: frozenset[str] = CLOCK_KEYS) -> Any:
    """``x`` (a study.json tree) with every key of ``keys`` dropped and the total-time text blanked."""
    if isinstance(x, dict):
        return {k: without_clock(v, keys) for k, v in x.items() if k not in keys}
    if isinstance(x, list):
        return [without_clock(v, keys) for v in x]
    if isinstance(x, str):
        return CLOCK_TEXT.sub("", x)
    return x
