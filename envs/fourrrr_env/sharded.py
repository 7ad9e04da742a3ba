"""The vector envs on several cores: ``gym.make_vec(id, num_envs=N, workers=W)`` splits the N robots
into W contiguous shards, each a :class:`fourrrr_env.vector.PlanarRRRVectorEnv` in its own process.

The vector env's batched step is numpy-bound on one core (its arrays are a few hundred robots by a
few chains, so the interpreter's per-operation cost, not arithmetic, sets its rate); a second core
does not speed one numpy pass up, a second process stepping the other half of the robots does. Each
shard is seeded, steps and resets its rows exactly as the rows of one vector env of N robots would
be: row i of shard s is row ``lo_s + i`` of the whole, and gets the seed ``seed + lo_s + i``.

``workers=1`` (the default) is the one-process vector env itself; this module is then not involved
beyond the entry point (:func:`four_rrr_vector`, :func:`planar_rrr_vector`).
"""

from __future__ import annotations

import multiprocessing as mp
import pickle
import re
from multiprocessing.connection import Connection
from typing import Any

import gymnasium as gym
import numpy as np
import numpy.typing as npt
from gymnasium.vector import VectorEnv
from gymnasium.vector.utils import batch_space

from fourrrr.errors import InputError
from fourrrr_env.vector import FourRRRVectorEnv, PlanarRRRVectorEnv
from fourrrr_env.vector_args import MAX_NUM_ENVS, AutoresetMode, check_actions, env_seeds, reset_mask

START_TIMEOUT_S = 120.0  # a worker's import and build of its envs [s]; far above the ~2 s it takes
CLOSE_TIMEOUT_S = 10.0  # a worker's close before it is terminated [s]
_CLASSES = {"FourRRRVectorEnv": FourRRRVectorEnv, "PlanarRRRVectorEnv": PlanarRRRVectorEnv}


def four_rrr_vector(num_envs: int = 1, *, workers: int = 1, context: str | None = None, **options: Any) -> VectorEnv:
    """``FourRRR-v0``'s vector entry point: one process (``workers=1``) or ``workers`` shards started
    by the multiprocessing ``context`` (default: the platform's, as ``AsyncVectorEnv``)."""
    return _make(FourRRRVectorEnv, num_envs, workers, context, options)


def planar_rrr_vector(num_envs: int = 1, *, workers: int = 1, context: str | None = None, **options: Any) -> VectorEnv:
    """``PlanarRRR-v0``'s vector entry point: one process (``workers=1``) or ``workers`` shards."""
    return _make(PlanarRRRVectorEnv, num_envs, workers, context, options)


def _make(
    cls: type[PlanarRRRVectorEnv], num_envs: int, workers: int, context: str | None, options: dict[str, Any]
) -> VectorEnv:
    if isinstance(workers, bool) or not isinstance(workers, (int, np.integer)):
        raise InputError(f"workers: expected an integer >= 1, got {workers!r}")
    if workers < 1:
        raise InputError(f"workers must be >= 1, got {workers}")
    if context is not None and context not in mp.get_all_start_methods():
        raise InputError(f"context must be one of {', '.join(mp.get_all_start_methods())}, got {context!r}")
    if workers == 1:
        return cls(num_envs, **options)
    if isinstance(num_envs, (int, np.integer)) and not isinstance(num_envs, bool) and 1 <= num_envs < workers:
        raise InputError(
            f"workers must be <= num_envs ({num_envs}): each worker steps at least one robot, got {workers}"
        )
    return ShardedVectorEnv(cls, num_envs, int(workers), context=context, **options)


