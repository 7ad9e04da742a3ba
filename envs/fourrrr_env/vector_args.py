"""The vector envs' arguments, checked as ``SyncVectorEnv`` reads them: the seeds of a ``reset``
(:func:`env_seeds`), its ``reset_mask`` (:func:`reset_mask`), a step's actions (:func:`check_actions`),
the autoreset modes and the largest N; shared by ``vector`` (one process) and ``sharded`` (several).
"""

from __future__ import annotations

import enum
from typing import Any

import numpy as np
import numpy.typing as npt

from fourrrr.errors import InputError

try:
    from gymnasium.vector import AutoresetMode
except ImportError:  # gymnasium 1.0 (the floor): only next-step autoreset, and no enum to name it

    class AutoresetMode(enum.Enum):  # type: ignore[no-redef]
        """Gymnasium 1.1's ``gymnasium.vector.AutoresetMode``, for the versions before it."""

        NEXT_STEP = "NextStep"
        SAME_STEP = "SameStep"
        DISABLED = "Disabled"


FloatArray = npt.NDArray[np.float64]
MAX_NUM_ENVS = 65_536  # robots in one vector env [-]: far past any batch that pays, short of exhausting memory
AUTORESET_MODES = (AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP, AutoresetMode.DISABLED)


def env_seeds(seed: int | list[int | None] | None, num_envs: int) -> list[int | None]:
    """Each env's seed as ``SyncVectorEnv`` gives them: an integer s seeds env i with s + i, a list
    gives each its own (None: not reseeded), None reseeds none; InputError for anything else."""
    if seed is None:
        return [None] * num_envs
    if isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
        return [int(seed) + i for i in range(num_envs)]
    if not isinstance(seed, (list, tuple)):
        raise InputError(f"seed: expected an integer, a list of {num_envs} seeds or None, got {seed!r}")
    seeds = list(seed)
    if len(seeds) != num_envs:
        raise InputError(f"seed: a list of {num_envs} seeds (one per env), got {len(seeds)}")
    return seeds


def reset_mask(options: dict[str, Any] | None, num_envs: int) -> npt.NDArray[np.bool_] | None:
    """The rows a ``reset(options=...)`` resets: its ``reset_mask`` (num_envs,) bool, checked, or None
    for all; InputError for any other option or a mask that is not such an array or resets none."""
    opts = dict(options or {})
    mask = opts.pop("reset_mask", None)
    if opts:
        raise InputError(
            f"reset(options=...): the vector env takes only 'reset_mask', got {', '.join(map(repr, opts))}"
        )
    if mask is None:
        return None
    if not isinstance(mask, np.ndarray) or mask.dtype != np.bool_ or mask.shape != (num_envs,):
        raise InputError(f"reset_mask: expected a numpy bool array of shape ({num_envs},), got {mask!r}")
    if not mask.any():
        raise InputError("reset_mask: at least one env to reset")
    return mask


def check_actions(actions: Any, shape: tuple[int, int], ignored: npt.NDArray[np.bool_] | None = None) -> FloatArray:
    """``actions`` as ``shape`` (N, n) finite numbers clipped to [-1, 1]; InputError naming the row and
    servo otherwise. ``ignored`` (N,): rows whose action is not used (a NEXT_STEP autoreset; SyncVectorEnv
    does not read it either), so it may be anything of the right shape."""
    if np.iscomplexobj(actions):
        raise InputError(f"actions: expected real numbers of shape {shape}, got complex values")
    try:
        a = np.asarray(actions, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(f"actions: expected numbers of shape {shape} ({exc})") from None
    if a.shape != shape:
        raise InputError(f"actions: expected shape {shape} (num_envs, n chains), got shape {a.shape}")
    bad = ~np.isfinite(a)
    if ignored is not None:
        bad &= ~ignored[:, None]
    if bad.any():
        i, j = np.argwhere(bad)[0]
        raise InputError(f"actions[{i}, {j}] (env {i}, correction of servo {j + 1}) is {a[i, j]}, must be finite")
    return np.clip(np.where(np.isfinite(a), a, 0.0), -1.0, 1.0)
