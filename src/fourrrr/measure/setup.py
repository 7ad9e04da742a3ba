"""Where an instrument stands and where its points sit (SPEC §12), and the simulated instrument.

A :class:`Placement` is the planar rigid transform from the robot's base frame to the instrument's
frame, ``p_instrument = R(theta) p_base + t``. An :class:`InstrumentSetup` is an instrument with its
placement and the actual platform coordinates of its K points (the mounts, a few mm off the file's
nominal ones): the truth of a simulated lab, or what a calibration identified. A
:class:`SimulatedInstrument` reads a setup's points with the file's σ.

A base-frame instrument stands at the identity. :func:`draw_setup` draws a lab's setup as a preset
draws a robot's errors: the instrument 1.5 to 3 m away at any angle, every point 1 to 3 mm off its
nominal mount.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from fourrrr.console import DECIMAL
from fourrrr.errors import InputError
from fourrrr.measure.instrument import DEFAULT_INSTRUMENT, MAX_MOUNT_MM, Instrument
from fourrrr.measure.tracker import orientation_sigma_rad, pose_points
from fourrrr.model.kinematics import as_batch, wrap_angle

FloatArray = npt.NDArray[np.float64]

#: A lab's instrument stands this far from the robot's base origin in :func:`draw_setup` [mm].
LAB_DISTANCE_MM = (1500.0, 3000.0)
#: and its points sit this far from their nominal mounts [mm].
LAB_MOUNT_ERROR_MM = (1.0, 3.0)
MAX_PLACEMENT_MM = 1e5  # an instrument 100 m from the robot reads nothing to microns [mm]


@dataclass(frozen=True)
class Placement:
    """The rigid transform base frame -> instrument frame: ``p_i = R(theta_rad) p_b + (tx_mm, ty_mm)``."""

    theta_rad: float = 0.0
    tx_mm: float = 0.0
    ty_mm: float = 0.0

    def __post_init__(self) -> None:
        for name in ("theta_rad", "tx_mm", "ty_mm"):
            v = getattr(self, name)
            if not math.isfinite(v):
                raise InputError(f"placement {name}: must be finite, got {v!r}")
        if math.hypot(self.tx_mm, self.ty_mm) > MAX_PLACEMENT_MM:
            raise InputError(f"placement: the instrument is more than {MAX_PLACEMENT_MM:g} mm from the robot")

    @property
    def is_identity(self) -> bool:
        return self.theta_rad == 0.0 and self.tx_mm == 0.0 and self.ty_mm == 0.0

    def to_instrument(self, xy: npt.ArrayLike) -> FloatArray:
        """Points (..., 2) [mm] from the base frame into the instrument's."""
        p = np.asarray(xy, dtype=np.float64)
        if self.is_identity:
            return p.copy()
        c, s = math.cos(self.theta_rad), math.sin(self.theta_rad)
        out = np.empty_like(p)
        out[..., 0] = c * p[..., 0] - s * p[..., 1] + self.tx_mm
        out[..., 1] = s * p[..., 0] + c * p[..., 1] + self.ty_mm
        return out

    def to_base(self, xy: npt.ArrayLike) -> FloatArray:
        """Points (..., 2) [mm] from the instrument frame into the base frame."""
        p = np.asarray(xy, dtype=np.float64)
        if self.is_identity:
            return p.copy()
        c, s = math.cos(self.theta_rad), math.sin(self.theta_rad)
        dx, dy = p[..., 0] - self.tx_mm, p[..., 1] - self.ty_mm
        out = np.empty_like(p)
        out[..., 0] = c * dx + s * dy
        out[..., 1] = -s * dx + c * dy
        return out

    def to_dict(self) -> dict[str, float]:
        return {"theta_rad": self.theta_rad, "tx_mm": self.tx_mm, "ty_mm": self.ty_mm}

    @classmethod
    def from_dict(cls, d: dict) -> Placement:
        return cls(float(d["theta_rad"]), float(d["tx_mm"]), float(d["ty_mm"]))

    def text(self) -> str:
        """One line: the angle [deg] and the base origin's place in the instrument frame [mm]."""
        return (
            f"turned {math.degrees(self.theta_rad) % 360.0:.6f}°, the base origin at "
            f"({self.tx_mm:.4f}, {self.ty_mm:.4f}) mm ({math.hypot(self.tx_mm, self.ty_mm) / 1000:.3f} m away)"
        )


