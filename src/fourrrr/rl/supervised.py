"""The equal-budget supervised baseline of the RL benchmark (issue 26): what a plain regression buys
with the measurements a policy would train on.

For a task and a budget of m measurements: drive the task's env with zero corrections on the base
compensator (:func:`collect`: every step, and every episode's home move, is one measurement), fit an
MLP of the measured pose error on the observation (:func:`fit_error_model`), and command the base at
``target - predicted error`` (:class:`SupervisedCompensator`). Its inputs (:data:`INPUTS`):

- ``static``: the target alone, a compensator of the target as every calibration is;
- ``history``: the target and the previous target, what the policy observes beside the base
  commands: it can learn what the approach direction does;
- ``feedback`` (a task that observes the last reading, ``observe_error``): the target, the previous
  target and the last measured error: it can follow a drifting robot, move by move.

The fit holds out a fifth of the rows, stops when that fifth stops improving, and falls back to the
base (a zero correction) where the fit does not beat it there: the baseline is never worse than its
base on data it has not seen.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from fourrrr.compensation.base import command_in_order
from fourrrr.errors import InputError
from fourrrr.model.description import RobotDescription
from fourrrr.rl.spaces import FEEDBACK_SLOTS, HOME_POSE, feedback_slots, spaces_of

__all__ = ["INPUTS", "Moves", "SupervisedCompensator", "collect", "collect_moves", "fit_error_model", "input_columns"]

FloatArray = npt.NDArray[np.float64]

#: The variants: name -> whether it reads the last measured error; it reads the target (static) and the
#: previous target (history, feedback) too: observation slots 0-2, 0-5, 0-5 and the error's.
INPUTS = {"static": False, "history": False, "feedback": True}
POSE_SLOTS = {"static": 3, "history": 6, "feedback": 6}  # pose slots of the observation each reads [-]


def input_columns(variant: str, n_chains: int) -> npt.NDArray[np.intp]:
    """The observation slots variant ``variant`` reads, of an env of ``n_chains`` chains."""
    cols = list(range(POSE_SLOTS[variant]))
    if INPUTS[variant]:
        first = 6 + n_chains  # after the poses and the base commands
        cols += list(range(first, first + FEEDBACK_SLOTS))
    return np.array(cols, dtype=np.intp)


COLLECT_ENVS = 64  # robots measured at once while collecting [-]
HIDDEN_UNITS = 64  # width of the two hidden layers [-]
LEARNING_RATE = 3e-3  # Adam [-]
BATCH_ROWS = 256  # minibatch [rows]
VALIDATION_FRACTION = 0.2  # rows held out to stop the fit and to test it against the base [-]
PATIENCE_EPOCHS = 25  # epochs without a better validation loss before the fit stops [-]
MAX_EPOCHS = 400  # [-]
MAX_UPDATES = 20_000  # Adam steps at most, whatever the budget [-]
ERROR_UNIT_UM = 1e3  # the fit's unit: errors in µm, phi as its arc on the platform radius [µm/mm]


@dataclass
class Moves:
    """What :func:`collect_moves` measured: per target move (k rows, in the order they were made) the
    observation (k, 6 + n [+ 3]), the measured error (k, 3) [mm, mm, rad], the target and the previous
    target (k, 3) [mm, mm, rad] and which of the robots moved (k,) [-]; and the measurements spent (home
    moves included)."""

    obs: FloatArray
    err: FloatArray
    target: FloatArray
    previous: FloatArray
    robot_index: npt.NDArray[np.intp]
    spent: int

    def first(self, k: int, spent: int) -> Moves:
        """The first ``k`` moves, which the first ``spent`` measurements made."""
        cut = slice(0, k)
        return Moves(self.obs[cut], self.err[cut], self.target[cut], self.previous[cut], self.robot_index[cut], spent)


def collect_moves(
    env_id: str, measurements: int, seed: int, *, base: Any, num_envs: int = COLLECT_ENVS, **env_options: Any
) -> Moves:
    """Spend ``measurements`` measurements in ``env_id``'s vector env (seeded ``seed``, ``num_envs``
    robots, zero corrections, ``env_options`` beside ``base_compensator=base``). An episode's home move
    is a measurement too (the RL budget counts it): it is spent but not a row. One robot's rows, in
    order, are its moves in time (its drift goes on through them)."""
    import gymnasium as gym

    import fourrrr  # noqa: F401  (registers the envs)

    if measurements < 1:
        raise InputError(f"measurements must be >= 1, got {measurements}")
    envs = gym.make_vec(
        env_id,
        num_envs=min(num_envs, measurements),
        vectorization_mode="vector_entry_point",
        base_compensator=base,
        **env_options,
    )
    try:
        obs, _ = envs.reset(seed=seed)
        spent = envs.num_envs  # the first home moves
        xs, ys, ts, ps, ids = [], [], [], [], []
        zeros = np.zeros(np.shape(envs.action_space.sample()), dtype=np.float32)
        while spent < measurements:
            nxt, _, _, _, info = envs.step(zeros)
            moved = info["step"] > 0  # a NEXT_STEP autoreset row measured its home move, not a target
            take = np.flatnonzero(moved)[: measurements - spent]
            spent += int((~moved).sum()) + take.size
            err = np.column_stack(
                [info["measured_error_x_mm"], info["measured_error_y_mm"], np.radians(info["measured_error_phi_deg"])]
            )
            xs.append(obs[take])
            ys.append(err[take])
            ts.append(np.asarray(info["target_pose"], dtype=np.float64)[take])
            ps.append(np.asarray(info["previous_target_pose"], dtype=np.float64)[take])
            ids.append(take)
            obs = nxt
    finally:
        envs.close()
    if not xs:
        none = np.empty((0, 3))
        return Moves(np.empty((0, np.shape(obs)[-1])), none, none, none, np.empty(0, np.intp), spent)
    cat = np.concatenate
    return Moves(cat(xs).astype(np.float64), cat(ys), cat(ts), cat(ps), cat(ids), spent)


def collect(
    env_id: str, measurements: int, seed: int, *, base: Any, **env_options: Any
) -> tuple[FloatArray, FloatArray, int]:
    """:func:`collect_moves` with ``COLLECT_ENVS`` robots: (observations (k, 6 + n), measured errors
    (k, 3) [mm, mm, rad], measurements spent), k the target moves among them."""
    moves = collect_moves(env_id, measurements, seed, base=base, **env_options)
    return moves.obs, moves.err, moves.spent


def _scale(robot: RobotDescription) -> FloatArray:
    return np.array([ERROR_UNIT_UM, ERROR_UNIT_UM, ERROR_UNIT_UM * robot.orientation_arc_mm_per_rad])


@dataclass
class FitReport:
    """How a fit went: validation RMS of the fit and of the base (zero correction), weighted [µm],
    epochs run, and whether the base was kept."""

    fit_um: float
    base_um: float
    epochs: int
    fell_back: bool


def fit_error_model(
    obs: FloatArray, err: FloatArray, variant: str, seed: int, robot: RobotDescription
) -> tuple[Any, FitReport]:
    """An MLP (inputs -> 64 -> 64 -> 3, tanh, float64) of the measured error ``err`` (k, 3) [mm, mm,
    rad] on the observation slots of ``variant`` (:func:`input_columns`) of ``obs`` (k, 6 + n [+ 3]);
    seeded, one thread.

    Minibatch Adam on four fifths of the rows, stopped when the held-out fifth has not improved for
    ``PATIENCE_EPOCHS``; the best epoch's weights are kept. The last layer starts at zero (the base).
    Returns (the net, or None where it does not beat a zero correction on the held-out rows; its report).
    """
    import torch

    from fourrrr.determinism import one_thread

    if len(obs) < 5:
        raise InputError(f"a fit needs at least 5 measured moves, got {len(obs)}")
    cols = input_columns(variant, robot.n_chains)
    if obs.shape[1] <= cols[-1]:
        raise InputError(f"variant {variant!r} reads the last measured error: the env must observe it (observe_error)")
    with one_thread():  # a 64-unit net: one thread is fastest, and bit-identical on any machine
        torch.manual_seed(seed)
        return _fit(torch, obs[:, cols], err * _scale(robot), seed)


def _fit(torch: Any, x_np: FloatArray, y_np: FloatArray, seed: int) -> tuple[Any, FitReport]:
    rng = np.random.default_rng([seed, 26])
    order = rng.permutation(len(x_np))
    n_val = max(1, int(round(VALIDATION_FRACTION * len(x_np))))
    val, train = order[:n_val], order[n_val:]
    x, y = torch.as_tensor(x_np, dtype=torch.float64), torch.as_tensor(y_np, dtype=torch.float64)
    net = torch.nn.Sequential(
        torch.nn.Linear(x.shape[1], HIDDEN_UNITS),
        torch.nn.Tanh(),
        torch.nn.Linear(HIDDEN_UNITS, HIDDEN_UNITS),
        torch.nn.Tanh(),
        torch.nn.Linear(HIDDEN_UNITS, 3),
    ).double()
    torch.nn.init.zeros_(net[-1].weight)  # starts as the base: a zero predicted error
    torch.nn.init.zeros_(net[-1].bias)
    opt = torch.optim.Adam(net.parameters(), LEARNING_RATE)
    xv, yv = x[val], y[val]
    base_mse = float((yv**2).sum(dim=1).mean())
    best, best_state, stale, updates, epochs = np.inf, None, 0, 0, 0
    while epochs < MAX_EPOCHS:
        epochs += 1
        perm = train[rng.permutation(len(train))]
        for start in range(0, len(perm), BATCH_ROWS):
            idx = perm[start : start + BATCH_ROWS]
            opt.zero_grad()
            loss = ((net(x[idx]) - y[idx]) ** 2).sum(dim=1).mean()
            loss.backward()
            opt.step()
            updates += 1
        with torch.no_grad():
            mse = float(((net(xv) - yv) ** 2).sum(dim=1).mean())
        if mse < best:
            best, stale = mse, 0
            best_state = {k: v.clone() for k, v in net.state_dict().items()}
        else:
            stale += 1
        if stale >= PATIENCE_EPOCHS or updates >= MAX_UPDATES:
            break
    assert best_state is not None
    net.load_state_dict(best_state)
    keep = best < base_mse
    report = FitReport(fit_um=float(np.sqrt(best)), base_um=float(np.sqrt(base_mse)), epochs=epochs, fell_back=not keep)
    return (net if keep else None), report


class SupervisedCompensator:
    """The base compensator at ``target - predicted error`` (kind ``"supervised-reference"``).

    The error: the net of :func:`fit_error_model` (None: zero, the base itself) on the observation
    slots of ``variant``. Rows are a sequence of moves, as for the RL policy: row i's previous target
    is row i-1 (home for row 0). The ``feedback`` variant reads the last measured error, so it commands
    one move at a time (``needs_feedback``, :meth:`command_next`), as the RL policy of such a task does.
    """

    kind = "supervised-reference"

    def __init__(self, base: Any, net: Any, variant: str, robot: RobotDescription):
        if variant not in INPUTS:
            raise InputError(f"variant must be one of {', '.join(INPUTS)}, got {variant!r}")
        self.base, self.net, self.variant, self.robot = base, net, variant, robot
        self.needs_feedback = INPUTS[variant]
        self._spaces = spaces_of(robot)

    def _predicted(self, seq: FloatArray, prev: FloatArray, last_error_mm: FloatArray | None) -> FloatArray:
        if self.net is None:
            return np.zeros_like(seq)
        import torch

        # the command slots are not read: zeros stand for them
        obs = self._spaces.normalise(seq, prev, np.zeros((len(seq), self.robot.n_chains)))[
            :, : POSE_SLOTS[self.variant]
        ]
        if last_error_mm is not None:
            obs = np.concatenate([obs, feedback_slots(last_error_mm)], axis=1)
        with torch.no_grad():
            out = self.net(torch.as_tensor(obs, dtype=torch.float64)).numpy()
        return out / _scale(self.robot)

    def predicted_error(self, targets: FloatArray) -> FloatArray:
        """The predicted error (m, 3) [mm, mm, rad] of the moves to ``targets`` (m, 3), in order."""
        if self.needs_feedback:
            raise InputError("the feedback variant reads the last measured error: command_next, one move at a time")
        seq = np.asarray(targets, dtype=np.float64).reshape(-1, 3)
        return self._predicted(seq, np.vstack([HOME_POSE.reshape(1, 3), seq[:-1]]), None)

    def command(self, target_poses: npt.ArrayLike) -> FloatArray:
        seq = np.asarray(target_poses, dtype=np.float64).reshape(-1, 3)
        return command_in_order(self.base, seq - self.predicted_error(seq))

    def command_next(
        self, target_pose: npt.ArrayLike, previous_pose: npt.ArrayLike, last_error_mm: npt.ArrayLike
    ) -> FloatArray:
        """One move's command (n,) [rad] to ``target_pose`` (3,) from ``previous_pose`` (3,), the last
        reading ``last_error_mm`` (3,) (δx, δy, r δφ) [mm] (as :meth:`RLCompensator.command_next`)."""
        t = np.asarray(target_pose, dtype=np.float64).reshape(1, 3)
        prev = np.asarray(previous_pose, dtype=np.float64).reshape(1, 3)
        err = np.asarray(last_error_mm, dtype=np.float64).reshape(1, FEEDBACK_SLOTS)
        pred = self._predicted(t, prev, err if self.needs_feedback else None)
        return np.asarray(self.base.command(t - pred), dtype=np.float64).reshape(-1)
