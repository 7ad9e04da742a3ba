"""Non-geometric errors of a real n-RRR (SPEC §5): what a geometric calibration cannot remove.

Each is switchable; together they turn a commanded encoder angle into the rest angle of the
servo spring and set the passive-joint clearance:

- encoder quantisation: the servo holds an integer count of a ``encoder_bits`` encoder
  read behind the reducer, so the command is rounded to ``2π / 2**bits``;
- transmission error of the reducer: per chain, periodic in the physical joint angle
  (harmonics of one period, e.g. one input-shaft revolution of a reducer stage);
- servo position noise: each settle ends within a Gaussian scatter, and now and then
  (probability ``servo_slip_prob``) with a larger slip; the heavy tail is what Table III's
  ``l̄ ± 3S`` shows (3S ≈ 4 l̄, a plain Gaussian gives 1.6 l̄);
- radial clearance in the passive joints B_n, C_n: a pin in a hole of radius
  ``clearance_mm``; under axial load a follower link's pins sit on one side, so its
  effective length changes by ±2·clearance with the sign of its tension;
- reducer backlash: a dead band of ``backlash_rad[n]`` per servo; the output lags the held
  command by half of it on the side the joint last moved from (a move up leaves the link
  ``b/2`` below the command, a move down ``b/2`` above; a repeated command keeps the side; the
  robot is assembled centred). The joint's last direction of motion is robot state
  (:meth:`NonGeometric.joint_direction`), so the same command gives a pose that depends on
  where the joint came from.
"""

from __future__ import annotations

import functools
from dataclasses import asdict, dataclass, field, replace
from typing import Any, cast

import numpy as np
import numpy.typing as npt

from fourrrr.errors import InputError

MAX_BACKLASH_RAD = float(np.radians(1.0))  # a dead band past 1° is a broken reducer, not a precision one [rad]


def _no_harmonics() -> npt.NDArray[np.float64]:
    return np.zeros((0, 0))


def _no_backlash() -> npt.NDArray[np.float64]:
    return np.zeros(0)