def layout_rotation(uv_from: npt.ArrayLike, uv_to: npt.ArrayLike) -> float:
    """The turn [rad] of the rigid fit that maps the point layout ``uv_from`` (K, 2) onto ``uv_to``
    (K, 2) [mm] (K = 2: the turn of the line from point 1 to point 2; K = 1: 0, a point has no turn)."""
    a = np.asarray(uv_from, dtype=np.float64).reshape(-1, 2)
    b = np.asarray(uv_to, dtype=np.float64).reshape(-1, 2)
    if a.shape[0] < 2:
        return 0.0
    if a.shape[0] == 2:
        da, db = a[1] - a[0], b[1] - b[0]
        return math.remainder(math.atan2(db[1], db[0]) - math.atan2(da[1], da[0]), 2 * math.pi)
    a, b = a - a.mean(axis=0), b - b.mean(axis=0)
    return math.atan2(
        float(np.sum(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0])), float(np.sum(a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1]))
    )


def platform_points(poses: npt.ArrayLike, uv_mm: npt.ArrayLike) -> FloatArray:
    """The points at platform coordinates ``uv_mm`` (K, 2) [mm] for platform poses (n, 3) [mm, mm, rad]
    in the same frame: shape (n, K, 2) [mm]. Written out term by term so that the paper's points
    (0, 0) and (100, 0) come out bit for bit as Eq. 12's O1' = M and O2' = M + 100 e(phi)."""
    p, _ = as_batch(poses, 3, "poses")
    uv = np.asarray(uv_mm, dtype=np.float64).reshape(-1, 2)
    c, s = np.cos(p[:, 2])[:, None], np.sin(p[:, 2])[:, None]
    out = np.empty((p.shape[0], uv.shape[0], 2))
    out[..., 0] = p[:, 0:1] + (c * uv[:, 0] - s * uv[:, 1])
    out[..., 1] = p[:, 1:2] + (s * uv[:, 0] + c * uv[:, 1])
    return out


@dataclass(frozen=True)
class InstrumentSetup:
    """An instrument where it stands (``placement``) with its points where they sit (``uv_mm``,
    (K, 2) [mm], the actual mounts; default: the file's nominal ones)."""

    instrument: Instrument
    placement: Placement = Placement()
    uv_mm: tuple[tuple[float, float], ...] | None = None

    def __post_init__(self) -> None:
        uv = self.instrument.points if self.uv_mm is None else tuple((float(u), float(v)) for u, v in self.uv_mm)
        if len(uv) != self.instrument.n_points:
            raise InputError(f"setup: {len(uv)} mounts for an instrument of {self.instrument.n_points} points")
        for k, (u, v) in enumerate(uv):
            if not (math.isfinite(u) and math.isfinite(v) and math.hypot(u, v) <= MAX_MOUNT_MM):
                raise InputError(f"setup: point {k + 1}'s mount ({u!r}, {v!r}) mm is not on a platform")
        object.__setattr__(self, "uv_mm", uv)

    @property
    def uv(self) -> FloatArray:
        """The mounts, shape (K, 2) [mm]."""
        return np.array(self.uv_mm, dtype=np.float64).reshape(-1, 2)

    def points_of(self, poses: npt.ArrayLike) -> FloatArray:
        """What the instrument reads, noise-free, for platform poses (n, 3) in the base frame [mm, mm,
        rad]: shape (n, K, 2) [mm] in the instrument's frame."""
        return self.placement.to_instrument(platform_points(poses, self.uv))

    def tool_points(self, poses: npt.ArrayLike) -> FloatArray:
        """The tool pose in the instrument frame for base-frame platform poses (n, 3): shape (n, 3) [mm,
        mm, rad]: point 1, and the platform's orientation as the instrument reads it with the file's
        nominal layout (K >= 2: the points' direction less the nominal one, so the mounts' own turn is
        in it; K = 1: the platform's, which it does not read)."""
        p, _ = as_batch(poses, 3, "poses")
        xy = self.points_of(p)[:, 0]
        turn = layout_rotation(self.instrument.uv_mm, self.uv)
        return np.column_stack([xy, wrap_angle(p[:, 2] + self.placement.theta_rad + turn)])

    def to_dict(self) -> dict:
        return {"placement": self.placement.to_dict(), "points_uv_mm": [list(p) for p in self.uv_mm or ()]}

    def text(self) -> str:
        """One line: the placement and the mounts."""
        mounts = ", ".join(f"({u:.4f}, {v:.4f})" for u, v in self.uv_mm or ())
        where = "in the base frame" if self.placement.is_identity else self.placement.text()
        return f"instrument {self.instrument.name!r} {where}; points at {mounts} mm on the platform"


