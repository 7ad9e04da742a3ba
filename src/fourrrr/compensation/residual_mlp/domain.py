"""Where a learned model was trained, and the blend to the geometric fallback outside it.

:class:`Support` (the data-supported region, what training builds) and :class:`Domain` (the box of
the training poses, read from model files written before it).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any, cast

import numpy as np
import numpy.typing as npt

from fourrrr.model.geometry import Geometry

# measured poses sit within the robot's error (< 0.4 mm, < 0.3°) of the targets that were commanded,
# so the box of the measured poses is widened by this to contain those targets [mm] (phi: pad / r, r the
# robot's orientation_arc_mm_per_rad)
DOMAIN_PAD_MM = 0.5
# outside the training poses' box, blend to the fallback model over this distance [mm]; short, because
# the structured model's error grows fast out there (paper robot, corner of the box: 20 µm at 1 mm
# out, 50 µm at 2 mm, 250 µm at 5 mm, against ~70 µm for the fallback)
DOMAIN_RAMP_MM = 3.0


def _triple(values: Iterable[Any]) -> tuple[float, float, float]:
    """``tuple(map(float, values))``, typed as the (3,) box corner it is (its length is not checked here)."""
    return cast("tuple[float, float, float]", tuple(map(float, values)))


@dataclass(frozen=True)
class Domain:
    """Where a learned model was trained: the box of the training poses, and what to command outside.

    Inside the box the learned model commands; beyond it the command is blended (raised cosine
    over ``ramp_mm``, distance with phi counted as r phi, r the robot's ``orientation_arc_mm_per_rad``) into the inverse kinematics of
    ``fallback``, the calibrated geometric model (ours), which extrapolates gracefully. Measured: without this, the structured
    model on the paper robot leaves 9 mm errors at the corners of the 160 mm square (its re-identified
    geometry and joint-error terms trade off against each other where no pose constrained them).

    lo, hi: (3,) [mm, mm, rad].
    """

    lo: tuple[float, float, float]
    hi: tuple[float, float, float]
    fallback: Geometry
    ramp_mm: float = DOMAIN_RAMP_MM

    def weight(self, poses: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        """Weight of the learned model at poses (n, 3): 1 inside the box, 0 beyond the ramp, shape (n,)."""
        lo, hi = np.asarray(self.lo), np.asarray(self.hi)
        out = np.maximum(lo - poses, 0.0) + np.maximum(poses - hi, 0.0)
        out[:, 2] *= self.fallback.orientation_arc_mm_per_rad
        d = np.sqrt(np.sum(out**2, axis=1))
        return np.where(d >= self.ramp_mm, 0.0, 0.5 * (1.0 + np.cos(np.pi * np.minimum(d / self.ramp_mm, 1.0))))

    def to_dict(self) -> dict:
        return {
            "lo_mm_mm_rad": list(self.lo),
            "hi_mm_mm_rad": list(self.hi),
            "ramp_mm": self.ramp_mm,
            "fallback_geometry": self.fallback.to_dict(),
            "rule": "inside the box of the training poses: the learned model; beyond it, blended (raised cosine "
            "over ramp_mm, phi counted as r phi, r the robot's mean platform radius) into inverse kinematics of fallback_geometry",
        }

    @classmethod
    def from_dict(cls, d: dict) -> Domain:
        return cls(
            _triple(d["lo_mm_mm_rad"]),
            _triple(d["hi_mm_mm_rad"]),
            Geometry.from_dict(d["fallback_geometry"]),
            float(d["ramp_mm"]),
        )


# --- the data-supported domain (model files since the cross-validated structured model) -------

SUPPORT_MIN_MM = 1.0  # the ramp is at least this long, for a plan of one pose or repeats only [mm]


def fallback_payload(comp: Any) -> dict:
    """A fallback compensator's record: ``{"kind": ..., "payload": ...}``."""
    return {"kind": comp.kind, "payload": comp.to_payload()}


def fallback_from_payload(d: dict) -> Any:
    from fourrrr.compensation.geometric import GeometricCompensator
    from fourrrr.compensation.idw import IDWCompensator

    if d["kind"] == IDWCompensator.kind:
        return IDWCompensator.from_payload(d["payload"])
    return GeometricCompensator.from_payload(d["payload"])


def _hull(xy: npt.NDArray[np.float64]) -> npt.NDArray[np.float64] | None:
    """Counter-clockwise vertices (k, 2) of the convex hull of points (m, 2) [mm]; None when degenerate."""
    from scipy.spatial import ConvexHull, QhullError

    if len(xy) < 3:
        return None
    try:
        h = ConvexHull(xy)
    except QhullError:  # collinear or coincident points: no area to be inside of
        return None
    return xy[h.vertices]


def _distance_outside(poly: npt.NDArray[np.float64], q: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """Distance (n,) of points q (n, 2) to a convex polygon (k, 2, counter-clockwise); 0 inside [mm]."""
    a, b = poly, np.roll(poly, -1, axis=0)
    e = b - a  # (k, 2)
    rel = q[:, None, :] - a[None, :, :]  # (n, k, 2)
    cross = e[None, :, 0] * rel[..., 1] - e[None, :, 1] * rel[..., 0]
    inside = np.all(cross >= -1e-9 * np.linalg.norm(e, axis=1)[None, :], axis=1)
    t = np.clip(np.einsum("nkj,kj->nk", rel, e) / np.maximum(np.sum(e**2, axis=1), 1e-300)[None, :], 0.0, 1.0)
    d = np.sqrt(np.min(np.sum((rel - t[..., None] * e[None]) ** 2, axis=-1), axis=1))
    return np.where(inside, 0.0, d)


@dataclass(frozen=True)
class Support:
    """Where a learned model's data supports it: the convex hull of the targets it was trained on.

    A target's distance ``d`` to the hull of the training targets in (x, y), combined with its
    distance beyond their phi range counted as r phi (r the robot's ``orientation_arc_mm_per_rad``);
    weight 1 up to ``radius_mm``, a raised cosine to 0 at ``radius_mm + ramp_mm``; the rest is
    commanded by ``fallback`` (the geometric calibration + IDW), whose error the cross-validation
    measured as ``fallback_sigma`` (3,) [mm, mm, rad]. Radius and ramp are the plan's own largest
    nearest-neighbour spacing (20 mm on the paper's grid): a target within one data spacing of the
    hull is as supported as one between two poses (measured: a margin of 0.5 mm handed the edges of
    the 120 mm square, just outside the hull of 100 or 200 Halton poses, partly to a fallback ten
    times worse, and the dense-grid RMS rose from 8.4 to 15.2 µm and 6.8 to 17.5 µm). Not the nearest pose: an optimal plan
    puts its poses at the edges, and the physical model is sound between them (measured on
    ``optimal48``: a nearest-pose rule handed P1..P8 to a fallback that is worse there than no
    calibration). ``learned`` False: the cross-validation chose the fallback everywhere.

    points: (m, 3) [mm, mm, rad], the training targets (commanded, so a robot whose platform sits
    at a constant orientation offset keeps its learned model at the targets it was asked for).
    """

    points: npt.NDArray[np.float64]
    radius_mm: float
    ramp_mm: float
    fallback: Any
    fallback_sigma: tuple[float, float, float]
    learned: bool = True

    @classmethod
    def from_targets(
        cls, targets: npt.NDArray[np.float64], fallback: Any, fallback_sigma: npt.ArrayLike, learned: bool = True
    ) -> Support:
        pts = np.unique(np.asarray(targets, dtype=np.float64).reshape(-1, 3), axis=0)
        arc = fallback.geometry.orientation_arc_mm_per_rad
        ramp = SUPPORT_MIN_MM
        if len(pts) > 1:
            from scipy.spatial import cKDTree

            q = pts * np.array([1.0, 1.0, arc])
            # each target's nearest other target (the points are distinct: the first hit is itself);
            # a tree, not the m x m distance matrix, so that 100,000 targets need no 80 GB
            ramp = max(ramp, float(cKDTree(q).query(q, k=2)[0][:, 1].max()))
        sigma = _triple(np.asarray(fallback_sigma, dtype=np.float64))
        return cls(pts, max(DOMAIN_PAD_MM, ramp), ramp, fallback, sigma, learned)

    @property
    def fallback_geometry(self) -> Geometry:
        return self.fallback.geometry

    def distance(self, poses: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        """Distance beyond the training targets' hull and phi range, shape (n,) [mm]."""
        p = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
        arc = self.fallback.geometry.orientation_arc_mm_per_rad
        poly = _hull(self.points[:, :2])
        if poly is None:  # a line or a point of targets: the distance to the nearest one
            d_xy = np.min(np.hypot(*(p[:, None, :2] - self.points[None, :, :2]).transpose(2, 0, 1)), axis=1)
        else:
            d_xy = _distance_outside(poly, p[:, :2])
        lo, hi = self.points[:, 2].min(), self.points[:, 2].max()
        d_phi = (np.maximum(lo - p[:, 2], 0.0) + np.maximum(p[:, 2] - hi, 0.0)) * arc
        return np.hypot(d_xy, d_phi)

    def weight(self, poses: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        """Weight of the learned model at poses (n, 3): 1 within the support, 0 beyond the ramp, shape (n,)."""
        if not self.learned:
            return np.zeros(len(poses))
        x = np.clip((self.distance(poses) - self.radius_mm) / self.ramp_mm, 0.0, 1.0)
        return 0.5 * (1.0 + np.cos(np.pi * x))

    def to_dict(self) -> dict:
        return {
            "kind": "support",
            "points_mm_mm_rad": self.points.tolist(),
            "radius_mm": self.radius_mm,
            "ramp_mm": self.ramp_mm,
            "learned": self.learned,
            "fallback": fallback_payload(self.fallback),
            "fallback_sigma_mm_mm_rad": list(self.fallback_sigma),
            "rule": "weight 1 within radius_mm of the convex hull of the training targets in (x, y) and their phi range "
            "(phi counted as r phi), raised cosine to 0 at radius_mm + ramp_mm; the rest from the fallback compensator "
            "(learned false: the fallback everywhere)",
        }

    @classmethod
    def from_dict(cls, d: dict) -> Support:
        pts = np.asarray(d["points_mm_mm_rad"], dtype=np.float64).reshape(-1, 3)
        return cls(
            pts,
            float(d["radius_mm"]),
            float(d["ramp_mm"]),
            fallback_from_payload(d["fallback"]),
            _triple(d["fallback_sigma_mm_mm_rad"]),
            bool(d["learned"]),
        )
