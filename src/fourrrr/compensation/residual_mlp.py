"""Learned compensation: a torch MLP ensemble that predicts what the calibrated geometric model
gets wrong, and the compensator built on it (kind ``"residual-mlp"``).

Two formulations (``variant``):

- ``"structured"`` (ours, the strong one). The transmission and joint errors of a chain are
  functions of that chain's joint angle, so the model learns one scalar function per chain in
  joint space, ``eps_n(alpha_n)`` [rad], and carries it to the pose through the servo-weighted
  error-transfer matrix: ``r(pose) = Je_W(model, pose)[:, dalpha_n] · eps(alpha(pose))``.
  Each ``eps_n`` is an MLP on a generic Fourier basis of the chain's angle (half-range sines and
  cosines over the angle span seen in training, ``harmonics`` of them; no period of any preset is
  built in) plus a linear read-out of the same basis.

  A geometric calibration run on data with periodic joint errors absorbs part of them into
  wrong (mm-sized) geometric parameters, and relative to that model the residual is no longer a
  function of the joint angles alone (measured: 30 µm of misfit on robot ``paper#0``). So the
  structured variant first *re-identifies* the geometry jointly with a linear Fourier joint-error
  term (:func:`reidentify`: Gauss-Newton on the servo-compliant model, noise-weighted rows,
  Tikhonov on the absolute parameters), then trains the ensemble on the residual left by that
  geometry. The geometry saved with the model is the re-identified one.
- ``"pose"`` (the naive one): a plain MLP from the normalised pose (x, y, phi) to the pose
  residual of the calibrated geometric model (method ``"geometric"``).

Both are trained full batch (Adam, float64) on the measured poses with a loss weighted by the
tracker noise (``calibration.TRACKER_SIGMA_MM``, ``calibration.PHI_SIGMA_RAD``), with weight decay,
as an ensemble of ``ensemble`` members with different initialisations; the ensemble spread is the
predictive uncertainty.

Files: ``<stem>.json`` (a ``compensation.write_model_file`` document: geometry, features,
normalisation, architecture, training-data hash, versions, the weights file name and its
SHA-256; validated against :data:`PAYLOAD_SCHEMA` before use) and ``<stem>-<sha16>.pt`` (a
``torch.save`` of the state dict, content-addressed, loaded with ``weights_only=True``). Both are
written atomically, the weights first, so replacing a model never leaves a JSON whose weights
are gone. Training is deterministic: same data and
seed give byte-identical weights files.
"""

from __future__ import annotations

import hashlib
import io
import os
import platform
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np
import numpy.typing as npt

from fourrrr.determinism import single_threaded
from fourrrr.calibration.identification import PHI_SIGMA_RAD, TRACKER_SIGMA_MM, parameter_scale
from fourrrr.compensation.geometric import GeometricCompensator
from fourrrr.errors import ModelFileError
from fourrrr.io.model_file import read_model_file, read_sidecar, write_model_file
from fourrrr.model.error_model import transfer_matrix
from fourrrr.model.geometry import GEOMETRY_SCHEMA, GEOMETRY_VERSION, I_DALPHA, N_CHAINS, PARAMS_PER_CHAIN, Geometry
from fourrrr.model.kinematics import WorkspaceError, as_batch, chain_state, forward
from fourrrr.errors import InputError

KIND = "residual-mlp"
VARIANTS = ("structured", "pose")
WEIGHTS_FORMAT = 1
EPS_SCALE_RAD = 1e-3  # network output unit of the joint-space error [rad]
POSE_OUT_SCALE = np.array([1e-2, 1e-2, 1e-4])  # network output units of the pose residual [mm, mm, rad]
POSE_IN_SCALE_MM = 60.0  # pose inputs divided by this (phi counted as L3 mm per rad) [mm]
ANGLE_MARGIN = 0.1  # the Fourier basis spans the training angle range widened by this fraction each side
REID_ITER = 8
REID_RIDGE_GEOM = 1.0  # Tikhonov weight on the scaled geometric parameters (noise-weighted units)
REID_RIDGE_EPS = 1e-3  # Tikhonov weight on the linear Fourier coefficients [per unit of EPS_SCALE_RAD]
# measured poses sit within the robot's error (< 0.4 mm, < 0.3°) of the targets that were commanded,
# so the box of the measured poses is widened by this to contain those targets [mm] (phi: pad / L3)
DOMAIN_PAD_MM = 0.5
# outside the training poses' box, blend to the fallback model over this distance [mm]; short, because
# the structured model's error grows fast out there (paper robot, corner of the box: 20 µm at 1 mm
# out, 50 µm at 2 mm, 250 µm at 5 mm, against ~70 µm for the fallback)
DOMAIN_RAMP_MM = 3.0
PREDISTORT_TOL_MM = 1e-7
PREDISTORT_MAX_ITER = 30
_DALPHA_COLS = np.arange(N_CHAINS) * PARAMS_PER_CHAIN + I_DALPHA


