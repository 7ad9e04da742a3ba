"""What this distribution's installed metadata says: its top-level packages and its entry points.
The layers read their plug-ins here (the compensator registry, the envs, the study cache), so no layer
names one above it and every reader sees the same deduplicated list."""

from __future__ import annotations

import functools
import importlib.metadata

DISTRIBUTION = "fourrrr"  # this project's distribution name, whose metadata lists its packages


@functools.cache
def own_packages() -> frozenset[str]:
    """The top-level packages this distribution installs (the library and the env package above it)."""
    dists = importlib.metadata.packages_distributions()
    return frozenset({"fourrrr"} | {top for top, names in dists.items() if DISTRIBUTION in names})


def entry_points(group: str) -> list[importlib.metadata.EntryPoint]:
    """The entry points of ``group``, one per (name, target) (a distribution installed twice lists
    its entry points twice), sorted by name."""
    found = {(ep.name, ep.value): ep for ep in importlib.metadata.entry_points(group=group)}
    return sorted(found.values(), key=lambda ep: ep.name)