class ShardedVectorEnv(VectorEnv):
    """``num_envs`` robots of one vector env, stepped by ``workers`` processes (see the module).

    Observations, rewards, flags and infos are those of one :class:`PlanarRRRVectorEnv` of
    ``num_envs`` robots given the same seeds and actions (its docstring: spaces, rewards, autoreset,
    infos), to the equilibrium solver's tolerance, since a robot's arithmetic does not depend on its
    neighbours. The differences:

    - ``envs``, the sub-envs, are in the workers and not reachable from here.
    - A move some robot cannot make raises its error (its message names the worker's rows) after the
      other workers' robots have moved: every later ``step`` then demands a ``reset``.
    - ``context="spawn"`` or ``"forkserver"`` (a parent that runs torch on threads may prefer them to
      the platform's ``fork``) need every option picklable (give a base compensator as its file) and
      the script's ``if __name__ == "__main__":`` guard, as any multiprocessing program.
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(
        self, cls: type[PlanarRRRVectorEnv], num_envs: int, workers: int, *, context: str | None = None, **options: Any
    ):
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)):
            raise InputError(f"num_envs: expected an integer 1..{MAX_NUM_ENVS}, got {num_envs!r}")
        if not 1 <= num_envs <= MAX_NUM_ENVS:
            raise InputError(f"num_envs must be in 1..{MAX_NUM_ENVS}, got {num_envs}")
        if options.get("render_mode") is not None:
            raise InputError("render_mode: the vector env does not render; render one env made by gym.make")
        ctx = mp.get_context(context)
        if ctx.get_start_method() != "fork":
            try:
                pickle.dumps(options)
            except Exception as exc:
                raise InputError(
                    f"workers={workers}: every option goes to a worker process and must be picklable ({exc}); "
                    "give base_compensator as its file"
                ) from None
        self.num_envs, self.workers = int(num_envs), workers
        edges = np.linspace(0, self.num_envs, workers + 1).round().astype(int)
        self._slices = [slice(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:], strict=True)]
        self._sizes = [s.stop - s.start for s in self._slices]
        self._conns: list[Connection] = []
        self._procs: list[Any] = []
        self.closed = False
        try:
            for k, sl in enumerate(self._slices):
                parent, child = ctx.Pipe()
                proc = ctx.Process(
                    target=_serve, args=(child, cls.__name__, self._sizes[k], sl.start, options), daemon=True
                )
                proc.start()
                child.close()
                self._conns.append(parent)
                self._procs.append(proc)
            facts = [self._receive(k, START_TIMEOUT_S) for k in range(workers)]
        except BaseException:
            self.close()
            raise
        first = facts[0]
        self.single_observation_space, self.single_action_space = first["obs_space"], first["action_space"]
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.autoreset_mode = AutoresetMode(first["autoreset_mode"])
        self.metadata = {**type(self).metadata, "autoreset_mode": self.autoreset_mode}
        self.render_mode = None
        self.n_chains, self.limit = first["n_chains"], first["limit"]
        self.batched = all(f["batched"] for f in facts)
        self.compiled = all(f["compiled"] for f in facts)  # every worker's batched solve runs compiled (numba)
        self._obs = np.zeros((self.num_envs, *self.single_observation_space.shape), dtype=np.float32)
        self._autoreset = np.zeros(self.num_envs, dtype=bool)
        self._started = False
        self._failure: str | None = None

    # --- Gymnasium API ---------------------------------------------------------------------------
    def reset(
        self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[npt.NDArray[np.float32], dict[str, Any]]:
        self._check_open()
        mask = reset_mask(options, self.num_envs)
        seeds = env_seeds(seed, self.num_envs)
        if mask is not None:
            if not self._started:
                raise gym.error.ResetNeeded("reset(options={'reset_mask': ...}) needs a full reset() first")
        sent = []
        for k, sl in enumerate(self._slices):
            if mask is not None and not mask[sl].any():
                continue
            sub = None if mask is None else {"reset_mask": mask[sl].copy()}
            self._conns[k].send(("reset", (seeds[sl], sub)))
            sent.append(k)
        results = self._gather(sent, "reset")
        parts: list[dict[str, Any] | None] = [None] * self.workers
        for k, (obs, info) in zip(sent, results, strict=True):
            self._obs[self._slices[k]] = obs
            parts[k] = info
            self._autoreset[self._slices[k]] = False
        if mask is None:
            self._failure = None
        self._started = True
        return self._obs.copy(), _merge(parts, self._sizes)

    def step(
        self, actions: Any
    ) -> tuple[
        npt.NDArray[np.float32], npt.NDArray[np.float64], npt.NDArray[np.bool_], npt.NDArray[np.bool_], dict[str, Any]
    ]:
        self._check_open()
        ignored = self._autoreset if self.autoreset_mode == AutoresetMode.NEXT_STEP else None
        a = check_actions(actions, (self.num_envs, self.n_chains), ignored)
        if self._failure is not None:
            raise gym.error.ResetNeeded(f"{self._failure}; call reset()")
        if not self._started:
            raise gym.error.ResetNeeded("call reset() before step()")
        for k, sl in enumerate(self._slices):
            self._conns[k].send(("step", a[sl]))
        results = self._gather(list(range(self.workers)), "step")
        obs = np.concatenate([r[0] for r in results])
        rewards = np.concatenate([r[1] for r in results])
        terminations = np.concatenate([r[2] for r in results])
        truncations = np.concatenate([r[3] for r in results])
        infos = _merge([r[4] for r in results], self._sizes)
        self._obs = obs.copy()
        self._autoreset = truncations.copy() if self.autoreset_mode == AutoresetMode.NEXT_STEP else self._autoreset
        return obs, rewards, terminations, truncations, infos

    def close_extras(self, **kwargs: Any) -> None:
        for conn in getattr(self, "_conns", ()):
            try:
                conn.send(("close", None))
            except (OSError, ValueError):
                pass
        for conn, proc in zip(getattr(self, "_conns", ()), getattr(self, "_procs", ()), strict=False):
            proc.join(CLOSE_TIMEOUT_S)
            if proc.is_alive():
                proc.terminate()
                proc.join(CLOSE_TIMEOUT_S)
            conn.close()

    # --- workers ----------------------------------------------------------------------------------
    def _check_open(self) -> None:
        if self.closed:
            raise gym.error.ClosedEnvironmentError(
                f"this vector env is closed (its {self.workers} workers have ended); make a new one"
            )

    def _receive(self, k: int, timeout: float | None = None) -> Any:
        conn = self._conns[k]
        if timeout is not None and not conn.poll(timeout):
            raise RuntimeError(f"{self._worker(k)} did not answer in {timeout:.0f} s")
        try:
            status, value = conn.recv()
        except EOFError:
            raise RuntimeError(f"{self._worker(k)} ended without an answer") from None
        if status == "error":
            raise _rebuilt(value, self._worker(k))
        return value

    def _gather(self, workers: list[int], what: str) -> list[Any]:
        """Every answer of ``workers`` (all are read, so none is left in a pipe); the first error raised
        after marking the env failed, since the other workers' robots have moved."""
        out, error = [], None
        for k in workers:
            try:
                out.append(self._receive(k))
            except BaseException as exc:
                error = error or exc
        if error is not None:
            self._failure = f"a worker's {what} failed ({type(error).__name__}: {error}); the others went on"
            raise error
        return out

    def _worker(self, k: int) -> str:
        """How messages name worker ``k``: "worker 1 (envs 4..7)"."""
        sl = self._slices[k]
        return f"worker {k} (envs {sl.start}..{sl.stop - 1})"