MAX_MEMBERS = 64  # ensemble members a model file may ask for [-]
MAX_HIDDEN = 1024  # hidden units per network a model file may ask for [-]
MAX_HARMONICS = 64  # Fourier harmonics per chain a model file may ask for [-]


def _numbers(n: int | None = None) -> dict:
    return {"type": "array", "items": {"type": "number"}, **({"minItems": n, "maxItems": n} if n else {})}


#: JSON Schema of a residual-mlp payload: every field a loader reads, with its type and bounds.
PAYLOAD_SCHEMA: dict = {
    "type": "object",
    "required": ["variant", "weights_file", "weights_sha256", "weights_format", "geometry", "geometry_version",
                 "mode", "domain", "features", "normalisation", "architecture"],
    "properties": {
        "variant": {"enum": list(VARIANTS)},
        "weights_file": {"type": "string", "minLength": 1, "maxLength": 255},
        "weights_sha256": {"type": "string", "pattern": "^[0-9a-f]{64}$"},
        "weights_format": {"const": WEIGHTS_FORMAT},
        "geometry": GEOMETRY_SCHEMA,
        "geometry_version": {"const": GEOMETRY_VERSION},
        "mode": {"enum": [1, -1]},
        "domain": {"oneOf": [{"type": "null"}, {
            "type": "object", "required": ["lo_mm_mm_rad", "hi_mm_mm_rad", "ramp_mm", "fallback_geometry"],
            "properties": {"lo_mm_mm_rad": _numbers(3), "hi_mm_mm_rad": _numbers(3),
                           "ramp_mm": {"type": "number", "exclusiveMinimum": 0, "maximum": 1e3},
                           "fallback_geometry": GEOMETRY_SCHEMA, "rule": {"type": "string"}},
            "additionalProperties": False}]},
        "features": {"type": "object", "required": ["kind"], "properties": {
            "kind": {"enum": ["fourier-half-range", "pose"]},
            "harmonics": {"type": "integer", "minimum": 1, "maximum": MAX_HARMONICS},
            "lo_rad": _numbers(N_CHAINS), "hi_rad": _numbers(N_CHAINS), "input": {"type": "string"}}},
        "normalisation": {"type": "object"},
        "architecture": {"type": "object", "required": ["members", "hidden", "shapes"], "properties": {
            "members": {"type": "integer", "minimum": 1, "maximum": MAX_MEMBERS},
            "hidden": {"type": "integer", "minimum": 1, "maximum": MAX_HIDDEN},
            "shapes": {"type": "object", "additionalProperties": {
                "type": "array", "maxItems": 4, "items": {"type": "integer", "minimum": 1, "maximum": 4096}}}}},
        "versions": {"type": "object"},
        "training": {"type": "object"},
        "training_data_sha256": {"type": "string"},
        "uncertainty": {"type": "object"},
        "source": {"type": "object"},
    },
}


def noise_weights() -> npt.NDArray[np.float64]:
    """1/σ per pose DOF for the loss: tracker noise in x, y [1/mm] and Eq. 12's φ noise [1/rad]."""
    return np.array([1.0 / TRACKER_SIGMA_MM, 1.0 / TRACKER_SIGMA_MM, 1.0 / PHI_SIGMA_RAD])


# --- features -------------------------------------------------------------------------------

