"""The vector envs: ``gym.make_vec("FourRRR-v0" | "PlanarRRR-v0", num_envs=N)`` steps N robots as one batch.

See :class:`PlanarRRRVectorEnv`. Each of its N sub-envs is the env ``gym.make`` builds with the same
options (it draws the episodes, owns the robot and the tracker); with the analytic backend the vector
env moves all N robots in one numpy pass (:class:`fourrrr.robots.analytic_batch.AnalyticBatch`),
otherwise (pymunk, a lab's instrument, a given cell) it steps the sub-envs one after the other.
"""

from __future__ import annotations

import os
from typing import Any

import gymnasium as gym
import numpy as np
import numpy.typing as npt
from gymnasium.vector import VectorEnv
from gymnasium.vector.utils import batch_space

from fourrrr.errors import InputError
from fourrrr.rl.spaces import HOME_POSE
from fourrrr.robots.analytic_batch import AnalyticBatch
from fourrrr_env.env import FourRRREnv
from fourrrr_env.planar import PlanarRRREnv
from fourrrr_env.vector_args import (
    AUTORESET_MODES,
    MAX_NUM_ENVS,
    AutoresetMode,
    check_actions,
    env_seeds,
    reset_mask,
)
from fourrrr_env.vector_moves import BatchedMoves, IntArray, Part

FloatArray = npt.NDArray[np.float64]
BATCHED_MIN_ENVS = 4  # below this many robots the sub-envs' own scalar solver is faster than one numpy pass [-]


