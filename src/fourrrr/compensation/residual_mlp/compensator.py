"""The residual-mlp compensator: geometric compensation plus the learned residual model."""

from __future__ import annotations

import io
import os
import platform
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from fourrrr.calibration import EPS_SCALE_RAD
from fourrrr.compensation.base import robot_record
from fourrrr.compensation.geometric import GeometricCompensator
from fourrrr.compensation.model_files import read_model_file, write_model_file
from fourrrr.compensation.residual_mlp.domain import Domain, Support
from fourrrr.compensation.residual_mlp.features import (
    JointFeatures,
    approach_direction,
    dalpha_transfer,
    is_directed,
    joint_scatter_gain,
    link_angles,
    pose_in_scale_mm,
    pose_inputs,
)
from fourrrr.compensation.residual_mlp.network import POSE_OUT_SCALE, ensemble_forward, noise_weights, torch_module
from fourrrr.compensation.residual_mlp.schema import KIND, VARIANTS, WEIGHTS_FORMAT
from fourrrr.errors import InputError
from fourrrr.io.model_file import InstrumentRecord
from fourrrr.model.description import RobotDescription
from fourrrr.model.geometry import GEOMETRY_VERSION, Geometry
from fourrrr.model.kinematics import WorkspaceError, alpha_columns, as_batch, home_command, inverse

PREDISTORT_TOL_MM = 1e-7  # the pre-distortion fixed point is reached when a step moves less [mm]
PREDISTORT_MAX_ITER = 30
# a direction-dependent model's commands and the directions they move the joints in are solved
# together: directions from the commands, commands for those directions, until the directions
# stand (a compensation of tens of µrad flips only a joint that barely moves; two passes suffice)
DIRECTION_PASSES = 4
#: How each target is approached (``command(..., approach=)``): ``home`` — the robot returns to the
#: nominal home command before every target, as a calibration campaign and ``evaluate`` move;
#: ``previous`` — row i from row i-1's command (row 0 from home), a targets file run in order.
#: An array of commands (n_chains,) or (m, n_chains) [rad] gives each row's start itself.
APPROACHES = ("home", "previous")


