"""Registration of an instrument (SPEC §12): where it stands and where its points sit, from the data.

A lab's instrument reads K points in its own frame. Before any method identifies the robot, the
readings are brought into the robot's base frame: the frame ``(theta, tx, ty)`` and the 2K mounts
``uv_k`` are fitted to what the *nominal* robot predicts for the commands sent, then each row's
platform pose follows from its points. Every method (the paper's linear one too, which assumes the
base frame) then runs on those poses; the compensator maps targets given in the instrument's frame
through the same registration.

- **Start from the data, any angle, any distance.** The starting frame is the closed-form rigid fit
  (2D Kabsch) of all measured points to the nominal model's points; it needs no guess from the user.
- **Refinement.** Gauss-Newton on the frame and the mounts together, the rotation taken about the
  points' centroid (so that angle and shift are not confounded by the instrument's distance), each
  point's σ per axis weighting its rows, and the mounts held to their nominal places with a prior of
  ``MOUNT_PRIOR_MM`` (a lab knows them to a few mm): a direction the data cannot see stays where the
  file puts it, and is reported as held.
- **The gauge.** The data cannot tell the frame from a common rigid motion of all base joints, nor the
  mounts' common motion from the platform joints': those are exact symmetries of the kinematics. The
  gauge chosen here: the frame and the mounts are those that fit the nominal robot best; whatever
  common motion the robot itself has is left to the geometric parameters, which the identification
  that follows fits (its common part is printed beside them). The compensator's predictions do not
  depend on the gauge.
- **The pose of a row.** K = 2: point 1 and the direction to point 2 (Eq. 12, the mounts' own
  direction subtracted); K >= 3: the least-squares rigid fit of the mounts to the points (every point
  used). K = 1 measures no orientation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from fourrrr.errors import CalibrationError, InputError
from fourrrr.measure.campaign import Measurements
from fourrrr.measure.instrument import Instrument
from fourrrr.measure.readings import Readings
from fourrrr.measure.setup import (
    InstrumentSetup,
    Placement,
    layout_rotation,
    platform_points,
    platform_poses,
    pose_sigma,
)
from fourrrr.measure.tracker import pose_points
from fourrrr.model import forward
from fourrrr.model.geometry import Geometry
from fourrrr.model.kinematics import wrap_angle

FloatArray = npt.NDArray[np.float64]

MOUNT_PRIOR_MM = 5.0  # σ of a lab's knowledge of where a point sits on the platform (SPEC §12: a few mm) [mm]
MAX_MOUNT_OFFSET_MM = 10.0  # a mount identified farther than this from its nominal place is another layout [mm]
HELD_FRACTION = 0.5  # a mount direction whose posterior σ exceeds this fraction of the prior is held [-]
MIN_SPREAD_MM = 1.0  # points spread less than this about their centroid give no frame angle [mm]
MAX_REGISTERED_RMS_MM = 5.0  # the nominal robot misses a real one by < 1 mm: more is a wrong file [mm]
GN_ITERATIONS = 30
GN_STEP_TOL = 1e-12  # stop when the scaled step is below this [mm]


def _rot(theta: npt.ArrayLike) -> FloatArray:
    c, s = np.cos(theta), np.sin(theta)
    return np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)


@dataclass(frozen=True)
class Registration:
    """An instrument's identified setup (``setup``: frame and mounts) and how well the data determined
    it: ``std`` the posterior σ of (theta [rad], the frame's shift at the centroid (2) [mm], the 2K
    mount coordinates [mm]); ``held`` which mount coordinates the prior holds; ``rms_mm`` the RMS
    distance of the points from the registered nominal robot's; ``n_rows`` the rows fitted."""

    setup: InstrumentSetup
    std: tuple[float, ...] = ()
    held: tuple[bool, ...] = ()
    rms_mm: float = 0.0
    n_rows: int = 0

    @property
    def instrument(self) -> Instrument:
        return self.setup.instrument

    @property
    def placement(self) -> Placement:
        return self.setup.placement

    # --- the frames ---------------------------------------------------------------------------
    def poses_of(self, points: npt.ArrayLike, phi: npt.ArrayLike | None = None) -> FloatArray:
        """The platform poses (n, 3) [mm, mm, rad] in the base frame that the readings ``points``
        (n, K, 2) [mm, instrument frame] give (module doc: the pose of a row). A one-point instrument
        reads no orientation: ``phi`` (n,) [rad] places its point (the nominal robot's, which
        :meth:`measurements` gives), and comes back as the poses' phi, which no fit weighs."""
        return platform_poses(self.placement.to_base(points), self.setup.uv, phi)

    def measurements(self, readings: Readings, nominal: Geometry | None = None) -> Measurements:
        """The readings as SPEC §10 measurements in the base frame: each row's pose as the paper's two
        tracker points (M and M + 100 mm e(phi)) would read it, for every method to fit, with the pose
        σ the instrument gives (``sigma``: inf for phi with one point, whose rows take the phi of the
        ``nominal`` robot, required then)."""
        phi = None
        if self.instrument.n_points == 1:
            if nominal is None:
                raise InputError("a one-point instrument's measurements need the nominal robot (nominal=)")
            phi = np.atleast_2d(forward(nominal, readings.alpha_cmd, initial=readings.targets))[:, 2]
        poses = self.poses_of(readings.points, phi)
        m1, m2 = pose_points(poses)
        sigma = pose_sigma(self.instrument, self.setup.uv)
        return Measurements(
            readings.targets, readings.alpha_cmd, m1, m2, readings.true_poses, sigma, readings.approach_cmd
        )

    def targets_to_base(self, targets: npt.ArrayLike) -> FloatArray:
        """Targets (n, 3) in the instrument frame (the tool point, point 1, and the platform's
        orientation there) -> the platform poses (n, 3) in the base frame that put it there."""
        t = np.asarray(targets, dtype=np.float64)
        single = t.ndim == 1
        t = np.atleast_2d(t)
        # the instrument reads phi with the file's layout: its turn to the identified mounts is taken off
        turn = self.placement.theta_rad + layout_rotation(self.instrument.uv_mm, self.setup.uv)
        phi = wrap_angle(t[:, 2] - turn)  # an instrument turned 200° gives phi near 2 pi
        tool = self.placement.to_base(t[:, :2])
        w1 = self.setup.uv[0]
        c, s = np.cos(phi), np.sin(phi)
        out = np.column_stack([tool[:, 0] - (c * w1[0] - s * w1[1]), tool[:, 1] - (s * w1[0] + c * w1[1]), phi])
        return out[0] if single else out

    # --- the record ---------------------------------------------------------------------------
    def to_dict(self) -> dict:
        return {**self.setup.to_dict(), "std": list(self.std), "held": list(self.held), "rms_mm": self.rms_mm}

    @classmethod
    def from_dict(cls, instrument: Instrument, d: dict) -> Registration:
        uv = tuple((float(u), float(v)) for u, v in d["points_uv_mm"])
        setup = InstrumentSetup(instrument, Placement.from_dict(d["placement"]), uv)
        return cls(
            setup, tuple(map(float, d.get("std", ()))), tuple(map(bool, d.get("held", ()))), float(d.get("rms_mm", 0.0))
        )

    def report(self) -> str:
        """The registration section of the identification report (the gauge stated)."""
        inst = self.instrument
        lines = [
            f"Instrument {inst.name!r} ({inst.frame} frame, K = {inst.n_points}, σ {inst.sigma_mm[0] * 1e3:.3g} / "
            f"{inst.sigma_mm[1] * 1e3:.3g} µm), registered on {self.n_rows} rows:"
        ]
        if inst.frame == "instrument":
            st = self.std
            shift = (
                f"shift σ {math.hypot(st[1], st[2]) * 1e3:.3g} µm"
                if not any(self.held)
                else "its shift and the mounts' common shift are one to this plan (phi barely varies): the mounts "
                "are held at nominal and the shift takes the rest"
            )
            lines.append(f'  frame: {self.placement.text()}; angle σ {math.degrees(st[0]) * 3600:.3g}"; {shift}')
        else:
            lines.append('  frame: the robot\'s base frame (the file says frame = "base")')
        uv, nominal = self.setup.uv, inst.uv_mm
        for k in range(inst.n_points):
            s = self.std[3 + 2 * k : 5 + 2 * k]
            held = [a for a, h in zip("uv", self.held[2 * k : 2 * k + 2], strict=True) if h]
            note = f"; {'/'.join(held)} held at nominal (the data cannot see it)" if held else ""
            lines.append(
                f"  point {k + 1}{' (tool point)' if k == 0 else ''}: uv = ({uv[k, 0]:.4f}, {uv[k, 1]:.4f}) mm, nominal "
                f"({nominal[k, 0]:g}, {nominal[k, 1]:g}), σ ({s[0] * 1e3:.3g}, {s[1] * 1e3:.3g}) µm{note}"
            )
        lines.append(
            f"  points vs the registered nominal robot: RMS {self.rms_mm * 1e3:.1f} µm (the robot's own errors)"
        )
        lines.append(
            "  gauge: the frame and the mounts are those that fit the nominal robot best; a common rigid motion of "
            "the base joints (against the frame) or of the platform joints (against the mounts) cannot be told "
            "from them by any data, and is left to the geometric parameters below"
        )
        if inst.n_points == 2:
            lines.append(
                "  (with two points the pose is point 1 and the direction to point 2: their distance is not used)"
            )
        return "\n".join(lines)


