"""Rigid-body simulation of an n-RRR in pymunk (SPEC §5, §11): the robot the calibration is tested on.

Bodies: a static base, n driving links O_n B_n, n follower links B_n C_n and the moving
platform (centre M, joints C_n), joined by ``pymunk.PivotJoint`` at O_n, B_n, C_n. Each servo is a
stiff ``pymunk.DampedRotarySpring`` between the driving link and the base whose rest angle is the
true link angle ``alpha_true`` (``NonGeometric.rest_angles``) and whose stiffness is the servo
stiffness times the chain's relative stiffness k_n (the robot description's). The chains are
assembled at home in their working modes; a 3RRR then stays on that assembly, moving continuously. A move sets the rest angles and
steps the world on from where it was until it has settled, detected from the loop-closure gap at
every joint and every body's speed. No gravity: the robot is horizontal.

Units inside: mm, kg, s, rad; so forces are kg·mm/s² (= mN), torques kg·mm²/s² (= µN·m).

Body conventions: a driving link's body origin sits at O_n and its local +x axis points along
the link to B_n, so its body angle *is* the link angle alpha_n (SPEC §1: at O_n, from +X, CCW);
a follower link's origin is B_n and its angle is theta_n; the platform's origin is M, its angle
is phi (0 at phi = 0), and its joint n sits at local ``L3_n e(beta_n)``.

Passive-joint clearance (pin of B_n / C_n in a hole of radial clearance c): a loaded pin rests
against its hole wall along the load, and a follower link is a two-force member, so each pin
sits c along the link axis from its hole centre, outwards under tension, inwards under
compression. It is modelled so: the pivot anchors on the follower link move by ±c along its axis
(pin side +1 / -1, 0 = centred at the start), the side is read from the settled link tension,
and when a side changes the pins cross their holes and the robot settles again. Below
``robot.CLEARANCE_FLOAT_FORCE`` a pin keeps its side, so the approach direction matters.
A ``pymunk.SlideJoint(min=0, max=c)`` pin-in-hole was tried and cannot settle: Chipmunk drops a
slide joint (and its warm-started impulse) in any step that begins with the pin not beyond the
wall, so a pin pressed on its wall by the servo preload is alternately free and caught and
rattles at mm/s for ever (measured for dt 0.3–2.5 ms, bias 0.02–0.5/step, global damping).

Determinism: the world is rebuilt from scratch by :meth:`PymunkRobot.reseed` (pymunk's copy and
pickle do not reproduce runs); with the same arguments and commands two robots give bit-identical
poses.

A failed move (:class:`fourrrr.robots.analytic.MoveError`) leaves the robot as it was. Out of reach is
found before anything moves (the noise draw is given back). A move that does not settle or
diverges has stepped the world into a state that cannot be set back through pymunk (its
constraints' warm-start impulses are not exposed, and a body's position does not round-trip
bit for bit), so the robot rebuilds the world and replays the commands since the last reseed,
which by the determinism above gives the state before the failed move exactly. The replay
costs about one settle per move since the reseed (the env reseeds every episode); an
interrupted move (``KeyboardInterrupt``) is replayed when the robot is next used.
"""

from __future__ import annotations

import math
from array import array
from collections.abc import Callable

import numpy as np
import numpy.typing as npt
import pymunk

from fourrrr.errors import InputError, SimulationError
from fourrrr.model import WorkspaceError, forward
from fourrrr.model.geometry import Geometry
from fourrrr.model.nongeometric import NonGeometric
from fourrrr.robots.analytic import (
    CLEARANCE_FLOAT_FORCE,
    SERVO_STIFFNESS,
    SettledState,
    UnreachableMoveError,
    chain_stiffness,
    check_command,
    joint_state,
)
from fourrrr.robots.pymunk_assembly import DT_S, SOLVER_ITERATIONS, Assembly
from fourrrr.robots.pymunk_parts import Joint, SettleInfo, chain_angles, describe_move

# --- integrator ---------------------------------------------------------------------------