def pose_sigma(instrument: Instrument, uv_mm: npt.ArrayLike | None = None) -> FloatArray | None:
    """The σ (3,) [mm, mm, rad] of one platform pose (x, y, phi) that ``instrument``'s points give with
    mounts ``uv_mm`` (K, 2) (default its nominal ones), from the file's σ (the mean of its axes): the
    weight of every fit. K = 1: phi is not measured (σ inf). K = 2: Eq. 12's, point 1 and the direction
    to point 2; K >= 3: the rigid fit's. None for the paper's tracker: the fits keep the weight every
    shipped model was computed with (``measure.FIT_POSE_SIGMA``, its axes' σ rounded to 1.06 µm)."""
    if instrument == DEFAULT_INSTRUMENT and uv_mm is None:
        return None
    s = float(np.mean(instrument.sigma))
    w = instrument.uv_mm if uv_mm is None else np.asarray(uv_mm, dtype=np.float64).reshape(-1, 2)
    k = w.shape[0]
    if k == 1:
        return np.array([s, s, np.inf])
    if k == 2:
        s_phi = orientation_sigma_rad(s, float(np.hypot(*(w[1] - w[0]))))
        s_pos = math.hypot(s, float(np.hypot(*w[0])) * s_phi)
    else:
        c = w.mean(axis=0)
        s_phi = s / math.sqrt(float(np.sum((w - c) ** 2)))
        s_pos = math.sqrt(s**2 / k + float(np.sum(c**2)) * s_phi**2)
    return np.array([s_pos, s_pos, s_phi])


def draw_setup(instrument: Instrument, seed: int | Sequence[int] | None) -> InstrumentSetup:
    """A lab's setup of ``instrument``, drawn as a preset draws a robot's errors: an instrument-frame
    instrument ``LAB_DISTANCE_MM`` from the robot at any angle and any bearing (a base-frame one stands at
    the identity), every point ``LAB_MOUNT_ERROR_MM`` off its nominal mount in a random direction."""
    rng = np.random.default_rng(seed)
    placement = Placement()
    if instrument.frame == "instrument":
        theta, bearing = rng.uniform(0.0, 2.0 * math.pi, size=2)
        dist = rng.uniform(*LAB_DISTANCE_MM)
        placement = Placement(float(theta), float(dist * math.cos(bearing)), float(dist * math.sin(bearing)))
    k = instrument.n_points
    size = rng.uniform(*LAB_MOUNT_ERROR_MM, size=k)
    ang = rng.uniform(0.0, 2.0 * math.pi, size=k)
    uv = instrument.uv_mm + np.column_stack([size * np.cos(ang), size * np.sin(ang)])
    return InstrumentSetup(instrument, placement, tuple((float(u), float(v)) for u, v in uv))


def parse_placement(text: str) -> Placement:
    """``THETA_DEG,TX_MM,TY_MM`` (the ``--placement`` option) as a placement."""
    parts = text.split(",")
    if len(parts) != 3 or not all(DECIMAL.fullmatch(p) and math.isfinite(float(p)) for p in parts):
        raise InputError(f"--placement: expected THETA_DEG,TX_MM,TY_MM (three finite ASCII numbers), got {text[:80]!r}")
    theta_deg, tx, ty = (float(p) for p in parts)
    return Placement(math.radians(theta_deg), tx, ty)


def simulated_setup(
    instrument: Instrument, seed: int | Sequence[int] | None, placement: str | None = None
) -> InstrumentSetup:
    """The setup a simulated campaign reads with: :func:`draw_setup` of ``seed``, at ``placement``
    (``THETA_DEG,TX_MM,TY_MM``) when given. The paper's layout in the base frame stays exact (SPEC §6)."""
    if instrument.paper_layout and placement is None:
        return InstrumentSetup(instrument)
    drawn = draw_setup(instrument, seed)
    if placement is None:
        return drawn
    return InstrumentSetup(instrument, parse_placement(placement), drawn.uv_mm)


