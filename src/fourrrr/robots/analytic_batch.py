"""Many analytic robots of one description moved as one batch (the vector env's robots).

:class:`AnalyticBatch` holds N rows, each an :class:`fourrrr.robots.analytic.AnalyticRobot` (its true
geometry, non-geometric errors, servo stiffness and noise stream), and moves any subset of them in
one numpy pass: the rest angles (encoder quantisation, transmission error, servo scatter drawn from
each row's own stream, in the order the robot draws them), the compliant equilibrium by batched
Gauss-Newton with per-row chain constants, the servo torques and the clearance side switch. Each
row's result is the one its robot's ``move`` gives, to the equilibrium solver's tolerance
(``FORWARD_TOL_MM``): the noise draws are the same numbers, only the floating-point path of the
solve differs. A row the batched iteration does not settle quickly (near the reach limit, far from
its start) is solved by the robot's own scalar path, so every row gets what ``forward`` gives it.

Where numba is installed the equilibrium runs compiled, row by row (:mod:`fourrrr.robots.analytic_kernel`,
the same formulas; ~2x the vector env's steps at 256 robots); ``kernel=False`` keeps the numpy path.

A move in which any row fails (out of reach) raises :class:`UnreachableMoveError` naming the row
and leaves every row as it was, noise streams included, as one robot's failed move does.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from typing import Any

import numpy as np
import numpy.typing as npt

from fourrrr.errors import InputError, UnreachableMoveError
from fourrrr.model import WorkspaceError, forward
from fourrrr.model.description import RobotDescription
from fourrrr.model.forward import FORWARD_TOL_MM, STEP_CAP_MM, STEP_CAP_RAD, linear_start
from fourrrr.model.geometry import I_DL2, PARAMS_PER_CHAIN, Geometry
from fourrrr.robots.analytic import CLEARANCE_FLOAT_FORCE, AnalyticRobot
from fourrrr.robots.analytic_kernel import kernel_available, settle_rows
from fourrrr.robots.batch_terms import BatchRows, row_sum, wrap_near

FloatArray = npt.NDArray[np.float64]

BATCH_ITERATIONS = 12  # Gauss-Newton iterations before a row goes to the scalar solver (as forward's fast path)
ILL_CONDITIONED = 1e-9  # det(JᵀWJ) / (its trace / 3)³ below this: the scalar solver decides [-]
CLEARANCE_PASSES = 4  # side switches settle in 1-2 passes; the robot allows 4 (AnalyticRobot.move)


class AnalyticBatch:
    """``num`` analytic robots of ``robot`` stepped together; row i is loaded from a robot by :meth:`load`.

    The state of a row (pose (3,) [mm, mm, rad], servo torques (n,) [kg·mm²/s²], pin sides (n,)) lives
    here, not in the loaded robot object, whose noise stream (its ``numpy`` Generator) the row draws from.
    """

    def __init__(self, robot: RobotDescription, num: int, kernel: bool | None = None):
        if num < 1:
            raise InputError(f"num: at least one robot, got {num}")
        available = kernel_available() if kernel is None or kernel else False
        if kernel and not available:
            raise InputError("kernel: the compiled equilibrium needs numba (pip install 'fourrrr[fast]')")
        #: whether the equilibrium runs compiled (numba; default: where it imports) or in numpy
        self.kernel = available if kernel is None else bool(kernel)
        self.robot = robot
        self.num = int(num)
        n = robot.n_chains
        self.n_chains = n
        self._nominal = Geometry.nominal(robot)  # the linear start's Jacobian
        shape = (self.num, n)
        # base x, y, L1, L3, cos and sin of beta of every row, one block (6, num, n): the kernel takes it whole
        self._chain = np.zeros((6, *shape))
        self._ox, self._oy, self._l1, self._l3 = self._chain[0], self._chain[1], self._chain[2], self._chain[3]
        self._dl2, self._dalpha, self._kabs = (np.zeros(shape) for _ in range(3))
        # the description's, the same for every row (n,): they broadcast against the rows' (k, n)
        self._l2_nominal = np.asarray(robot.L2, dtype=np.float64)
        self._md = np.asarray(robot.mode, dtype=np.float64)  # working mode of each chain (mode +1)
        self._ref = np.asarray(robot.home_alpha(1), dtype=np.float64)  # the angles' unwrapping centre
        self._w = robot.stiffness / robot.stiffness.mean()  # forward's servo weights
        unit = np.full(n, float(np.all(self._w == 1.0)))  # equal servo stiffnesses: the weights drop out
        self._description = np.stack([self._md, self._ref, self._w, unit, self._l2_nominal])  # the kernel's (5, n)
        self._limits = np.array(
            [
                robot.orientation_arc_mm_per_rad,
                FORWARD_TOL_MM,
                STEP_CAP_MM,
                STEP_CAP_RAD,
                ILL_CONDITIONED,
                CLEARANCE_FLOAT_FORCE,
            ]
        )
        self._clearance = np.zeros(self.num)  # effective radial clearance [mm]
        self._quantum = np.zeros(self.num)  # encoder count [rad]; 0: not quantised
        self._trans_amp = np.zeros((self.num, n, 0))
        self._trans_phase = np.zeros((self.num, n, 0))
        self._trans_k = np.zeros(self.num)  # 2π / period [1/rad]
        self._draws = np.zeros(self.num, dtype=bool)  # whether the row draws servo noise
        self._backlash = np.zeros(shape)  # each servo's dead band [rad] (0 where none acts)
        self._last_held = np.zeros(shape)  # the held command of each row's last move [rad]
        self._moved = np.zeros(self.num, dtype=bool)  # whether the row has moved since load (else centred)
        self._direction = np.zeros(shape)  # each joint's last direction of motion: +1, -1, 0
        self._sigma = np.zeros(self.num)
        self._slip_prob = np.zeros(self.num)
        self._slip = np.zeros(self.num)
        self._rngs: list[np.random.Generator] = [np.random.default_rng(0)] * self.num  # placeholders until load
        self._loaded = np.zeros(self.num, dtype=bool)
        self._start_states: list[Mapping[str, Any]] = [{}] * self.num  # each stream's state at load
        self._moves = np.zeros(self.num, dtype=np.int64)  # moves that drew noise since load
        self._robots: list[AnalyticRobot | None] = [None] * self.num
        self.pose = np.zeros((self.num, 3))
        self.torque = np.zeros(shape)
        self.side = np.zeros(shape)

    def load(self, i: int, robot: AnalyticRobot) -> None:
        """Row ``i`` becomes ``robot`` as it stands after ``reseed``: its constants, its noise stream, home state."""
        g, ng = robot.geometry, robot.nongeometric
        if g.robot != self.robot:
            raise InputError(f"row {i}: a robot of {g.robot.name}, the batch's is {self.robot.name}")
        n = self.n_chains
        self._robots[i] = robot
        self._rngs[i] = robot._rng
        self._start_states[i] = robot._rng.bit_generator.state
        self._moves[i] = 0
        self._loaded[i] = True
        self._ox[i], self._oy[i] = g.base[:, 0], g.base[:, 1]
        self._l1[i], self._l3[i] = g.L1, g.L3
        self._chain[4, i], self._chain[5, i] = np.cos(g.beta), np.sin(g.beta)
        self._dl2[i] = g.errors[I_DL2::PARAMS_PER_CHAIN]
        self._dalpha[i] = g.dalpha
        self._kabs[i] = robot.stiffness * g.stiffness
        self._clearance[i] = ng.effective_clearance_mm
        self._quantum[i] = ng.encoder_quantum_rad if ng.encoder_on else 0.0
        amp = ng.transmission_amp_rad if ng.transmission_on else np.zeros((0, 0))
        self._trans_amp[i], self._trans_phase[i], self._trans_k[i] = 0.0, 0.0, 0.0
        if amp.size:
            h = amp.shape[1]
            if h > self._trans_amp.shape[2]:  # pad every row to the most harmonics (zero amplitude adds nothing)
                pad = ((0, 0), (0, 0), (0, h - self._trans_amp.shape[2]))
                self._trans_amp, self._trans_phase = np.pad(self._trans_amp, pad), np.pad(self._trans_phase, pad)
            self._trans_amp[i, :, :h], self._trans_phase[i, :, :h] = amp, ng._phase
            self._trans_k[i] = 2 * np.pi / ng.transmission_period_rad
        self._backlash[i] = ng.backlash_rad if ng.has_backlash else 0.0
        self._moved[i], self._direction[i] = False, 0.0
        self._draws[i] = ng.noise_on and not (ng.servo_noise_rad == 0.0 and ng.servo_slip_prob == 0.0)
        self._sigma[i], self._slip_prob[i], self._slip[i] = ng.servo_noise_rad, ng.servo_slip_prob, ng.servo_slip_rad
        self.pose[i], self.torque[i], self.side[i] = 0.0, np.zeros(n), np.zeros(n)

    # --- one batched move ---------------------------------------------------------------------------
    def move(self, rows: npt.NDArray[np.intp], alpha_cmd: FloatArray, guess: FloatArray | None = None) -> FloatArray:
        """Settle the robots ``rows`` (k,) at encoder angles ``alpha_cmd`` (k, n) [rad]; their poses (k, 3).

        guess: where the poses are expected (k, 3) [mm, mm, rad], e.g. the targets the commands were
        made for: the solver's first iterate for n >= 4 chains (default: the robot's own, the nominal
        home Jacobian's linear guess). The equilibrium is unique there, so the guess changes the
        iterations, not the pose; a 3RRR always starts from its previous pose (its assembly).

        Raises :class:`UnreachableMoveError` (its message names the row) and changes nothing when any
        row cannot reach its command.
        """
        rows = np.asarray(rows, dtype=np.intp)
        if rows.size == 0:
            return np.zeros((0, 3))
        if not self._loaded[rows].all():
            raise InputError(f"move: row {int(rows[~self._loaded[rows]][0])} was never loaded with a robot")
        try:
            rest, held, direction = self._rest_angles(rows, alpha_cmd)
            side = self.side[rows].copy()
            pose, torque = self._settle(rows, rest, side, None if self.n_chains == 3 else guess)
        except BaseException:
            self._rewind(rows)  # nothing else was changed yet
            raise
        self._moves[rows] += self._draws[rows]
        self.pose[rows], self.torque[rows], self.side[rows] = pose, torque, side
        self._last_held[rows], self._direction[rows], self._moved[rows] = held, direction, True
        return pose

    def _rewind(self, rows: npt.NDArray[np.intp]) -> None:
        """Give the rows' streams back the draws of a failed move: from the state at ``load``, redraw
        the moves made since (three draws each), which costs a failure, not every move, a state copy."""
        n = self.n_chains
        scratch = np.empty(n)
        for i in rows:
            rng = self._rngs[i]
            rng.bit_generator.state = self._start_states[i]
            for _ in range(int(self._moves[i])):
                rng.standard_normal(out=scratch)
                rng.random(out=scratch)
                rng.standard_normal(out=scratch)

    def _rest_angles(
        self, rows: npt.NDArray[np.intp], alpha_cmd: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """``NonGeometric.rest_angles`` of every row, (k, n) [rad], each row's draws from its own stream;
        with the held commands and the joints' directions after the move (``joint_direction``), (k, n)."""
        q = self._quantum[rows][:, None]
        held = np.where(q > 0, np.round(alpha_cmd / np.where(q > 0, q, 1.0)) * q, alpha_cmd)
        last, old = self._last_held[rows], self._direction[rows]
        turned = np.where(held > last, 1.0, np.where(held < last, -1.0, old))
        direction = np.where(self._moved[rows][:, None], turned, old)
        backlash = self._backlash[rows]
        output = np.where(backlash > 0, held - direction * (0.5 * backlash), held)  # the dead band's lag
        link = output + self._dalpha[rows]
        amp = self._trans_amp[rows]
        if amp.shape[2]:
            h = np.arange(1, amp.shape[2] + 1)
            arg = self._trans_k[rows][:, None, None] * link[..., None] * h + self._trans_phase[rows]
            trans = np.sum(amp * np.sin(arg), axis=-1)
        else:
            trans = np.zeros_like(link)
        core, slip = np.zeros_like(link), np.zeros_like(link)
        draws = self._draws[rows]
        u = np.ones_like(link)
        for j in np.flatnonzero(draws):  # the robot's three draws per chain, in its order
            rng = self._rngs[rows[j]]
            rng.standard_normal(out=core[j])
            rng.random(out=u[j])
            rng.standard_normal(out=slip[j])
        slips = u < self._slip_prob[rows][:, None]
        noise = self._sigma[rows][:, None] * core + np.where(slips, self._slip[rows][:, None] * slip, 0.0)
        return link + trans + noise, held, direction

    def _settle(
        self, rows: npt.NDArray[np.intp], rest: FloatArray, side: FloatArray, guess: FloatArray | None
    ) -> tuple[FloatArray, FloatArray]:
        """The equilibrium of every row with its pin sides ``side`` (k, n), updated in place as the
        robot updates them; returns (pose (k, 3), torque (k, n)). Compiled where ``self.kernel``; a row
        the kernel flags (one the scalar solver decides) goes through the numpy path from the start."""
        if not self.kernel:
            return self._settle_numpy(rows, rest, side, guess)
        k = rows.size
        dalpha = self._dalpha[rows]
        alpha_true = (rest - dalpha) + dalpha  # as forward forms it from the command
        given = None if guess is None else np.array(guess, dtype=np.float64).reshape(k, 3)
        before = side.copy()
        pose, torque, flagged = settle_rows(
            self._first_iterate(rows, alpha_true, given),
            alpha_true,
            rest,
            side,
            self._dl2[rows],
            self._clearance[rows],
            self._chain[:, rows],
            self._description,
            self._kabs[rows],
            self._limits,
            (BATCH_ITERATIONS, CLEARANCE_PASSES),
        )
        if flagged.any():
            j = np.flatnonzero(flagged)
            sides = before[j]
            pose[j], torque[j] = self._settle_numpy(rows[j], rest[j], sides, None if given is None else given[j])
            side[j] = sides
        return pose, torque

    def _first_iterate(
        self, rows: npt.NDArray[np.intp], alpha_true: FloatArray, start: FloatArray | None
    ) -> FloatArray:
        """The rows' first Gauss-Newton iterate (k, 3): ``start``, else a 3RRR's previous pose (the
        assembly nearest it, AnalyticRobot.move), else the nominal home Jacobian's linear guess."""
        if start is not None:
            return start.copy()
        if self.n_chains == 3:
            return self.pose[rows].copy()
        return linear_start(self._nominal, alpha_true, 1)

    def _settle_numpy(
        self, rows: npt.NDArray[np.intp], rest: FloatArray, side: FloatArray, guess: FloatArray | None
    ) -> tuple[FloatArray, FloatArray]:
        """``_settle`` in numpy, all rows one array operation at a time."""
        k = rows.size
        pose, torque = np.zeros((k, 3)), np.zeros((k, self.n_chains))
        todo = np.arange(k)
        clearance = self._clearance[rows]
        start = None if guess is None else np.array(guess, dtype=np.float64).reshape(k, 3)
        for _ in range(CLEARANCE_PASSES):
            c = self._rows_of(rows[todo])
            l2 = self._l2_nominal + (self._dl2[rows[todo]] + 2 * clearance[todo, None] * side[todo])
            p = self._equilibrium(c, rest[todo], l2, start, side[todo])
            t, tension = self._torque_tension(c, p, rest[todo], l2)
            pose[todo], torque[todo] = p, t
            new = np.where(np.abs(tension) > CLEARANCE_FLOAT_FORCE, np.sign(tension), side[todo])
            moved = (clearance[todo] != 0.0) & ~np.all(new == side[todo], axis=1)
            side[todo] = np.where((clearance[todo] != 0.0)[:, None], new, side[todo])
            todo = todo[moved]
            if todo.size == 0:
                break
            start = pose[todo]  # a side switch moves the pose by microns: the same fixed point, fewer iterations
        return pose, torque

    def _equilibrium(
        self, c: BatchRows, rest: FloatArray, l2: FloatArray, start: FloatArray | None, side: FloatArray
    ) -> FloatArray:
        """The stiffness-weighted equilibrium (``forward``'s servo model) of rows ``c`` with follower
        lengths ``l2`` (k, n) [mm] (pin sides ``side``) at rest angles ``rest`` (k, n) [rad], from
        ``start`` (k, 3) or the robot's own first guess; poses (k, 3)."""
        n3 = self.n_chains == 3
        alpha_true = (rest - c.dalpha) + c.dalpha  # as forward forms it from the command
        pose = self._first_iterate(c.rows, alpha_true, start)
        k = c.rows.size
        arc = self.robot.orientation_arc_mm_per_rad
        active = np.ones(k, dtype=bool)
        scalar = np.zeros(k, dtype=bool)  # rows for the robot's own solver
        with np.errstate(all="ignore"):
            for _ in range(BATCH_ITERATIONS):
                cos_arg, alpha, ex, ey, cg, sg, ca, sa = c.terms(pose, l2)
                s = c.l1 * (ca * ey - sa * ex)  # L1 sin(theta - alpha)
                inv_s = 1.0 / s
                j0, j1, j2 = ex * inv_s, ey * inv_s, c.l3 * (cg * ey - sg * ex) * inv_s
                r = wrap_near(alpha - alpha_true, 0.0)
                wj0, wj1, wj2 = (j0, j1, j2) if c.unit_weights else (c.w * j0, c.w * j1, c.w * j2)
                h00, h01, h02 = row_sum(wj0 * j0), row_sum(wj0 * j1), row_sum(wj0 * j2)
                h11, h12, h22 = row_sum(wj1 * j1), row_sum(wj1 * j2), row_sum(wj2 * j2)
                b0, b1, b2 = row_sum(wj0 * r), row_sum(wj1 * r), row_sum(wj2 * r)
                c00, c01, c02 = h11 * h22 - h12 * h12, h12 * h02 - h01 * h22, h01 * h12 - h11 * h02
                c11, c12, c22 = h00 * h22 - h02 * h02, h01 * h02 - h00 * h12, h00 * h11 - h01 * h01
                det = h00 * c00 + h01 * c01 + h02 * c02
                sx = -(c00 * b0 + c01 * b1 + c02 * b2) / det
                sy = -(c01 * b0 + c11 * b1 + c12 * b2) / det
                sp = -(c02 * b0 + c12 * b1 + c22 * b2) / det
                cap = np.maximum(1.0, np.maximum(np.hypot(sx, sy) / STEP_CAP_MM, np.abs(sp) / STEP_CAP_RAD))
                bad = ~((np.abs(cos_arg) < 1.0).all(1) & (np.abs(s) >= 1e-12).all(1))
                # a capped step (> 50 mm or 0.2 rad: far from the solution, near a singularity) points
                # where rounding says, and the scalar solver may end elsewhere (a 3RRR on another
                # assembly, or nowhere): such a row takes the robot's own path
                bad |= ~(np.abs(det) > 0.0) | ~(cap == 1.0)
                # near a singularity (a 3RRR's, mostly: JᵀJ's relative determinant ~1e-7 in the
                # workspace in these units, ~1e-21 at the edge) rounding decides too
                bad |= ~(np.abs(det) > ILL_CONDITIONED * ((h00 + h11 + h22) / 3.0) ** 3)
                bad &= active
                scalar |= bad
                active &= ~bad
                step = np.stack([sx, sy, sp], axis=1) / np.where(active, cap, 1.0)[:, None]
                pose += np.where(active[:, None], step, 0.0)  # a settled row keeps its pose (forward stops there)
                active &= ~(np.hypot(step[:, 0], step[:, 1]) + np.abs(step[:, 2]) * arc < FORWARD_TOL_MM)
                if not active.any():
                    break
        scalar |= active  # not settled in BATCH_ITERATIONS: the robot's solver decides
        scalar |= ~np.all(np.abs(c.terms(pose, l2)[0]) <= 1.0, axis=1)  # check_reach of the settled pose
        for j in np.flatnonzero(scalar):
            pose[j] = self._scalar_forward(int(c.rows[j]), rest[j], side[j], n3)
        return pose

    def _scalar_forward(self, i: int, rest: FloatArray, side: FloatArray, from_pose: bool) -> FloatArray:
        """Row ``i`` through ``forward`` on its robot's geometry with pin sides ``side`` (n,), made as
        the robot makes it (``AnalyticRobot._with_clearance``); an out-of-reach command is the robot's
        :class:`UnreachableMoveError`, naming the row."""
        robot = self._robots[i]
        assert robot is not None
        gc = robot._with_clearance(side)
        start = self.pose[i] if from_pose else None
        try:
            return forward(gc, rest - gc.dalpha, initial=start)
        except WorkspaceError as exc:
            err = UnreachableMoveError.of(exc)
            text = re.sub(r"alpha_cmd row \d+ \(", "its command (", str(err), count=1)  # the one row forward had
            raise UnreachableMoveError(f"robot {i}: {text}", chain=err.chain, index=i) from None

    def _torque_tension(
        self, c: BatchRows, pose: FloatArray, rest: FloatArray, l2: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        """``follower_tension`` of every row: servo torques (k, n) [kg·mm²/s²] and tensions (k, n) [kg·mm/s²]."""
        _, alpha, ex, ey, _, _, ca, sa = c.terms(pose, l2)
        torque = c.kabs * (rest - alpha)
        tension = -torque / (c.l1 * (ca * ey - sa * ex))  # L1 sin(theta - alpha)
        return torque, tension

    def _rows_of(self, rows: npt.NDArray[np.intp]) -> BatchRows:
        """The chain constants of ``rows`` (k,), gathered once per pass."""
        return BatchRows(
            rows,
            ox=self._ox[rows], oy=self._oy[rows], l1=self._l1[rows], l3=self._l3[rows],
            cb=self._chain[4, rows], sb=self._chain[5, rows],
            md=self._md, ref=self._ref, w=self._w, dalpha=self._dalpha[rows], kabs=self._kabs[rows],
        )  # fmt: skip