class PlanarRRRVectorEnv(BatchedMoves, VectorEnv):
    """
    ## Description

    ``num_envs`` copies of ``PlanarRRR-v0`` (``FourRRRVectorEnv``: of ``FourRRR-v0``) stepped as one
    :class:`gymnasium.vector.VectorEnv`. Sub-env i is the env ``gym.make(id, **options)`` builds,
    seeded as ``gymnasium.vector.SyncVectorEnv`` seeds it (``reset(seed=s)``: sub-env i gets ``s + i``;
    a list gives each its own), so its episodes (targets, robot, noise streams) are the same.

    With ``backend="analytic"``, the env's own simulated cell (no ``cell``, no ``instrument``) and N >= 4
    the N robots settle in one batched solve of the compliant equilibrium; every other configuration
    (the default pymunk backend: one pymunk space per robot) steps the sub-envs in turn. Either way the
    observations, flags, infos' integers and every random draw equal those of N single envs given the
    same actions; poses, rewards and the infos' floats agree to the equilibrium solver's tolerance
    (``FORWARD_TOL_MM`` = 1e-9 mm; the batched solve takes another floating-point path). A row the
    batched iteration cannot settle cleanly (a capped step, near a singularity) is solved by its
    robot's own solver. Where numba is installed (the ``fast`` extra) the batched solve runs compiled,
    the same formulas row by row (``fourrrr.robots.analytic_kernel``; ``compiled`` says whether it
    does): about twice the steps per second at N = 256, the same results. One limit: a 3RRR driven to its singularities (an ``action_scale_rad`` a
    hundred times the default) has no well-defined next assembly there, and rounding may settle a row
    on another assembly than its single env, or fail where that one settles.

    ## Spaces

    ``single_observation_space``, ``single_action_space``: the sub-env's (``Box(-1, 1, (6 + n,))`` and
    ``Box(-1, 1, (n,))``, see ``PlanarRRR-v0``); ``observation_space``, ``action_space``: their batches,
    (N, 6 + n) and (N, n), float32.

    ## Rewards, Episode End, Info

    As the sub-env's (``PlanarRRR-v0``), per row: ``rewards`` (N,) float64, ``terminations`` always False,
    ``truncations`` after ``episode_length`` steps (or ``max_episode_steps``, if fewer). ``infos``: every
    key of the sub-env's info as an array with a leading axis of N, and its ``_key`` mask (Gymnasium's
    vector info). Autoreset (``autoreset_mode``): ``NEXT_STEP`` (default; the step after a truncation
    resets that row, ignores its action and returns reward 0 with the reset's info), ``SAME_STEP``
    (the truncating step resets at once; its observation and info are in ``infos["final_obs"]`` and
    ``infos["final_info"]``) or ``DISABLED`` (``reset(options={"reset_mask": mask})`` is yours to call).

    A wrongly shaped or non-finite action raises ``InputError`` naming the row and the servo, before any
    robot moves. A move some robot cannot make raises its ``MoveError`` naming the row; with the batched
    backend every robot is then as before the step (the next ``step`` gives what it would have given),
    with the looped one the rows before it have moved and every later ``step`` demands a ``reset``.

    ## Arguments

    ```python
    import fourrrr, gymnasium as gym
    envs = gym.make_vec("FourRRR-v0", num_envs=256, vectorization_mode="vector_entry_point",
                        backend="analytic")
    ```

    - ``num_envs``: the number of robots N, 1 .. 65,536.
    - ``autoreset_mode``: see above (an ``AutoresetMode`` or its value).
    - ``max_episode_steps``: a shorter truncation than ``episode_length`` (default None; the registry's).
    - every other argument: the single env's (``robot=`` for ``PlanarRRR-v0``), given to every sub-env;
      a ``base_compensator`` file is read once. ``render_mode`` is refused: render one ``gym.make`` env.
    - ``workers`` (the entry point's, ``gym.make_vec(..., workers=W)``): step the robots in W processes
      (``fourrrr_env.sharded.ShardedVectorEnv``, the same results; pays from a few hundred robots per
      process), with ``context`` the multiprocessing start method. Default 1: this class.

    ``envs[i]`` are the sub-envs. In the batched form they draw the episodes and hold the robots, but
    the steps are the vector env's: their own step count, last move and robot pose are not kept, so
    render, pickle or inspect a ``gym.make`` env instead of them.

    ## Version History

    * v0: initial version (issue 26). Later, same results: ``workers=W`` steps the robots in W
      processes; with numba installed the batched solve runs compiled (about twice as fast at N = 256).
    """

    single_env_class: type[PlanarRRREnv] = PlanarRRREnv
    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(
        self,
        num_envs: int = 1,
        *,
        autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
        max_episode_steps: int | None = None,
        **options: Any,
    ):
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)):
            raise InputError(f"num_envs: expected an integer 1..{MAX_NUM_ENVS}, got {num_envs!r}")
        if not 1 <= num_envs <= MAX_NUM_ENVS:
            raise InputError(f"num_envs must be in 1..{MAX_NUM_ENVS}, got {num_envs}")
        try:
            self.autoreset_mode = AutoresetMode(autoreset_mode)
        except ValueError:
            modes = ", ".join(m.value for m in AUTORESET_MODES)
            raise InputError(f"autoreset_mode must be one of {modes}, got {autoreset_mode!r}") from None
        if options.get("render_mode") is not None:
            raise InputError("render_mode: the vector env does not render; render one env made by gym.make")
        options.pop("render_mode", None)
        first = self._make_env(**options)
        limit = first.episode_length
        if max_episode_steps == -1:  # gym.make's word for no time limit
            max_episode_steps = None
        if max_episode_steps is not None:
            if isinstance(max_episode_steps, bool) or not isinstance(max_episode_steps, (int, np.integer)):
                raise InputError(f"max_episode_steps: expected a positive integer, got {max_episode_steps!r}")
            if max_episode_steps < 1:
                raise InputError(f"max_episode_steps must be >= 1 (or -1: no limit), got {max_episode_steps}")
            limit = min(limit, int(max_episode_steps))
        self.limit = int(limit)  # steps per episode
        if isinstance(options.get("base_compensator"), (str, os.PathLike)):  # read the file once
            options = {**options, "base_compensator": first.base_compensator}
        self.envs: list[PlanarRRREnv] = [first] + [self._make_env(**options) for _ in range(num_envs - 1)]
        self.num_envs = int(num_envs)
        self.metadata = {**type(self).metadata, "autoreset_mode": self.autoreset_mode}
        self.render_mode = None
        self.single_observation_space = first.observation_space
        self.single_action_space = first.action_space
        self.observation_space = batch_space(first.observation_space, self.num_envs)
        self.action_space = batch_space(first.action_space, self.num_envs)
        self.robot = first.robot
        self.n_chains = first.n_chains
        self.batched = (
            first.backend == "analytic"
            and first._own_cell
            and first.instrument_view is None
            and first.drift == "none"  # a drifting robot and the observed error: the sub-envs step in turn
            and not first.observe_error
            and self.num_envs >= BATCHED_MIN_ENVS
        )
        self._batch = AnalyticBatch(first.robot, self.num_envs) if self.batched else None
        n, length = self.n_chains, first.episode_length + 1
        self._targets = np.zeros((self.num_envs, length, 3))
        self._base_cmds = np.zeros((self.num_envs, length, n))
        self._home_cmds = np.zeros((self.num_envs, n))
        self._t = np.zeros(self.num_envs, dtype=np.intp)
        self._robot_seeds = np.full(self.num_envs, -1, dtype=np.int64)
        self._autoreset = np.zeros(self.num_envs, dtype=bool)
        self._obs = np.zeros((self.num_envs, *first.observation_space.shape), dtype=np.float32)  # the last ones
        self._trackers: list[Any] = [None] * self.num_envs  # each row's tracker (batched backend)
        self._started = False
        self._failure: str | None = None

    @property
    def compiled(self) -> bool:
        """Whether the batched solve runs compiled (numba): the batch's own setting."""
        return self._batch is not None and self._batch.kernel

    def _make_env(self, **options: Any) -> PlanarRRREnv:
        return self.single_env_class(**options)

    # --- Gymnasium API ---------------------------------------------------------------------------
    def reset(
        self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[npt.NDArray[np.float32], dict[str, Any]]:
        mask = reset_mask(options, self.num_envs)
        seeds = env_seeds(seed, self.num_envs)
        if mask is None:
            rows = np.arange(self.num_envs)
        else:
            rows = np.flatnonzero(mask)
            if not self._started:
                raise gym.error.ResetNeeded("reset(options={'reset_mask': ...}) needs a full reset() first")
        for i in rows:
            if seeds[i] is not None:
                gym.Env.reset(self.envs[i], seed=seeds[i])  # seeds the sub-env's np_random, as its reset would
        if mask is None:
            self._failure = None
        obs, part = self._reset_rows(rows)
        self._obs[rows] = obs  # a masked reset returns the other rows' last observations, as SyncVectorEnv
        self._started = True
        self._autoreset[rows] = False
        return self._obs.copy(), self._infos([part])

    def step(
        self, actions: Any
    ) -> tuple[npt.NDArray[np.float32], FloatArray, npt.NDArray[np.bool_], npt.NDArray[np.bool_], dict[str, Any]]:
        resetting_now = self._autoreset if self.autoreset_mode == AutoresetMode.NEXT_STEP else None
        a = self._check_actions(actions, ignored=resetting_now)
        if self._failure is not None:
            raise gym.error.ResetNeeded(f"{self._failure}; call reset()")
        if not self._started:
            raise gym.error.ResetNeeded("call reset() before step()")
        obs = np.zeros((self.num_envs, *self.single_observation_space.shape), dtype=np.float32)
        rewards = np.zeros(self.num_envs)
        truncations = np.zeros(self.num_envs, dtype=bool)
        resetting = (
            self._autoreset.copy() if self.autoreset_mode == AutoresetMode.NEXT_STEP else np.zeros_like(self._autoreset)
        )
        if self.autoreset_mode == AutoresetMode.DISABLED and np.any(self._t >= self.limit):
            i = int(np.flatnonzero(self._t >= self.limit)[0])
            raise gym.error.ResetNeeded(
                f"env {i}: its episode is over ({self.limit} steps, truncated); reset it "
                "(reset(options={'reset_mask': mask}))"
            )
        stepping = np.flatnonzero(~resetting)
        parts: list[Part] = []
        if stepping.size:
            o, r, part = self._step_rows(stepping, a[stepping])
            obs[stepping], rewards[stepping] = o, r
            truncations[stepping] = self._t[stepping] >= self.limit
            parts.append(part)
        final: dict[str, Any] = {}
        if self.autoreset_mode == AutoresetMode.SAME_STEP and truncations.any():
            done = np.flatnonzero(truncations)
            final_obs = np.full(self.num_envs, None, dtype=object)
            for i in done:
                final_obs[i] = obs[i].copy()
            keep = np.isin(parts[0][0], done)
            final_info = self._infos([(parts[0][0][keep], {k: v[keep] for k, v in parts[0][1].items()})])
            final = {"final_obs": final_obs, "_final_obs": truncations.copy(), "final_info": final_info}
            final["_final_info"] = truncations.copy()
            resetting = truncations.copy()
        reset_rows = np.flatnonzero(resetting)
        if reset_rows.size:
            o, part = self._reset_rows(reset_rows)
            obs[reset_rows] = o
            parts.append(part)
            if self.autoreset_mode == AutoresetMode.NEXT_STEP:
                rewards[reset_rows] = 0.0
                truncations[reset_rows] = False
        self._autoreset = (
            truncations.copy() if self.autoreset_mode != AutoresetMode.SAME_STEP else np.zeros_like(truncations)
        )
        infos = {**final, **self._infos(parts)}
        self._obs = obs.copy()
        return obs, rewards, np.zeros(self.num_envs, dtype=bool), truncations, infos

    def close_extras(self, **kwargs: Any) -> None:
        for env in getattr(self, "envs", ()):  # () when the constructor refused its arguments
            env.close()

    # --- rows -------------------------------------------------------------------------------------
    def _reset_rows(self, rows: IntArray) -> tuple[npt.NDArray[np.float32], Part]:
        """Start a new episode in each of ``rows``: their observations (k, 6 + n) and reset infos."""
        if not self.batched:
            obs, part = self._looped(rows, None)
            del part[1]["_reward"]
            return obs, part
        batch = self._batch
        assert batch is not None
        nominal = self.envs[0].base_compensator is None  # nominal inverse kinematics: row by row, so all at once
        try:
            for i in rows:
                env = self.envs[i]
                env._draw_episode(commands=not nominal)
                self._targets[i] = env._targets
                if not nominal:
                    self._base_cmds[i], self._home_cmds[i] = env._base_cmds, env._home_cmd
                self._robot_seeds[i] = env._robot_seed
                self._t[i] = 0
                batch.load(int(i), env.cell.robot)  # type: ignore[union-attr]
                self._trackers[i] = env.cell.tracker  # type: ignore[union-attr]
            if nominal:
                env = self.envs[0]
                targets = self._targets[rows]
                self._base_cmds[rows] = env.base_commands(targets.reshape(-1, 3)).reshape(*targets.shape[:2], -1)
                self._home_cmds[rows] = env.base_commands(HOME_POSE)[0]
            zeros = np.zeros((rows.size, self.n_chains))
            part = self._batched_move(rows, self._home_cmds[rows], zeros, HOME_POSE[None].repeat(rows.size, 0))
        except BaseException as exc:
            self._failure = f"reset of the envs {rows.tolist()[:8]} failed ({type(exc).__name__}: {exc})"
            raise
        return self._observations(rows), part

    def _step_rows(self, rows: IntArray, actions: FloatArray) -> tuple[npt.NDArray[np.float32], FloatArray, Part]:
        """One step of ``rows`` with their clipped ``actions`` (k, n): observations, rewards, infos."""
        if not self.batched:
            obs, part = self._looped(rows, actions)
            return obs, part[1].pop("_reward"), part
        t = self._t[rows]
        correction = self.envs[0].action_scale_rad * actions
        part = self._batched_move(rows, self._base_cmds[rows, t], correction, self._targets[rows, t])
        self._t[rows] = t + 1
        part[1]["step"] = self._t[rows].astype(np.int64)
        info = part[1]
        try:
            reward = self.envs[0].reward_for(info["measured_pose"], info["target_pose"], info)
        except BaseException as exc:  # the robots have moved (their step is counted): demand a reset
            self._failure = f"the rewards of a batched move failed ({type(exc).__name__}: {exc})"
            raise
        return self._observations(rows), np.asarray(reward, dtype=np.float64), part

    def _looped(self, rows: IntArray, actions: FloatArray | None) -> tuple[npt.NDArray[np.float32], Part]:
        """Reset (``actions`` None) or step each sub-env of ``rows`` in turn; observations and infos (with
        the rewards under ``_reward``)."""
        obs, rewards, infos = [], [], []
        for j, i in enumerate(rows):
            env = self.envs[i]
            try:
                if actions is None:
                    o, info = env.reset()
                    r = 0.0
                else:
                    o, r, _, _, info = env.step(actions[j])
            except BaseException as exc:
                if j > 0 or actions is None or env._failure is not None:  # earlier rows moved: no way back
                    self._failure = f"env {i} failed ({type(exc).__name__}: {exc}) after other envs had moved"
                raise
            obs.append(o)
            rewards.append(r)
            infos.append(info)
            self._t[i] = env._t
        part = {key: np.stack([np.asarray(info[key]) for info in infos]) for key in infos[0]}
        part["_reward"] = np.asarray(rewards, dtype=np.float64)
        return np.stack(obs).astype(np.float32), (rows, part)

    def _previous_targets(self, rows: IntArray) -> FloatArray:
        """Where each of ``rows`` is (k, 3): the target before its current one, home before the first."""
        t = self._t[rows]
        return np.where((t == 0)[:, None], HOME_POSE, self._targets[rows, np.maximum(t - 1, 0)])

    def _observations(self, rows: IntArray) -> npt.NDArray[np.float32]:
        t = self._t[rows]
        return self.envs[0].spaces.normalise(
            self._targets[rows, t], self._previous_targets(rows), self._base_cmds[rows, t]
        )

    def _infos(self, parts: list[Part]) -> dict[str, Any]:
        """Gymnasium's vector info of row-wise ``parts``: each key (N, ...) with its ``_key`` mask."""
        out: dict[str, Any] = {}
        for rows, info in parts:
            for key, value in info.items():
                if key not in out:
                    dtype = np.int64 if value.dtype.kind in "iu" else value.dtype
                    out[key] = np.zeros((self.num_envs, *value.shape[1:]), dtype=dtype)
                    out[f"_{key}"] = np.zeros(self.num_envs, dtype=bool)
                out[key][rows] = value
                out[f"_{key}"][rows] = True
        return out

    # --- input ------------------------------------------------------------------------------------
    def _check_actions(self, actions: Any, ignored: npt.NDArray[np.bool_] | None = None) -> FloatArray:
        return check_actions(actions, (self.num_envs, self.n_chains), ignored)


class FourRRRVectorEnv(PlanarRRRVectorEnv):
    __doc__ = PlanarRRRVectorEnv.__doc__
    single_env_class = FourRRREnv