@dataclass(frozen=True)
class NonGeometric:
    """Non-geometric error parameters.

    Each ``*_on`` flag switches one error source; :meth:`off` switches all.

    transmission_amp_rad: shape (n, H) amplitude of harmonic h+1 per chain [rad]; (0, 0), the
    default, is no transmission error on any chain (a robot checks n against its chains).
    transmission_phase_rad: shape (n, H) phase of each harmonic [rad].
    transmission_period_rad: joint-angle period of the first harmonic [rad].
    backlash_rad: shape (n,) full dead band of each servo's reducer [rad]; (0,), the default, is none.
    """

    encoder_on: bool = True
    encoder_bits: int = 20
    transmission_on: bool = True
    transmission_amp_rad: npt.NDArray[np.float64] = field(default_factory=_no_harmonics)
    transmission_phase_rad: npt.NDArray[np.float64] | None = None  # default: zeros shaped like the amplitudes
    transmission_period_rad: float = 2 * np.pi / 30
    noise_on: bool = True
    servo_noise_rad: float = 0.0
    servo_slip_prob: float = 0.0
    servo_slip_rad: float = 0.0
    clearance_on: bool = True
    clearance_mm: float = 0.0
    backlash_on: bool = True
    backlash_rad: npt.NDArray[np.float64] = field(default_factory=_no_backlash)

    def __post_init__(self) -> None:
        amp = np.array(self.transmission_amp_rad, dtype=np.float64)
        phase = (
            np.zeros_like(amp)
            if self.transmission_phase_rad is None
            else np.array(self.transmission_phase_rad, dtype=np.float64)
        )
        if amp.ndim != 2 or phase.shape != amp.shape:
            raise InputError(
                f"transmission_amp_rad/phase: expected equal shapes (n chains, H), got {amp.shape}, {phase.shape}"
            )
        for name, v in (
            ("servo_noise_rad", self.servo_noise_rad),
            ("clearance_mm", self.clearance_mm),
            ("servo_slip_rad", self.servo_slip_rad),
            ("transmission_period_rad", self.transmission_period_rad),
        ):
            if not np.isfinite(v) or v < 0:
                raise InputError(f"{name} must be finite and >= 0, got {v}")
        if not np.all(np.isfinite(amp)) or not np.all(np.isfinite(phase)):
            raise InputError("transmission_amp_rad/phase must be finite")
        if not 0.0 <= self.servo_slip_prob <= 1.0:
            raise InputError(f"servo_slip_prob must be in [0, 1], got {self.servo_slip_prob}")
        if not 8 <= int(self.encoder_bits) <= 40:
            raise InputError(f"encoder_bits must be in 8..40, got {self.encoder_bits}")
        backlash = np.array(self.backlash_rad, dtype=np.float64)
        if backlash.ndim != 1 or not np.all(np.isfinite(backlash)) or np.any(backlash < 0):
            raise InputError(f"backlash_rad: expected one finite value >= 0 per chain [rad], got {self.backlash_rad!r}")
        if np.any(backlash > MAX_BACKLASH_RAD):
            raise InputError(
                f"backlash_rad: {backlash.max():g} rad is more than {MAX_BACKLASH_RAD:g} rad (1°) of dead band"
            )
        amp.setflags(write=False)
        phase.setflags(write=False)
        backlash.setflags(write=False)
        object.__setattr__(self, "transmission_amp_rad", amp)
        object.__setattr__(self, "transmission_phase_rad", phase)
        object.__setattr__(self, "backlash_rad", backlash)

    @property
    def _phase(self) -> npt.NDArray[np.float64]:
        """``transmission_phase_rad``, never None once constructed (``__post_init__`` fills it in)."""
        return cast("npt.NDArray[np.float64]", self.transmission_phase_rad)

    def check_chains(self, n_chains: int) -> None:
        """Refuse transmission harmonics given for another number of chains than the robot's."""
        rows = self.transmission_amp_rad.shape[0]
        if self.transmission_amp_rad.size and rows != n_chains:
            raise InputError(
                f"transmission_amp_rad: {rows} rows of harmonics for a robot of {n_chains} chains (one row per chain)"
            )
        if self.backlash_rad.size and self.backlash_rad.size != n_chains:
            raise InputError(
                f"backlash_rad: {self.backlash_rad.size} dead bands for a robot of {n_chains} chains (one per chain)"
            )

    @classmethod
    def off(cls) -> NonGeometric:
        """No non-geometric error at all: the robot is its geometry."""
        return cls(encoder_on=False, transmission_on=False, noise_on=False, clearance_on=False, backlash_on=False)

    def only(self, *sources: str) -> NonGeometric:
        """This model with only the named sources on (``encoder``, ``transmission``, ``noise``, ``clearance``,
        ``backlash``)."""
        known = ("encoder", "transmission", "noise", "clearance", "backlash")
        for s in sources:
            if s not in known:
                raise InputError(f"unknown non-geometric source {s!r}; known: {', '.join(known)}")
        flags: dict[str, Any] = {f"{s}_on": s in sources for s in known}
        return replace(self, **flags)

    @property
    def encoder_quantum_rad(self) -> float:
        """One encoder count [rad]."""
        return 2 * np.pi / 2 ** int(self.encoder_bits)

    @property
    def effective_clearance_mm(self) -> float:
        """Radial clearance in force [mm] (0 when switched off)."""
        return self.clearance_mm if self.clearance_on else 0.0

    @functools.cached_property
    def has_backlash(self) -> bool:
        """Whether a dead band acts (switched on, and some chain has one); read on every move, so kept."""
        return self.backlash_on and bool(np.any(self.backlash_rad > 0))

    def joint_direction(
        self,
        alpha_cmd: npt.NDArray[np.float64],
        last_held: npt.NDArray[np.float64] | None,
        direction: npt.NDArray[np.float64],
    ) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
        """The held command (n,) [rad] of a move to ``alpha_cmd`` and each joint's direction of motion after
        it (n,) [+1 up, -1 down, 0 never moved]: the sign of the change from ``last_held`` (None: the robot
        was just assembled, nothing moved), or ``direction`` where the held command did not change."""
        held = self.quantise(np.asarray(alpha_cmd, dtype=np.float64))
        if last_held is None:
            return held, np.array(direction, dtype=np.float64)
        return held, np.where(held > last_held, 1.0, np.where(held < last_held, -1.0, direction))

    def quantise(self, alpha_cmd: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        """Command the servo can actually hold, same shape [rad]."""
        if not self.encoder_on:
            return alpha_cmd
        q = self.encoder_quantum_rad
        return np.round(alpha_cmd / q) * q

    def transmission(self, alpha_link: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        """Transmission error at physical joint angles, shape (..., n) [rad]."""
        if not self.transmission_on or self.transmission_amp_rad.size == 0:
            return np.zeros_like(alpha_link)
        h = np.arange(1, self.transmission_amp_rad.shape[1] + 1)
        arg = (2 * np.pi / self.transmission_period_rad) * alpha_link[..., None] * h + self._phase
        return np.sum(self.transmission_amp_rad * np.sin(arg), axis=-1)

    def noise(self, rng: np.random.Generator, shape: tuple[int, ...]) -> npt.NDArray[np.float64]:
        """One settle's servo position scatter [rad] (zero when off; draws nothing then)."""
        if not self.noise_on or (self.servo_noise_rad == 0.0 and self.servo_slip_prob == 0.0):
            return np.zeros(shape)
        # Always three draws per chain, so streams stay aligned whatever the parameters.
        core = rng.normal(0.0, 1.0, shape)
        slips = rng.random(shape) < self.servo_slip_prob
        slip = rng.normal(0.0, 1.0, shape)
        return self.servo_noise_rad * core + np.where(slips, self.servo_slip_rad * slip, 0.0)

    def rest_angles(
        self,
        alpha_cmd: npt.NDArray[np.float64],
        dalpha: npt.NDArray[np.float64],
        rng: np.random.Generator,
        direction: npt.NDArray[np.float64] | None = None,
    ) -> npt.NDArray[np.float64]:
        """Rest angles of the servo springs for commands ``alpha_cmd`` (n,) [rad], the joints having
        last moved in ``direction`` (n,) (:meth:`joint_direction`; None: centred in their dead band).

        ``alpha_true = q + dalpha + transmission(q + dalpha) + noise``, q = the held command
        ``q(alpha_cmd)``, less ``direction · backlash / 2`` when a dead band acts.
        """
        held = self.quantise(np.asarray(alpha_cmd, dtype=np.float64))
        if direction is not None and self.has_backlash:
            held = held - direction * (0.5 * self.backlash_rad)
        link = held + dalpha
        return link + self.transmission(link) + self.noise(rng, link.shape)

    def to_dict(self) -> dict:
        """JSON-ready form."""
        out = asdict(self)
        out["transmission_amp_rad"] = self.transmission_amp_rad.tolist()
        out["transmission_phase_rad"] = self._phase.tolist()
        if self.backlash_rad.size:
            out["backlash_rad"] = self.backlash_rad.tolist()
        else:  # no dead band: the form every record before backlash had (their digests stand)
            del out["backlash_rad"], out["backlash_on"]
        return out

    @classmethod
    def from_dict(cls, data: dict) -> NonGeometric:
        """Inverse of :meth:`to_dict`."""
        return cls(**data)