@dataclass(frozen=True)
class FourierFeatures:
    """Generic half-range Fourier basis of each chain's joint angle.

    ``u = (alpha - lo_n) / (hi_n - lo_n)``; features ``sin(pi k u), cos(pi k u)``, k = 1..harmonics,
    shape (..., 4, 2 harmonics). lo, hi: (4,) [rad], from the training angles.
    """

    harmonics: int
    lo: tuple[float, ...]
    hi: tuple[float, ...]

    @classmethod
    def from_angles(cls, alpha: npt.NDArray[np.float64], harmonics: int) -> "FourierFeatures":
        lo, hi = alpha.min(axis=0), alpha.max(axis=0)
        pad = ANGLE_MARGIN * (hi - lo) + 1e-3
        return cls(int(harmonics), tuple(float(v) for v in lo - pad), tuple(float(v) for v in hi + pad))

    @property
    def width(self) -> int:
        return 2 * self.harmonics

    def __call__(self, alpha: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        lo, hi = np.asarray(self.lo), np.asarray(self.hi)
        # outside the (padded) training span the basis is held at its edge value: a half-range
        # Fourier series continued past its interval is arbitrary, not an extrapolation
        u = np.clip((alpha - lo) / (hi - lo), 0.0, 1.0)
        w = np.pi * np.arange(1, self.harmonics + 1)
        return np.concatenate([np.sin(w * u[..., None]), np.cos(w * u[..., None])], axis=-1)

    def to_dict(self) -> dict:
        return {"kind": "fourier-half-range", "input": "link angle alpha_cmd + dalpha of the model [rad]",
                "harmonics": self.harmonics, "lo_rad": list(self.lo), "hi_rad": list(self.hi)}

    @classmethod
    def from_dict(cls, d: dict) -> "FourierFeatures":
        if d.get("kind") != "fourier-half-range":
            raise InputError(f"unknown feature kind {d.get('kind')!r}")
        return cls(int(d["harmonics"]), tuple(map(float, d["lo_rad"])), tuple(map(float, d["hi_rad"])))


@dataclass(frozen=True)
class Domain:
    """Where a learned model was trained: the box of the training poses, and what to command outside.

    Inside the box the learned model commands; beyond it the command is blended (raised cosine
    over ``ramp_mm``, distance with phi counted as L3 phi) into the inverse kinematics of
    ``fallback``, the calibrated geometric model (ours), which extrapolates gracefully. Measured: without this, the structured
    model on the paper robot leaves 9 mm errors at the corners of the 160 mm square (its re-identified
    geometry and joint-error terms trade off against each other where no pose constrained them).

    lo, hi: (3,) [mm, mm, rad].
    """

    lo: tuple[float, float, float]
    hi: tuple[float, float, float]
    fallback: Geometry
    ramp_mm: float = DOMAIN_RAMP_MM

    @classmethod
    def from_poses(cls, poses: npt.NDArray[np.float64], fallback: Geometry, ramp_mm: float = DOMAIN_RAMP_MM,
                   pad_mm: float = DOMAIN_PAD_MM) -> "Domain":
        """The box of measured poses (n, 3), widened by ``pad_mm`` (phi: pad_mm / L3)."""
        p = np.asarray(poses, dtype=np.float64)
        pad = np.array([pad_mm, pad_mm, pad_mm / fallback.L3_mm])
        return cls(tuple(map(float, p.min(axis=0) - pad)), tuple(map(float, p.max(axis=0) + pad)), fallback,
                   float(ramp_mm))

    def weight(self, poses: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        """Weight of the learned model at poses (n, 3): 1 inside the box, 0 beyond the ramp, shape (n,)."""
        lo, hi = np.asarray(self.lo), np.asarray(self.hi)
        out = np.maximum(lo - poses, 0.0) + np.maximum(poses - hi, 0.0)
        out[:, 2] *= self.fallback.L3_mm
        d = np.sqrt(np.sum(out ** 2, axis=1))
        return np.where(d >= self.ramp_mm, 0.0, 0.5 * (1.0 + np.cos(np.pi * np.minimum(d / self.ramp_mm, 1.0))))

    def to_dict(self) -> dict:
        return {"lo_mm_mm_rad": list(self.lo), "hi_mm_mm_rad": list(self.hi), "ramp_mm": self.ramp_mm,
                "fallback_geometry": self.fallback.to_dict(),
                "rule": "inside the box of the training poses: the learned model; beyond it, blended (raised cosine "
                        "over ramp_mm, phi counted as L3 phi) into inverse kinematics of fallback_geometry"}

    @classmethod
    def from_dict(cls, d: dict) -> "Domain":
        return cls(tuple(map(float, d["lo_mm_mm_rad"])), tuple(map(float, d["hi_mm_mm_rad"])),
                   Geometry.from_dict(d["fallback_geometry"]), float(d["ramp_mm"]))


def link_angles(model: Geometry, poses: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """The model's link angles alpha_n at poses (n, 3): shape (n, 4) [rad]."""
    return chain_state(model, poses).alpha


def dalpha_transfer(model: Geometry, poses: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """Je_W columns of the four joint offsets at poses: shape (n, 3, 4) [mm/rad, rad/rad]."""
    return transfer_matrix(model, poses, weighted=True)[:, :, _DALPHA_COLS]


# --- joint re-identification ----------------------------------------------------------------

@dataclass(frozen=True)
class Reidentification:
    geometry: Geometry
    coef: npt.NDArray[np.float64]  # (4, width) linear Fourier coefficients [EPS_SCALE_RAD]
    fit_rms: float  # noise-weighted RMS residual of the last linearised fit [-]
    iterations: int


def reidentify(start: Geometry, alpha_cmd: npt.NDArray[np.float64], measured: npt.NDArray[np.float64],
               features: FourierFeatures, iterations: int = REID_ITER, ridge_geom: float = REID_RIDGE_GEOM,
               ridge_eps: float = REID_RIDGE_EPS) -> Reidentification:
    """Geometry identified jointly with a linear per-chain Fourier joint error.

    Model: ``measured = forward(g(d), alpha_cmd + eps(alpha_cmd + dalpha))``, eps_n = Φ_n c_n.
    Gauss-Newton from ``start`` with noise-weighted rows and Tikhonov on the absolute (scaled)
    parameters and the Fourier coefficients, so the rank-deficient directions of a phi = 0 plan stay put.
    """
    scale = parameter_scale()
    w = noise_weights()
    model = start
    nf = features.width
    c = np.zeros(N_CHAINS * nf)
    fit = np.nan
    it = 0
    pen = np.concatenate([np.full(scale.size, ridge_geom), np.full(c.size, ridge_eps)])
    for it in range(1, iterations + 1):
        phi = features(alpha_cmd + model.dalpha[None, :])  # (n, 4, nf)
        eps = EPS_SCALE_RAD * np.einsum("ncf,cf->nc", phi, c.reshape(N_CHAINS, nf))
        pred = forward(model, alpha_cmd + eps, initial=measured)
        r = measured - pred
        jj = transfer_matrix(model, pred, weighted=True)
        je = EPS_SCALE_RAD * np.einsum("nic,ncf->nicf", jj[:, :, _DALPHA_COLS], phi).reshape(len(pred), 3, -1)
        a = np.concatenate([jj / scale[None, None, :], je], axis=-1) * w[None, :, None]
        a = a.reshape(-1, a.shape[-1])
        b = (r * w).reshape(-1)
        cur = np.concatenate([model.errors * scale, c])
        step = np.linalg.solve(a.T @ a + np.diag(pen), a.T @ b - pen * cur)
        fit = float(np.sqrt(np.mean((b - a @ step) ** 2)))
        model = model.with_errors(model.errors + step[:scale.size] / scale)
        c = c + step[scale.size:]
        if np.max(np.abs(step[:scale.size])) < 1e-8:
            break
    return Reidentification(model, c.reshape(N_CHAINS, nf), fit, it)


# --- torch ensembles ----------------------------------------------------------------------------

def _torch():
    import torch

    return torch


def _ensemble_params(kind: str, n_members: int, width: int, hidden: int, seed: int) -> dict[str, Any]:
    """Initial parameters of an ensemble, each member from its own generator (seed, member)."""
    torch = _torch()
    shape_out = (N_CHAINS,) if kind == "structured" else ()
    out_dim = 1 if kind == "structured" else 3
    w1, b1, w2, b2, lin = [], [], [], [], []
    for m in range(n_members):
        g = torch.Generator().manual_seed(int(seed) * 1000 + m)
        s1 = 1.0 / np.sqrt(width)
        w1.append((torch.rand(*shape_out, width, hidden, generator=g, dtype=torch.float64) * 2 - 1) * s1 * 2)
        b1.append((torch.rand(*shape_out, hidden, generator=g, dtype=torch.float64) * 2 - 1))
        # zero read-out: an untrained member predicts no error at all (no harm before it has learned)
        w2.append(torch.zeros(*shape_out, hidden, out_dim, dtype=torch.float64))
        b2.append(torch.zeros(*shape_out, out_dim, dtype=torch.float64))
        lin.append(torch.zeros(*shape_out, width, out_dim, dtype=torch.float64))
    return {"w1": torch.stack(w1), "b1": torch.stack(b1), "w2": torch.stack(w2), "b2": torch.stack(b2),
            "lin": torch.stack(lin)}


def _net(kind: str, params: dict[str, Any], x):
    """Ensemble forward. structured: x (n, 4, F) -> (E, n, 4); pose: x (n, F) -> (E, n, 3)."""
    torch = _torch()
    if kind == "structured":
        h = torch.tanh(torch.einsum("ncf,ecfh->ench", x, params["w1"]) + params["b1"][:, None])
        y = torch.einsum("ench,echo->enco", h, params["w2"]) + params["b2"][:, None]
        y = y + torch.einsum("ncf,ecfo->enco", x, params["lin"])
        # the linear Fourier joint error of the re-identification, fixed: the MLP learns what it misses
        return y[..., 0] + torch.einsum("ncf,cf->nc", x, params["prior"])[None]
    h = torch.tanh(torch.einsum("nf,efh->enh", x, params["w1"]) + params["b1"][:, None])
    return torch.einsum("enh,eho->eno", h, params["w2"]) + params["b2"][:, None] + torch.einsum(
        "nf,efo->eno", x, params["lin"])


def pose_inputs(poses: npt.NDArray[np.float64], model: Geometry) -> npt.NDArray[np.float64]:
    """Normalised pose inputs of the pose variant: (x, y, L3 phi) / POSE_IN_SCALE_MM, shape (n, 3)."""
    return np.column_stack([poses[:, 0], poses[:, 1], poses[:, 2] * model.L3_mm]) / POSE_IN_SCALE_MM


@dataclass
class Hyperparameters:
    """The residual MLP's training hyper-parameters: the one place their defaults live (the
    training script, the pipeline and the report study take them from here)."""

    epochs: int = 1500
    """full-batch Adam steps per ensemble"""
    ensemble: int = 5
    """ensemble members (different initialisations); their spread is the predictive uncertainty"""
    hidden: int = 16
    """hidden units per MLP"""
    harmonics: int = 12
    """Fourier harmonics of each chain's joint angle (structured variant)"""
    lr: float = 1e-2
    """Adam learning rate"""
    weight_decay: float = 1e-1
    """L2 penalty on the network weights (in units of the noise-weighted loss)"""


HYPERPARAMETERS = tuple(Hyperparameters.__dataclass_fields__)
DEFAULTS = Hyperparameters()


@dataclass
class TrainConfig(Hyperparameters):
    """One training run: hyper-parameters, variant, seed."""

    variant: str = "structured"
    seed: int = 0
    progress: bool = False

    def to_dict(self) -> dict:
        return {k: getattr(self, k) for k in ("variant", "ensemble", "hidden", "harmonics", "epochs", "lr",
                                              "weight_decay", "seed")}


def _train(kind: str, x: npt.NDArray[np.float64], jac: npt.NDArray[np.float64] | None, target: npt.NDArray[np.float64],
           cfg: TrainConfig, prior: npt.NDArray[np.float64] | None = None) -> tuple[dict[str, Any], float]:
    """Full-batch Adam on the noise-weighted squared residual plus weight decay. Returns params, final loss."""
    torch = _torch()
    from tqdm import tqdm

    threads = torch.get_num_threads()
    det = torch.are_deterministic_algorithms_enabled()
    torch.set_num_threads(1)
    torch.use_deterministic_algorithms(True)
    try:
        torch.manual_seed(cfg.seed)
        params = _ensemble_params(kind, cfg.ensemble, x.shape[-1], cfg.hidden, cfg.seed)
        for p in params.values():
            p.requires_grad_(True)
        fixed = {} if prior is None else {"prior": torch.tensor(prior)}
        w = torch.tensor(noise_weights())
        xt = torch.tensor(x)
        rt = torch.tensor(target) * w  # (n, 3)
        jt = None if jac is None else torch.tensor(jac) * w[None, :, None] * EPS_SCALE_RAD  # (n, 3, 4)
        out_scale = torch.tensor(POSE_OUT_SCALE) * w
        opt = torch.optim.Adam(list(params.values()), lr=cfg.lr)
        n = x.shape[0]
        loss_v = float("nan")
        bar = tqdm(range(cfg.epochs), desc=f"train {kind}", unit="step", leave=False, disable=not cfg.progress)
        for step in bar:
            opt.zero_grad()
            y = _net(kind, {**params, **fixed}, xt)
            pred = torch.einsum("nic,enc->eni", jt, y) if kind == "structured" else y * out_scale
            data = ((pred - rt[None]) ** 2).sum() / (n * 3)
            reg = sum((p ** 2).sum() for k, p in params.items() if k in ("w1", "w2", "lin"))
            loss = data + cfg.weight_decay * reg / cfg.ensemble
            loss.backward()
            opt.step()
            if step % 100 == 0 or step == cfg.epochs - 1:
                loss_v = float(data.detach()) / cfg.ensemble
                bar.set_postfix(loss=f"{loss_v:.3g}")
        out = {k: p.detach().clone().contiguous() for k, p in params.items()}
        out.update({k: v.clone().contiguous() for k, v in fixed.items()})
        return out, loss_v
    finally:
        torch.set_num_threads(threads)
        torch.use_deterministic_algorithms(det)


def data_hash(alpha_cmd: npt.NDArray[np.float64], measured: npt.NDArray[np.float64]) -> str:
    """SHA-256 of the training data (commands and measured poses, float64 bytes)."""
    h = hashlib.sha256()
    for a in (alpha_cmd, measured):
        h.update(np.ascontiguousarray(a, dtype=np.float64).tobytes())
    return h.hexdigest()


# --- the compensator ----------------------------------------------------------------------------

class LearnedCompensator:
    """Geometric compensation of a (re-)identified geometry plus a learned residual model.

    ``command(targets)`` pre-distorts each target to the fixed point ``x + e(x) = target`` of the
    ensemble-mean predicted error ``e`` (iterated until the change is below 1e-7 mm), then
    commands the inverse kinematics of the geometry at ``x``.
    """

    kind = KIND

    def __init__(self, geometry: Geometry, variant: str, params: dict[str, Any], features: FourierFeatures | None,
                 meta: dict | None = None, mode: int = 1, domain: Domain | None = None):
        if variant not in VARIANTS:
            raise InputError(f"variant must be one of {', '.join(VARIANTS)}, got {variant!r}")
        self.geometry = geometry
        self.variant = variant
        self.params = params
        self.features = features
        self.meta = dict(meta or {})
        self.mode = mode
        self.base = GeometricCompensator(geometry, mode)
        self.domain = domain
        self.fallback = None if domain is None else GeometricCompensator(domain.fallback, mode)

    @property
    def n_members(self) -> int:
        return int(self.params["w1"].shape[0])

    def predict_members(self, poses: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """Each member's predicted residual at poses (n, 3): shape (E, n, 3) [mm, mm, rad]."""
        torch = _torch()
        p, _ = as_batch(poses, 3, "poses")
        with torch.no_grad():
            if self.variant == "structured":
                assert self.features is not None
                phi = self.features(link_angles(self.geometry, p))
                eps = _net("structured", self.params, torch.tensor(phi)).numpy() * EPS_SCALE_RAD  # (E, n, 4)
                return np.einsum("nic,enc->eni", dalpha_transfer(self.geometry, p), eps)
            y = _net("pose", self.params, torch.tensor(pose_inputs(p, self.geometry))).numpy()
            return y * POSE_OUT_SCALE

    def predict_error(self, poses: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """Ensemble-mean predicted residual, (n, 3) [mm, mm, rad]."""
        return self.predict_members(poses).mean(axis=0)

    def predict_std(self, poses: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """Ensemble spread (predictive std) of the residual, (n, 3) [mm, mm, rad]."""
        return self.predict_members(poses).std(axis=0, ddof=1 if self.n_members > 1 else 0)

    def predistort(self, targets: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        x = targets.copy()
        for _ in range(PREDISTORT_MAX_ITER):
            new = targets - self.predict_error(x)
            change = np.max(np.hypot(new[:, 0] - x[:, 0], new[:, 1] - x[:, 1]) + np.abs(new[:, 2] - x[:, 2]) *
                            self.geometry.L3_mm)
            x = new
            if change < PREDISTORT_TOL_MM:
                break
        return x

    def command(self, target_poses: npt.ArrayLike) -> npt.NDArray[np.float64]:
        t, single = as_batch(target_poses, 3, "target_poses")
        w = np.ones(len(t)) if self.domain is None else self.domain.weight(t)
        out = np.zeros((len(t), N_CHAINS))  # rows of weight 0 stay 0 in the learned share below
        inside = w > 0.0
        if inside.any():
            out[inside] = _rows_of(inside, t, lambda: self.base.command(self.predistort(t[inside])))
        part = w < 1.0
        if part.any():
            wp = w[part, None]
            out[part] = wp * out[part] + (1.0 - wp) * _rows_of(part, t, lambda: self.fallback.command(t[part]))
        return out[0] if single else out

    # --- files ---
    def weights_bytes(self) -> bytes:
        torch = _torch()
        buf = io.BytesIO()
        torch.save({k: v.detach().cpu().contiguous() for k, v in sorted(self.params.items())}, buf)
        return buf.getvalue()

    def save(self, path: str | os.PathLike) -> Path:
        """Write the weights (``<stem>-<sha16>.pt``) then ``<stem>.json``, both atomically (see
        ``compensation.write_model_file``); returns the weights path."""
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
            "features": self.features.to_dict() if self.features is not None else {
                "kind": "pose", "input": "(x, y, L3 phi) / pose_in_scale_mm"},
            "normalisation": {"eps_scale_rad": EPS_SCALE_RAD, "pose_out_scale": POSE_OUT_SCALE.tolist(),
                              "pose_in_scale_mm": POSE_IN_SCALE_MM, "noise_weights": noise_weights().tolist()},
            "architecture": {"members": self.n_members, "hidden": int(self.params["w1"].shape[-1]),
                             "activation": "tanh", "linear_skip": True,
                             "shapes": {k: list(v.shape) for k, v in sorted(self.params.items())}},
            "versions": {"torch": torch.__version__, "numpy": np.__version__, "fourrrr": fourrrr.__version__,
                         "python": platform.python_version()},
            **{k: v for k, v in self.meta.items() if k not in ("variant",)},
        }
        write_model_file(path, KIND, payload, sidecars={"weights_file": (".pt", self.weights_bytes())})
        return path.parent / read_model_file(path, KIND)[1]["weights_file"]


def _rows_of(mask: npt.NDArray[np.bool_], targets: npt.NDArray[np.float64],
             call: Callable[[], npt.NDArray[np.float64]]) -> npt.NDArray[np.float64]:
    """``call()``, a computation on ``targets[mask]``; an unreachable row is named as the caller's row."""
    try:
        return call()
    except WorkspaceError as exc:
        raise exc.of_rows(np.flatnonzero(mask), targets) from None


def expected_shapes(variant: str, members: int, hidden: int, width: int) -> dict[str, list[int]]:
    """Parameter shapes of an ensemble (see ``_ensemble_params``); ``width`` the input features."""
    chains = [N_CHAINS] if variant == "structured" else []
    out = 1 if variant == "structured" else 3
    shapes = {"w1": [members, *chains, width, hidden], "b1": [members, *chains, hidden],
              "w2": [members, *chains, hidden, out], "b2": [members, *chains, out],
              "lin": [members, *chains, width, out]}
    if variant == "structured":
        shapes["prior"] = [N_CHAINS, width]
    return shapes


def from_payload(payload: dict, path: str | os.PathLike) -> LearnedCompensator:
    """Loader for ``compensation.KINDS["residual-mlp"]`` (``payload`` already matches
    :data:`PAYLOAD_SCHEMA`): checks the weights' hash, shapes and values."""
    torch = _torch()
    path = Path(path)
    variant = payload["variant"]
    if (variant == "structured") != (payload["features"]["kind"] == "fourier-half-range"):
        raise ModelFileError(f"{path}: residual-mlp variant {variant!r} with features of kind "
                             f"{payload['features']['kind']!r}")
    features = None
    width = 3  # pose inputs (x, y, L3 phi)
    if variant == "structured":
        f = payload["features"]
        if "harmonics" not in f or "lo_rad" not in f or "hi_rad" not in f:
            raise ModelFileError(f"{path}: residual-mlp features lack harmonics, lo_rad or hi_rad")
        features = FourierFeatures.from_dict(f)
        if not all(h > lo for lo, h in zip(features.lo, features.hi)):
            raise ModelFileError(f"{path}: residual-mlp features: every hi_rad must exceed its lo_rad")
        width = features.width
    arch = payload["architecture"]
    expect = expected_shapes(variant, arch["members"], arch["hidden"], width)
    if arch["shapes"] != expect:
        raise ModelFileError(f"{path}: residual-mlp architecture shapes {arch['shapes']} do not fit "
                             f"{arch['members']} members of {arch['hidden']} hidden units on {width} inputs")
    wpath, data = read_sidecar(path, "weights_file", payload["weights_file"], payload["weights_sha256"], "weights")
    try:
        with warnings.catch_warnings():  # torch warns about odd pickle protocols before refusing them
            warnings.simplefilter("ignore")
            state = torch.load(io.BytesIO(data), weights_only=True)
    except Exception:  # noqa: BLE001 - any unpickling failure is a bad file
        raise ModelFileError(f"{path}: weights file {wpath} is not a plain tensor file (refused without "
                             f"unpickling anything)") from None
    if not isinstance(state, dict) or set(state) != set(expect) or any(
            not isinstance(state[k], torch.Tensor) or list(state[k].shape) != expect[k]
            or state[k].dtype != torch.float64 or not bool(torch.isfinite(state[k]).all()) for k in expect):
        raise ModelFileError(f"{path}: weights in {wpath} do not match the architecture in the metadata "
                             f"(names, shapes, float64, finite)")
    domain = None
    if payload["domain"] is not None:
        d = payload["domain"]
        if not all(h >= lo for lo, h in zip(d["lo_mm_mm_rad"], d["hi_mm_mm_rad"])):
            raise ModelFileError(f"{path}: residual-mlp domain: every hi must be at least its lo")
        domain = Domain.from_dict(d)
    meta = {k: v for k, v in payload.items() if k in ("training", "training_data_sha256", "uncertainty", "source")}
    return LearnedCompensator(Geometry.from_dict(payload["geometry"]), variant, dict(state), features, meta,
                              mode=payload["mode"], domain=domain)


def load(path: str | os.PathLike) -> LearnedCompensator:
    """Load a residual-mlp model file (``<stem>.json``)."""
    return from_payload(read_model_file(path, KIND)[1], Path(path))


# --- training entry point -----------------------------------------------------------------------

@dataclass
class TrainResult:
    compensator: LearnedCompensator
    loss: float
    reid: Reidentification | None = None
    info: dict = field(default_factory=dict)


@single_threaded
def train(geometric_model: Geometry, alpha_cmd: npt.ArrayLike, measured: npt.ArrayLike,
          config: TrainConfig | None = None) -> TrainResult:
    """Train a residual model on top of a calibrated geometric model.

    geometric_model: the result of ``calibrate(..., "geometric")`` (ours); alpha_cmd (n, 4) [rad]
    the commands sent; measured (n, 3) [mm, mm, rad] the tracker's poses.
    """
    cfg = config or TrainConfig()
    if cfg.variant not in VARIANTS:
        raise InputError(f"variant must be one of {', '.join(VARIANTS)}, got {cfg.variant!r}")
    a = np.asarray(alpha_cmd, dtype=np.float64)
    meas = np.asarray(measured, dtype=np.float64)
    meta = {"training": {**cfg.to_dict(), "n_poses": int(a.shape[0])},
            "training_data_sha256": data_hash(a, meas)}
    reid = None
    if cfg.variant == "structured":
        feats = FourierFeatures.from_angles(a + geometric_model.dalpha[None, :], cfg.harmonics)
        reid = reidentify(geometric_model, a, meas, feats)
        model = reid.geometry
        pred = forward(model, a, initial=meas)
        x = feats(link_angles(model, pred))
        params, loss = _train("structured", x, dalpha_transfer(model, pred), meas - pred, cfg, reid.coef)
        meta["training"]["reidentification"] = {"iterations": reid.iterations, "fit_rms": reid.fit_rms}
    else:
        feats = None
        model = geometric_model
        pred = forward(model, a, initial=meas)
        params, loss = _train("pose", pose_inputs(pred, model), None, meas - pred, cfg)
    meta["training"]["final_loss"] = loss
    comp = LearnedCompensator(model, cfg.variant, params, feats, meta, domain=Domain.from_poses(meas, geometric_model))
    return TrainResult(comp, loss, reid)