# --- settling -----------------------------------------------------------------------------
CHECK_EVERY_STEPS = 10  # settle check every this many steps [-]
SETTLE_GAP_MM = 1e-6  # loop-closure gap at every joint below this [mm]
SETTLE_SPEED_MM_S = 1e-3  # every body's linear speed below this [mm/s]
SETTLE_ANGULAR_SPEED_RAD_S = 1e-5  # every body's angular speed below this [rad/s]
MAX_SETTLE_STEPS = 20000  # step budget of one settle before SimulationError [-]
DIVERGED_GAP_MM = 100.0  # a joint gap this large means the integration blew up [mm]
DIVERGENCE_CHECK_STEPS = 100  # look for a blown-up joint gap every this many steps [-]
MAX_CLEARANCE_PASSES = 4  # settles per move while pins change side [-]


class PymunkRobot(Assembly, SettledState):
    """An n-RRR as a pymunk rigid-body model, following :class:`fourrrr.robots.analytic.Robot`.

    geometry: the true geometry (its ``robot``: chains, working modes, relative stiffnesses k_n).
    nongeometric: non-geometric errors (``None`` or ``False``: none; transmission harmonics one row
    per chain). seed: servo-noise stream. stiffness: servo stiffness of relative stiffness 1
    [kg·mm²/s²/rad]; chain n's servo spring has ``stiffness * k_n``.
    After each move ``last_settle`` (:class:`SettleInfo`) says how it settled. A failed move
    leaves the robot exactly as before it (module doc).
    """

    restores_failed_move = True  # see fourrrr.robots.analytic.MoveError

    def __init__(
        self,
        geometry: Geometry,
        nongeometric: NonGeometric | None | bool = None,
        seed: int | None = 0,
        stiffness: float = SERVO_STIFFNESS,
    ):
        self.geometry = geometry
        if nongeometric is None or nongeometric is False:
            nongeometric = NonGeometric.off()
        if not isinstance(nongeometric, NonGeometric):
            raise TypeError(f"nongeometric: expected a NonGeometric, None or False, got {nongeometric!r}")
        nongeometric.check_chains(geometry.n_chains)
        self.nongeometric = nongeometric
        self.stiffness = float(stiffness)
        if not (math.isfinite(self.stiffness) and self.stiffness > 0):
            raise InputError(f"stiffness must be a positive finite value, got {stiffness!r}")
        self._stiffness_n = chain_stiffness(geometry, self.stiffness)  # per chain (n,) [kg·mm²/s²/rad]
        self._k = [float(k) for k in self._stiffness_n]
        self.reseed(seed)

    # --- world construction --------------------------------------------------------------
    def reseed(self, seed: int | None) -> None:
        """Restart the noise stream and build a fresh world, assembled at home (pins centred)."""
        self._rng = np.random.default_rng(seed)
        self._rng_start = self._rng.bit_generator.state  # where a replay restarts the stream
        self._history = array("d")  # the commands carried out since, n per move, for a replay [rad]
        self._build_world()
        self.last_settle: SettleInfo | None = None
        self._needs_rebuild = False  # True while the world may hold a failed move

    def _build_world(self) -> None:
        """A fresh world assembled at home (pins centred); the noise stream is not touched."""
        g = self.geometry
        nc = g.n_chains
        self._chains = list(g.chain_constants())
        home = np.zeros(3)
        self._space = pymunk.Space()
        self._space.gravity = (0.0, 0.0)
        self._space.iterations = SOLVER_ITERATIONS
        self._joints: dict[str, Joint] = {}
        self._springs: list[pymunk.DampedRotarySpring] = []
        self._drivers: list[pymunk.Body] = []
        self._followers: list[pymunk.Body] = []
        self._bodies: list[pymunk.Body] = []
        base = self.add_base()
        self._platform = self.add_platform(home)
        for n in range(nc):
            alpha, theta, _, _ = chain_angles(self._chains[n], 0.0, 0.0, 0.0)
            self.add_chain(base, n, alpha, theta)
        self._side = np.zeros(nc)  # pin side per follower link: +1 tension, -1 compression, 0 centred
        self._last_held: npt.NDArray[np.float64] | None = None  # the held command of the last move (backlash)
        self._direction = np.zeros(nc)  # each joint's last direction of motion: +1, -1, 0 (assembled centred)
        self._pending: tuple = (None, None)  # the held command and directions of the move under way
        self._rest = np.array([d.angle for d in self._drivers])
        self._pose = home
        self._torque = np.zeros(nc)

    def _rebuild(self) -> None:
        """Put the world back to where the last good move left it: a fresh world, the noise stream
        from its start, the commands since the reseed replayed (bit-identical, see the module doc)."""
        self._needs_rebuild = True  # until the replay is complete (it may be interrupted too)
        self._rng.bit_generator.state = self._rng_start
        self._build_world()
        for a in np.array(self._history, dtype=np.float64).reshape(-1, self.geometry.n_chains):
            self._settle_at(a, self._rest_for(a))  # last_settle is move()'s: the failed move did not set it
            self._commit_direction()
        self._needs_rebuild = False

    def _world(self) -> None:
        """Called before the world is read or stepped: replays an interrupted move away."""
        if self._needs_rebuild:
            self._rebuild()

    # --- settling ------------------------------------------------------------------------
    def _speeds(self) -> tuple[float, float]:
        speed = ang = 0.0
        for body in self._bodies:
            v = body.velocity
            s = math.hypot(v.x, v.y)
            w = abs(body.angular_velocity)
            if not s <= speed:  # also takes a NaN
                speed = s
            if not w <= ang:
                ang = w
        return speed, ang

    def _max_gap(self) -> float:
        gap = 0.0
        for j in self._joints.values():
            d = j.gap()
            if not d <= gap:
                gap = d
        return gap

    def _settle(self, budget: int, move: Callable[[], str]) -> tuple[int, float, float, float]:
        """Step until settled; returns (steps, gap, speed, angular speed). move() describes the move for an error."""
        step = self._space.step
        steps = 0
        while True:
            for _ in range(CHECK_EVERY_STEPS):
                step(DT_S)
            steps += CHECK_EVERY_STEPS
            speed, ang = self._speeds()
            if not (math.isfinite(speed) and math.isfinite(ang)):
                self._diverged(steps, move())
            if speed <= SETTLE_SPEED_MM_S and ang <= SETTLE_ANGULAR_SPEED_RAD_S:
                gap = self._max_gap()
                if gap <= SETTLE_GAP_MM:
                    return steps, gap, speed, ang
            if steps % DIVERGENCE_CHECK_STEPS == 0 and not self._max_gap() < DIVERGED_GAP_MM:
                self._diverged(steps, move())
            if steps >= budget:
                gap = self._max_gap()
                raise SimulationError(
                    f"robot did not settle within {budget} steps ({budget * DT_S:g} s of simulated time) on {move()}: "
                    f"max joint gap {gap:.3g} mm (limit {SETTLE_GAP_MM:g}), max body speed {speed:.3g} mm/s (limit "
                    f"{SETTLE_SPEED_MM_S:g}), max angular speed {ang:.3g} rad/s (limit {SETTLE_ANGULAR_SPEED_RAD_S:g})"
                )

    def _diverged(self, steps: int, move: str) -> None:
        bad = [
            f"body {i}"
            for i, b in enumerate(self._bodies)
            if not all(math.isfinite(v) for v in (*b.position, *b.velocity, b.angle, b.angular_velocity))
        ]
        what = f"non-finite state of {', '.join(bad)}" if bad else f"joint gap {self._max_gap():.3g} mm"
        raise SimulationError(
            f"simulation diverged after {steps} steps ({what}) on {move}: too large a servo turn for one move, or "
            f"servo stiffness up to {max(self._k):g} kg·mm²/s²/rad unstable with dt {DT_S:g} s (the integration "
            f"needs sqrt(k / I) dt below about 2)"
        )

    # --- Robot protocol ------------------------------------------------------------------
    def move(self, alpha_cmd: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """Drive to encoder angles alpha_cmd (n,) [rad]; step until settled; return the pose (3,) [mm, mm, rad].

        Raises ValueError (bad command), :class:`fourrrr.robots.analytic.UnreachableMoveError` (a
        :class:`fourrrr.WorkspaceError`: out of reach, found before anything moves) or
        :class:`SimulationError` (no settle, divergence); each leaves the robot as before the call.
        """
        a = check_command(alpha_cmd, self.geometry.n_chains)
        self._world()
        rng_state = self._rng.bit_generator.state  # the noise draw comes first; a refused move gives it back
        try:
            rest = self._rest_for(a)
            forward(self.geometry, rest - self.geometry.dalpha, initial=self._pose)  # reach check, names the chain
        except BaseException as exc:
            self._rng.bit_generator.state = rng_state  # nothing else was changed yet
            if isinstance(exc, WorkspaceError):
                raise UnreachableMoveError.of(exc) from None
            raise
        self._needs_rebuild = True  # from here on the world moves
        try:
            settle = self._settle_at(a, rest)
        except BaseException as exc:
            self._rng.bit_generator.state = rng_state
            if isinstance(exc, Exception):  # not on Ctrl-C: that replays when the robot is next used
                self._rebuild()  # now, so that the robot is right when the caller sees the error
            raise
        self._history.frombytes(a.tobytes())  # exact doubles, 32 bytes a move
        self._commit_direction()
        self._needs_rebuild = False
        self.last_settle = settle
        return self._pose.copy()

    def _rest_for(self, a: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        """True rest angles of the springs for command a (n,) [rad]: draws servo noise. The joints'
        directions after the move wait in ``_pending`` until the move is carried out."""
        self._pending = joint_state(self.nongeometric, a, self._last_held, self._direction)
        direction = self._pending[1]
        return self.nongeometric.rest_angles(a, self.geometry.dalpha, self._rng, direction)  # AnalyticRobot's draws

    def _commit_direction(self) -> None:
        """The move under way was carried out: its held command and joint directions are the robot's now."""
        held, direction = self._pending
        if direction is not None:
            self._last_held, self._direction = held, direction

    def _settle_at(self, a: npt.NDArray[np.float64], rest: npt.NDArray[np.float64]) -> SettleInfo:
        """Set the springs' rest angles from ``rest`` (n,) [rad] (command ``a``), settle, keep pose and torques."""
        g = self.geometry
        link = np.array([d.angle for d in self._drivers])
        rest = link + (rest - link + np.pi) % (2 * np.pi) - np.pi  # the servo turns the short way
        for spring, r in zip(self._springs, rest, strict=False):
            spring.rest_angle = float(r)
        self._rest = rest
        clearance = self.nongeometric.effective_clearance_mm
        total = passes = 0
        while True:
            steps, gap, speed, ang = self._settle(MAX_SETTLE_STEPS, lambda: describe_move(a, rest - link))
            total += steps
            passes += 1
            alpha = np.array([d.angle for d in self._drivers])
            torque = self._stiffness_n * (rest - alpha)
            if clearance == 0.0 or passes >= MAX_CLEARANCE_PASSES:
                break
            theta = np.array([f.angle for f in self._followers])
            tension = -torque / (g.L1 * np.sin(theta - alpha))  # two-force member, see robot.follower_tension
            side = np.where(np.abs(tension) > CLEARANCE_FLOAT_FORCE, np.sign(tension), self._side)
            if np.array_equal(side, self._side):
                break
            self._side = side
            self._place_pins(side)
        p = self._platform
        self._pose = np.array([p.position.x, p.position.y, p.angle])
        self._torque = torque
        return SettleInfo(total, passes, gap, speed, ang)

    @property
    def pose(self) -> npt.NDArray[np.float64]:
        """Pose after the last move (3,) [mm, mm, rad]."""
        self._world()
        return self._pose.copy()

    @property
    def servo_torques_Nm(self) -> npt.NDArray[np.float64]:
        """Servo spring torques k_n (rest - alpha) after the last move, shape (n,) [N·m]."""
        self._world()
        return super().servo_torques_Nm

    @property
    def rest_angles(self) -> npt.NDArray[np.float64]:
        """Rest angles of the servo springs in the last move (n,) [rad]."""
        self._world()
        return self._rest.copy()

    @property
    def pin_sides(self) -> npt.NDArray[np.float64]:
        """Pin side per follower link (n,): +1 tension, -1 compression, 0 centred (clearance only)."""
        self._world()
        return self._side.copy()

    def link_angles(self) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
        """Body angles (alpha, theta) of the driving and follower links now, each (n,) [rad]."""
        self._world()
        return np.array([d.angle for d in self._drivers]), np.array([f.angle for f in self._followers])

    def joint_gaps_mm(self) -> dict[str, float]:
        """Loop-closure gap of every joint now [mm], by joint name (O1, B1, C1, ..., Cn)."""
        self._world()
        return {name: j.gap() for name, j in self._joints.items()}