def platform_poses(points: npt.ArrayLike, uv_mm: npt.ArrayLike, phi: npt.ArrayLike | None = None) -> FloatArray:
    """The platform poses (n, 3) [mm, mm, rad] whose points at ``uv_mm`` (K, 2) are ``points`` (n, K, 2)
    [mm], in the points' frame. K = 2: point 1 and the direction to point 2 less the layout's (Eq. 12
    generalised); K >= 3: the least-squares rigid fit of the layout to the points; K = 1 reads no
    orientation: ``phi`` (n,) [rad] places the point and is the poses' phi."""
    b = np.asarray(points, dtype=np.float64)
    w = np.asarray(uv_mm, dtype=np.float64).reshape(-1, 2)
    k = w.shape[0]
    if b.ndim != 3 or b.shape[1:] != (k, 2):
        raise InputError(f"points: shape {np.shape(points)}, expected (n, {k}, 2)")
    if k == 1:
        if phi is None:
            raise InputError("a one-point instrument measures no orientation: give phi to place its point")
        ang = np.asarray(phi, dtype=np.float64).reshape(-1)
    elif k == 2:
        d, dw = b[:, 1] - b[:, 0], w[1] - w[0]
        ang = np.arctan2(d[:, 1], d[:, 0]) - math.atan2(dw[1], dw[0])
    else:
        bb, ww = b - b.mean(axis=1)[:, None], w - w.mean(axis=0)
        cross = np.sum(ww[None, :, 0] * bb[..., 1] - ww[None, :, 1] * bb[..., 0], axis=1)
        dot = np.sum(ww[None, :, 0] * bb[..., 0] + ww[None, :, 1] * bb[..., 1], axis=1)
        ang = np.arctan2(cross, dot)
    ang = np.arctan2(np.sin(ang), np.cos(ang))
    ref = b[:, 0] if k <= 2 else b.mean(axis=1)
    anchor = w[0] if k <= 2 else w.mean(axis=0)
    c, s = np.cos(ang), np.sin(ang)
    xy = np.column_stack([ref[:, 0] - (c * anchor[0] - s * anchor[1]), ref[:, 1] - (s * anchor[0] + c * anchor[1])])
    return np.column_stack([xy, ang])


class SimulatedInstrument:
    """An instrument of a setup reading its points with Gaussian noise of the file's σ per axis
    (``sigma_mm``, (2,) [mm], overrides it; 0 for an ideal one). seed: the noise stream (anything
    ``numpy.random.default_rng`` accepts)."""

    def __init__(
        self,
        setup: InstrumentSetup,
        seed: int | Sequence[int] | np.random.SeedSequence | None = 0,
        sigma_mm: npt.ArrayLike | None = None,
    ):
        self.setup = setup
        sigma = setup.instrument.sigma if sigma_mm is None else np.asarray(sigma_mm, dtype=np.float64)
        if sigma.shape != (2,) or not np.all(np.isfinite(sigma) & (sigma >= 0)):
            raise InputError(f"sigma_mm must be two finite values >= 0, got {sigma_mm!r}")
        self.sigma_mm = sigma
        self._rng = np.random.default_rng(seed)

    @property
    def instrument(self) -> Instrument:
        return self.setup.instrument

    def reseed(self, seed: int | Sequence[int] | np.random.SeedSequence | None) -> None:
        """Restart the noise stream."""
        self._rng = np.random.default_rng(seed)

    def read_tool(self, poses: npt.ArrayLike) -> FloatArray | None:
        """What the instrument reads at the tool for base-frame platform poses (n, 3): (n, 3) [mm, mm, rad]
        in its frame, point 1 and the orientation from its points with the file's layout (one noise draw,
        :meth:`measure_points`); phi NaN for a one-point instrument, which reads none."""
        pts = self.measure_points(poses)
        xy = pts[:, 0]
        if self.instrument.n_points == 1:
            return np.column_stack([xy, np.full(len(xy), np.nan)])
        return np.column_stack([xy, platform_poses(pts, self.instrument.uv_mm)[:, 2]])

    def measure(self, pose: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
        """One pose (3,) read as the paper's tracker's two points would give it (the cell's interface,
        ``RobotCell.move``): point 1 and a point 100 mm along the orientation read, in the instrument's
        frame, each (2,) [mm]. A one-point instrument's second point is along the frame's x axis (it reads
        no orientation: ``reads_orientation`` is False)."""
        tool = self.read_tool(np.asarray(pose, dtype=np.float64).reshape(1, 3))
        assert tool is not None
        if not math.isfinite(tool[0, 2]):
            tool[0, 2] = 0.0
        m1, m2 = pose_points(tool)
        return m1[0], m2[0]

    @property
    def reads_orientation(self) -> bool:
        return self.instrument.n_points >= 2

    def measure_points(self, poses: npt.ArrayLike) -> FloatArray:
        """Measured points for platform poses (n, 3) in the base frame [mm, mm, rad]: shape (n, K, 2) [mm]
        in the instrument frame. Noise is one (n, K, 2) draw [pose, point, axis] (for the paper's
        tracker the draw of :class:`~fourrrr.measure.tracker.LaserTracker`)."""
        clean = self.setup.points_of(poses)
        return clean + self._rng.standard_normal(clean.shape) * self.sigma_mm