def _serve(conn: Connection, cls_name: str, num_envs: int, offset: int, options: dict[str, Any]) -> None:
    """A worker: build the shard's vector env, then answer reset / step / close until closed."""
    try:
        env = _CLASSES[cls_name](num_envs, **options)
        conn.send(
            (
                "ok",
                {
                    "obs_space": env.single_observation_space,
                    "action_space": env.single_action_space,
                    "autoreset_mode": env.autoreset_mode.value,
                    "n_chains": env.n_chains,
                    "limit": env.limit,
                    "batched": bool(env.batched),
                    "compiled": bool(env.compiled),
                },
            )
        )
    except BaseException as exc:
        conn.send(("error", _portable(exc, offset)))
        return
    while True:
        try:
            cmd, arg = conn.recv()
        except (EOFError, KeyboardInterrupt):  # the parent is gone
            env.close()
            return
        if cmd == "close":
            env.close()
            return
        try:
            out = env.reset(seed=arg[0], options=arg[1]) if cmd == "reset" else env.step(arg)
        except BaseException as exc:
            conn.send(("error", _portable(exc, offset)))
        else:
            conn.send(("ok", out))


def _portable(exc: BaseException, offset: int) -> BaseException | tuple[str, str]:
    """The exception to send, its row numbers (message, ``index``) made the whole env's; (class name,
    message) where it does not pickle."""
    text = re.sub(r"\b(env|robot|row) (\d+)\b", lambda m: f"{m[1]} {int(m[2]) + offset}", str(exc))
    try:
        exc.args = (text, *exc.args[1:])
        if isinstance(getattr(exc, "index", None), int):
            exc.index += offset  # type: ignore[attr-defined]
        pickle.dumps(exc)
        return exc
    except Exception:
        return type(exc).__qualname__, text


def _rebuilt(value: BaseException | tuple[str, str], where: str) -> BaseException:
    """The worker's exception, its message prefixed by ``where`` (RuntimeError where it did not pickle)."""
    if isinstance(value, BaseException):
        value.args = (f"{where}: {value.args[0] if value.args else ''}", *value.args[1:])
        return value
    name, text = value
    return RuntimeError(f"{where}: {name}: {text}")


def _merge(parts: list[dict[str, Any] | None], sizes: list[int]) -> dict[str, Any]:
    """Gymnasium vector infos of consecutive shards as one: each key's arrays end to end, a shard that
    lacks the key (not reset, no final info) filled with zeros (or None) and a False mask."""
    keys: list[str] = []
    for part in parts:
        for key in part or {}:
            if key not in keys:
                keys.append(key)
    out: dict[str, Any] = {}
    for key in keys:
        values = [None if part is None else part.get(key) for part in parts]
        ref = next(v for v in values if v is not None)
        if isinstance(ref, dict):
            out[key] = _merge([v if isinstance(v, dict) else None for v in values], sizes)
            continue
        ref = np.asarray(ref)
        filled = []
        for value, size in zip(values, sizes, strict=True):
            if value is not None:
                filled.append(np.asarray(value))
            elif ref.dtype == object:
                filled.append(np.full((size, *ref.shape[1:]), None, dtype=object))
            else:
                filled.append(np.zeros((size, *ref.shape[1:]), dtype=ref.dtype))
        out[key] = np.concatenate(filled)
    return out