class LearnedCompensator:
    """Geometric compensation of a (re-)identified geometry plus a learned residual model.

    ``command(targets)`` pre-distorts each target to the fixed point ``x + e(x) = target`` of the
    ensemble-mean predicted error ``e`` (iterated until the change is below 1e-7 mm), then
    commands the inverse kinematics of the geometry at ``x``. Any robot: ``geometry.robot``, its n
    chains each with their network (structured variant).

    A model whose basis has the backlash column (``direction_dependent``) predicts the error of a
    pose from each joint's approach direction too, so its command for a target depends on where the
    robot comes from: ``command(targets, approach=)`` (:data:`APPROACHES`; default home).
    """

    kind = KIND

    @property
    def robot(self) -> RobotDescription:
        """The robot it commands: its geometry's."""
        return self.geometry.robot

    def __init__(
        self,
        geometry: Geometry,
        variant: str,
        params: dict[str, Any],
        features: JointFeatures | None,
        meta: dict | None = None,
        mode: int = 1,
        domain: Domain | Support | None = None,
        *,
        covariance: npt.NDArray[np.float64] | None = None,
        residual_sigma: npt.ArrayLike | None = None,
        joint_sigma: float | None = None,
    ):
        if variant not in VARIANTS:
            raise InputError(f"variant must be one of {', '.join(VARIANTS)}, got {variant!r}")
        self.geometry = geometry
        self.variant = variant
        self.params = params
        self.features = features
        self.meta = dict(meta or {})
        self.mode = mode
        self.base = GeometricCompensator(geometry, mode)
        # the structured model's parameter covariance (scaled geometry, coef) and the per-DOF scatter
        # its fit left [mm, mm, rad]: with the ensemble spread, its predictive σ (None: not known)
        self.covariance = covariance
        self.residual_sigma = None if residual_sigma is None else np.asarray(residual_sigma, dtype=np.float64)
        # the servos' scatter [rad], carried to x and y through the kinematics in place of residual_sigma's
        # constant x, y (None: those stand)
        self.joint_sigma = joint_sigma
        self.domain: Domain | Support | None = None
        self.fallback: Any = None
        if domain is not None:  # where the model commands, and what commands elsewhere (its fallback)
            self.domain = domain
            self.fallback = (
                domain.fallback if isinstance(domain, Support) else GeometricCompensator(domain.fallback, self.mode)
            )

    @property
    def n_members(self) -> int:
        return int(self.params["w1"].shape[0])

    @property
    def direction_dependent(self) -> bool:
        """Whether the model's joint error depends on each joint's approach direction (backlash)."""
        return is_directed(self.features)

    @property
    def home_command(self) -> npt.NDArray[np.float64]:
        """The nominal home command, shape (n_chains,) [rad], where a campaign's robot returns before each pose."""
        return home_command(Geometry.nominal(self.robot), mode=self.mode)

    def approach_line(self, approach: str | npt.ArrayLike = "home") -> str:
        """One line saying how the commands take the approach."""
        if not self.direction_dependent:
            return "approach: this model does not depend on it (no backlash term chosen)"
        if isinstance(approach, str):
            return {
                "home": "approach: every target from home (the robot returns home before each move)",
                "previous": "approach: each row from the previous row's command (row 1 from home)",
            }[self._check_approach(approach)]
        return "approach: each row from its given start command"

    @staticmethod
    def _check_approach(approach: str) -> str:
        if approach not in APPROACHES:
            raise InputError(f"approach must be one of {', '.join(APPROACHES)} or start commands, got {approach!r}")
        return approach

    def _directions(self, poses: npt.NDArray[np.float64]) -> npt.NDArray[np.float64] | None:
        """A direction-dependent model's approach directions (m, n) at poses (m, 3) reached from home
        (the geometry's commands there against the nominal home command); None for any other model."""
        if not self.direction_dependent:
            return None
        return approach_direction(inverse(self.geometry, poses, mode=self.mode), self.home_command[None, :])

    def predict_members(
        self, poses: npt.ArrayLike, direction: npt.NDArray[np.float64] | None = None
    ) -> npt.NDArray[np.float64]:
        """Each member's predicted residual at poses (m, 3), each joint approached in ``direction``
        (m, n) (a direction-dependent model; None: from home): shape (E, m, 3) [mm, mm, rad]."""
        torch = torch_module()
        p, _ = as_batch(poses, 3, "poses")
        with torch.no_grad():
            if self.variant == "structured":
                assert self.features is not None
                s = self._directions(p) if direction is None and self.direction_dependent else direction
                phi = self.features(link_angles(self.geometry, p), s)
                eps = (
                    ensemble_forward("structured", self.params, torch.tensor(phi)).numpy() * EPS_SCALE_RAD
                )  # (E, m, n)
                return np.einsum("nic,enc->eni", dalpha_transfer(self.geometry, p), eps)
            y = ensemble_forward("pose", self.params, torch.tensor(pose_inputs(p, self.geometry))).numpy()
            return y * POSE_OUT_SCALE

    def predict_error(
        self, poses: npt.ArrayLike, direction: npt.NDArray[np.float64] | None = None
    ) -> npt.NDArray[np.float64]:
        """Ensemble-mean predicted residual, (m, 3) [mm, mm, rad] (``direction``: as :meth:`predict_members`)."""
        return self.predict_members(poses, direction).mean(axis=0)

    def predict_std(
        self, poses: npt.ArrayLike, direction: npt.NDArray[np.float64] | None = None
    ) -> npt.NDArray[np.float64]:
        """Ensemble spread (predictive std) of the residual, (m, 3) [mm, mm, rad]."""
        return self.predict_members(poses, direction).std(axis=0, ddof=1 if self.n_members > 1 else 0)

    def predict_sigma(
        self, target_poses: npt.ArrayLike, approach: str | npt.ArrayLike = "home"
    ) -> npt.NDArray[np.float64]:
        """Predictive σ of the true pose error after commanding targets (m, 3): shape (m, 3) [mm, mm, rad].

        Where the model commands: the parameter covariance carried to the pose (structured), the
        ensemble's spread and the scatter the fit left (in x and y, where ``joint_sigma`` is known,
        the servos' scatter through the kinematics at each target), in quadrature; where the fallback commands,
        the fallback's cross-validated error; blended by the domain's weight (variances). ``approach``: as
        :meth:`command`'s, for a model with the backlash term (the σ of the moves it commands)."""
        t, _ = as_batch(target_poses, 3, "target_poses")
        w = np.ones(len(t)) if self.domain is None else self.domain.weight(t)
        var = np.zeros((len(t), 3))
        inside = w > 0.0
        if inside.any():
            if self.direction_dependent:  # the poses its commands aim at, and the directions they move in
                _, directions, aimed = self._solve(t, approach)
                assert directions is not None and aimed is not None  # a direction-dependent model has rows inside
                s, x = directions[inside], aimed
            else:
                s, x = None, _rows_of(inside, t, lambda: self.predistort(t[inside]))
            v = self.predict_std(x, s) ** 2 if self.n_members > 1 else np.zeros_like(x)
            if self.residual_sigma is not None:
                r = np.broadcast_to(self.residual_sigma[None, :] ** 2, v.shape).copy()
                if self.joint_sigma is not None:
                    r[:, :2] = (self.joint_sigma * joint_scatter_gain(self.geometry, x)[:, :2]) ** 2
                v = v + r
            if self.covariance is not None and self.covariance.size and self.features is not None:
                from fourrrr.calibration.reidentify import pose_jacobian

                g = pose_jacobian(self.geometry, x, self.features(link_angles(self.geometry, x), s))
                v = v + np.einsum("mip,pq,miq->mi", g, self.covariance, g)
            var[inside] = v
        sigma_f = None if self.domain is None else getattr(self.domain, "fallback_sigma", None)
        if sigma_f is not None:
            var = w[:, None] * var + (1.0 - w[:, None]) * np.asarray(sigma_f)[None, :] ** 2
        return np.sqrt(var)

    def predistort(
        self, targets: npt.NDArray[np.float64], direction: npt.NDArray[np.float64] | None = None
    ) -> npt.NDArray[np.float64]:
        """The poses x (m, 3) whose predicted error carries them onto ``targets`` (m, 3), each joint
        approached in ``direction`` (m, n) (a direction-dependent model; None: from home)."""
        x = targets.copy()
        arc = self.geometry.orientation_arc_mm_per_rad
        for _ in range(PREDISTORT_MAX_ITER):
            new = targets - self.predict_error(x, direction)
            change = np.max(np.hypot(new[:, 0] - x[:, 0], new[:, 1] - x[:, 1]) + np.abs(new[:, 2] - x[:, 2]) * arc)
            x = new
            if change < PREDISTORT_TOL_MM:
                break
        return x

    def command(
        self, target_poses: npt.ArrayLike, approach: str | npt.ArrayLike = "home", first: npt.ArrayLike | None = None
    ) -> npt.NDArray[np.float64]:
        """Commands (n_chains,) or (m, n_chains) [rad] for targets (3,) or (m, 3) [mm, mm, rad], each
        approached as ``approach`` says (:data:`APPROACHES`, or start commands (n_chains,) or (m, n_chains)
        [rad]); ``first``: with ``"previous"``, the command row 0 comes from (default: the nominal home
        command). A model without the backlash term commands the same whatever the approach."""
        t, single = as_batch(target_poses, 3, "target_poses")
        c = self._solve(t, approach, first)[0]
        return c[0] if single else c

    def _solve(
        self, t: npt.NDArray[np.float64], approach: str | npt.ArrayLike, first: npt.ArrayLike | None = None
    ) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64] | None, npt.NDArray[np.float64] | None]:
        """The commands (m, n) for targets t (m, 3) approached as ``approach`` says, the directions (m, n)
        they move the joints in (None for a model without the backlash term), and the pre-distorted poses
        of the rows the model commands (:meth:`_blend`): directions from the commands, commands for
        those directions, until the directions stand."""
        start = None if isinstance(approach, str) else self._start_commands(approach, len(t))
        if isinstance(approach, str):
            self._check_approach(approach)
        if not self.direction_dependent:
            c, x = self._blend(t, None)
            return c, None, x
        home = self.home_command
        head = home if first is None else self._start_commands(first, 1)[0]
        s = np.zeros((len(t), self.geometry.n_chains))
        c, x = self._blend(t, s)  # centred: the first guess of where the commands lie
        for _ in range(DIRECTION_PASSES):
            if start is not None:
                origin = start
            elif approach == "home":
                origin = np.broadcast_to(home, c.shape)
            else:  # previous: each row from the row before, the first from ``first`` (home)
                origin = np.vstack([head[None, :], c[:-1]])
            new = approach_direction(c, origin)
            if np.array_equal(new, s):
                break
            s = new
            c, x = self._blend(t, s)
        return c, s, x

    def _start_commands(self, approach: npt.ArrayLike, m: int) -> npt.NDArray[np.float64]:
        """Given start commands, (m, n_chains) [rad] (one row broadcast to every target)."""
        n = self.geometry.n_chains
        a = np.asarray(approach, dtype=np.float64)
        rows, _ = as_batch(a, n, "approach", columns=alpha_columns(n))
        if rows.shape[0] == 1:
            rows = np.repeat(rows, m, axis=0)
        if rows.shape[0] != m:
            raise InputError(f"approach: {rows.shape[0]} start commands for {m} targets")
        return rows

    def _blend(
        self, t: npt.NDArray[np.float64], s: npt.NDArray[np.float64] | None
    ) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64] | None]:
        """The learned commands (m, n) for targets t (m, 3), blended with the fallback's outside the
        domain, and the pre-distorted poses (k, 3) of the k rows the model commands (None: none);
        ``s`` (m, n) the approach directions of a direction-dependent model."""
        w = np.ones(len(t)) if self.domain is None else self.domain.weight(t)
        out = np.zeros((len(t), self.geometry.n_chains))  # rows of weight 0 stay 0 in the learned share below
        inside = w > 0.0
        x = None
        if inside.any():
            si = None if s is None else s[inside]
            x = _rows_of(inside, t, lambda: self.predistort(t[inside], si))
            out[inside] = _rows_of(inside, t, lambda: self.base.command(x))
        part = w < 1.0
        if part.any():
            fallback = self.fallback
            if fallback is None:
                raise RuntimeError("a domain weight below 1 without a fallback: a domain always sets one")
            wp = w[part, None]
            out[part] = wp * out[part] + (1.0 - wp) * _rows_of(part, t, lambda: fallback.command(t[part]))
        return out, x

    # --- files ---
    def weights_bytes(self) -> bytes:
        torch = torch_module()
        buf = io.BytesIO()
        state = {k: v.detach().cpu().contiguous() for k, v in sorted(self.params.items())}
        if self.covariance is not None:
            state["reid_cov"] = torch.tensor(np.ascontiguousarray(self.covariance, dtype=np.float64))
        torch.save(dict(sorted(state.items())), buf)
        return buf.getvalue()

    def save(self, path: str | os.PathLike, instrument: InstrumentRecord | None = None) -> Path:
        """Write the weights (``<stem>-<sha16>.pt``) then ``<stem>.json``, both atomically (see
        ``compensation.write_model_file``; ``instrument``: the one it was calibrated with, default the
        paper's tracker); returns the weights path."""
        import torch

        import fourrrr

        path = Path(path)
        if path.suffix != ".json":
            path = path.with_suffix(".json")
        payload = {
            "variant": self.variant,
            "weights_format": WEIGHTS_FORMAT,
            "geometry": self.geometry.to_dict(),
            "geometry_version": GEOMETRY_VERSION,
            "mode": self.mode,
            "domain": None if self.domain is None else self.domain.to_dict(),
            "uncertainty_model": {
                "residual_sigma_mm_mm_rad": None if self.residual_sigma is None else self.residual_sigma.tolist(),
                "joint_sigma_rad": self.joint_sigma,
                "covariance": "reid_cov in the weights file: (scaled geometric errors [mm], coef [EPS_SCALE_RAD])"
                if self.covariance is not None
                else None,
            },
            "features": self.features.to_dict()
            if self.features is not None
            else {"kind": "pose", "input": "(x, y, r phi) / pose_in_scale_mm, r the mean platform radius"},
            "normalisation": {
                "eps_scale_rad": EPS_SCALE_RAD,
                "pose_out_scale": POSE_OUT_SCALE.tolist(),
                "pose_in_scale_mm": pose_in_scale_mm(self.geometry),
                "noise_weights": noise_weights().tolist(),
            },
            "architecture": {
                "members": self.n_members,
                "hidden": int(self.params["w1"].shape[-1]),
                "activation": "tanh",
                "linear_skip": True,
                "shapes": {k: list(v.shape) for k, v in sorted(self.params.items())},
            },
            "versions": {
                "torch": torch.__version__,
                "numpy": np.__version__,
                "fourrrr": fourrrr.__version__,
                "python": platform.python_version(),
            },
            **{k: v for k, v in self.meta.items() if k not in ("variant",)},
        }
        write_model_file(
            path,
            KIND,
            payload,
            sidecars={"weights_file": (".pt", self.weights_bytes())},
            robot=robot_record(self.geometry.robot),
            instrument=instrument,
        )
        return path.parent / read_model_file(path, KIND)[1]["weights_file"]


def _rows_of(
    mask: npt.NDArray[np.bool_], targets: npt.NDArray[np.float64], call: Callable[[], npt.NDArray[np.float64]]
) -> npt.NDArray[np.float64]:
    """``call()``, a computation on ``targets[mask]``; an unreachable row is named as the caller's row."""
    try:
        return call()
    except WorkspaceError as exc:
        raise exc.of_rows(np.flatnonzero(mask), targets) from None