SIGMA_RATIO_LIMIT = 3.0  # a file's σ beyond this factor of the repeats' scatter (either way) is named [-]


def sigma_against_repeats(instrument: Instrument, repeatability: Any) -> str | None:
    """Where a campaign repeats targets: the repeats' position scatter beside the instrument file's σ,
    one line, saying so when the file's σ is below a third of it or above three times it (the repeats
    hold the instrument's noise and the robot's repeatability: the file's σ cannot exceed them).
    None when nothing is repeated."""
    if repeatability is None:
        return None
    rep_xy = float(np.mean(np.asarray(repeatability.sigma_mm_mm_rad, dtype=np.float64)[:2]))
    file_xy = float(np.mean(instrument.sigma))
    line = (
        f"repeatability of the repeated targets: {rep_xy * 1e3:.3g} µm per axis (robot and instrument); "
        f"instrument {instrument.name!r} file σ: {file_xy * 1e3:.3g} µm"
    )
    if file_xy < rep_xy / SIGMA_RATIO_LIMIT:
        return (
            line
            + f"; the file's σ is below a third of the repeats' scatter ({rep_xy / file_xy:.3g}×): the robot's own "
            f"repeatability dominates, or the file's σ is too small (check sigma_mm)"
        )
    if file_xy > SIGMA_RATIO_LIMIT * rep_xy:
        return (
            line
            + f"; the file's σ is {file_xy / rep_xy:.3g}× the repeats' scatter, which holds it: too large (check sigma_mm)"
        )
    return line


