"""The named choices every command offers, read from their registries when asked (never copied):
plans (:data:`fourrrr.measure.PLANS`), robot presets (:data:`fourrrr.robots.PRESETS`) and simulator
backends (:data:`fourrrr.robots.BACKENDS`). A plan or preset registered at run time is offered by
every command that takes one, in its ``--help`` and its checks."""

from __future__ import annotations

from collections.abc import Iterable, Mapping

from fourrrr.errors import InputError
from fourrrr.measure.plans import PLANS
from fourrrr.robots.presets import BACKENDS, PRESETS

#: option name -> registry, for the commands' help texts and checks
REGISTRIES: dict[str, Mapping[str, object]] = {"plan": PLANS, "preset": PRESETS, "backend": BACKENDS}


def check_choice(option: str, value: str | Iterable[str] | None, choices: Mapping[str, object] | None = None) -> None:
    """Refuse (one line naming ``--option`` and the valid names) a value, or any of a tuple of values,
    that is not a key of the option's registry; None passes (the option was not given)."""
    if value is None:
        return
    registry = REGISTRIES[option] if choices is None else choices
    for v in (value,) if isinstance(value, str) else value:
        if v not in registry:
            raise InputError(f"--{option} {v!r} is not one of {', '.join(registry)}")


def plan_help() -> str:
    """``--plan``'s help: each registered plan and the first line of its builder's docstring."""
    return "; ".join(f"{k}: {(b.__doc__ or k).strip().splitlines()[0]}" for k, b in PLANS.items())


def check_choices(args: object, options: Iterable[str] = tuple(REGISTRIES)) -> None:
    """:func:`check_choice` of every one of ``options`` that ``args`` (a command's parsed arguments) carries."""
    for option in options:
        check_choice(option, getattr(args, option))


def choices_text(*options: str) -> str:
    """One line per option (default: every registry's): its registered names, for a command's ``--help``."""
    options = options or tuple(REGISTRIES)
    return "\n".join(f"--{o}: one of {', '.join(REGISTRIES[o])}" for o in options)
