"""Pickling of ``FourRRR-v0`` by replay: the copy rebuilds its robot from the env's arguments and
replays the episode from its seed and actions, rather than pickling the pymunk world (which
cannot be pickled, and whose state after a failed move is not one a replay reaches)."""

from __future__ import annotations

from typing import Any

import numpy as np


class ReplayPickling:
    """``__getstate__`` / ``__setstate__`` of :class:`fourrrr_env.env.FourRRREnv` (a mixin: it reads and
    sets the env's episode state, ``_init_kwargs``, ``_actions``, ``_episode_rng_state``, ``_failure``)."""

    def __getstate__(self) -> dict[str, Any]:
        kwargs = dict(self._init_kwargs)
        kwargs["base_compensator"] = self.base_compensator  # the loaded object: the copy needs no file
        if self._own_cell:
            kwargs["cell"] = None
        else:
            kwargs["cell"] = self.cell
        return {
            "kwargs": kwargs,
            "np_random_seed": self._np_random_seed,
            "np_random_state": None if self._np_random is None else self._np_random.bit_generator.state,
            "episode_rng_state": self._episode_rng_state,
            "episode_thermal_state": getattr(self, "_episode_thermal_state", None),
            "actions": [a.copy() for a in self._actions],
            "failure": self._failure,
            "action_space": self.action_space,
            "spec": self.spec,
        }

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__init__(**state["kwargs"])
        self.action_space = state["action_space"]
        self.spec = state["spec"]
        if state["episode_rng_state"] is None:  # before the first reset, or after a failed one
            if state.get("np_random_state") is not None:  # (.get: a pickle from before these keys)
                rng = np.random.Generator(np.random.PCG64())
                rng.bit_generator.state = state["np_random_state"]
                self._np_random, self._np_random_seed = rng, state["np_random_seed"]
            self._failure = state.get("failure")
            return
        rng = np.random.Generator(np.random.PCG64())
        rng.bit_generator.state = state["episode_rng_state"]
        self._np_random, self._np_random_seed = rng, state["np_random_seed"]
        self._episode_rng_state = rng.bit_generator.state
        self._restore_drift(state.get("episode_thermal_state"))  # the hall's state when the episode began
        self._episode_thermal_state = state.get("episode_thermal_state")
        self._start_episode()
        for a in state["actions"]:  # the good steps only: a failed one left nothing to replay
            self._step_checked(self._check_action(a))
            self._actions.append(a)
        self._failure = state.get("failure")