def _kabsch(q: FloatArray, p: FloatArray) -> float:
    """The angle of the rigid rotation that best maps the centred points q (N, 2) onto p (N, 2)."""
    h_cross = float(np.sum(q[:, 0] * p[:, 1] - q[:, 1] * p[:, 0]))
    h_dot = float(np.sum(q[:, 0] * p[:, 0] + q[:, 1] * p[:, 1]))
    return math.atan2(h_cross, h_dot)


def register(readings: Readings, nominal: Geometry) -> Registration:
    """The instrument's frame and mounts from ``readings`` of the robot ``nominal`` describes (module
    doc). Raises :class:`CalibrationError` when the points cannot be registered: too little spread for
    an angle, a mount far from the file's, or points the nominal robot cannot explain."""
    inst = readings.instrument
    k = inst.n_points
    pts = readings.points
    n = len(readings)
    poses = np.atleast_2d(forward(nominal, readings.alpha_cmd, initial=readings.targets))
    uv0 = inst.uv_mm
    q = platform_points(poses, uv0)  # the nominal robot's points, base frame (n, K, 2)
    qf, pf = q.reshape(-1, 2), pts.reshape(-1, 2)
    c = qf.mean(axis=0)
    spread = float(np.sqrt(np.mean(np.sum((qf - c) ** 2, axis=1))))
    frame_free = inst.frame == "instrument"
    if frame_free and spread < MIN_SPREAD_MM:
        raise CalibrationError(
            f"the measured points spread {spread:.3g} mm about their centroid, less than {MIN_SPREAD_MM:g} mm: "
            f"the instrument's frame angle cannot be registered (measure targets spread over the workspace)"
        )
    theta = _kabsch(qf - c, pf - pf.mean(axis=0)) if frame_free else 0.0
    shift = (pf.mean(axis=0) - _rot(theta) @ c) if frame_free else np.zeros(2)  # base origin in the instrument frame
    s = _rot(theta) @ c + shift  # the centroid's image: the shift parameter, decoupled from the angle
    delta = np.zeros((k, 2))
    inv_sigma = 1.0 / inst.sigma
    rho = max(spread, MIN_SPREAD_MM)  # the angle's column in mm: a rad turns the points by about rho
    n_par = 3 + 2 * k
    free = np.ones(n_par, dtype=bool)
    free[:3] = frame_free
    rot_phi = _rot(poses[:, 2])  # (n, 2, 2)
    for _ in range(GN_ITERATIONS):
        r_t = _rot(theta)
        w = q + np.einsum("nab,kb->nka", rot_phi, delta)  # mounts moved, base frame
        pred = np.einsum("ab,nkb->nka", r_t, w - c) + s
        res = ((pts - pred) * inv_sigma).reshape(-1)
        jac = np.zeros((n, k, 2, n_par))
        jrw = np.einsum("ab,nkb->nka", r_t @ np.array([[0.0, -1.0], [1.0, 0.0]]), w - c)
        jac[..., 0] = jrw / rho
        jac[:, :, 0, 1] = 1.0
        jac[:, :, 1, 2] = 1.0
        rr = np.einsum("ab,nbc->nac", r_t, rot_phi)  # d pred_k / d delta_k
        for j in range(k):
            jac[:, j, :, 3 + 2 * j : 5 + 2 * j] = rr
        jac = (jac * inv_sigma[None, None, :, None]).reshape(-1, n_par)[:, free]
        prior = np.zeros((2 * k, n_par))
        prior[:, 3:] = np.eye(2 * k) / MOUNT_PRIOR_MM
        prior = prior[:, free]
        a = np.vstack([jac, prior])
        b = np.concatenate([res, -delta.reshape(-1) / MOUNT_PRIOR_MM])
        step = np.linalg.lstsq(a, b, rcond=None)[0]
        full = np.zeros(n_par)
        full[free] = step
        theta += full[0] / rho
        s = s + full[1:3]
        delta = delta + full[3:].reshape(k, 2)
        if np.max(np.abs(full)) < GN_STEP_TOL:
            break
    cov = np.linalg.pinv(a.T @ a)
    std_free = np.sqrt(np.maximum(np.diag(cov), 0.0))
    std = np.zeros(n_par)
    std[free] = std_free
    std[0] /= rho
    held = std[3:] > HELD_FRACTION * MOUNT_PRIOR_MM
    worst = int(np.argmax(np.max(np.abs(delta), axis=1)))
    if np.hypot(*delta[worst]) > MAX_MOUNT_OFFSET_MM:
        raise CalibrationError(
            f"point {worst + 1}'s mount is identified {np.hypot(*delta[worst]):.3g} mm from its nominal uv_mm "
            f"{tuple(uv0[worst])}, more than {MAX_MOUNT_OFFSET_MM:g} mm: check the instrument file (the points' "
            f"order, their coordinates)"
        )
    r_t = _rot(theta)
    pred = np.einsum("ab,nkb->nka", r_t, q + np.einsum("nab,kb->nka", rot_phi, delta) - c) + s
    miss = np.linalg.norm(pts - pred, axis=2)  # (n, K) [mm]
    rms = float(np.sqrt(np.mean(miss**2)))
    if rms > MAX_REGISTERED_RMS_MM:
        row, point = (int(v) for v in np.unravel_index(int(np.argmax(miss)), miss.shape))
        raise CalibrationError(
            f"the points do not fit one rigid frame: RMS {rms:.3g} mm from the registered nominal robot, row "
            f"{row + 1} point {point + 1} {miss[row, point]:.3g} mm off (another robot, another instrument's file, or points "
            f"out of order)"
        )
    placement = Placement(float(math.remainder(theta, 2 * math.pi)), *(float(v) for v in s - r_t @ c))
    setup = InstrumentSetup(inst, placement, tuple((float(u), float(v)) for u, v in uv0 + delta))
    return Registration(setup, tuple(float(v) for v in std), tuple(bool(h) for h in held), rms, n)
