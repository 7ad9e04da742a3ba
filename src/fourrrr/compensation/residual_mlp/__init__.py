"""Learned compensation: a torch MLP ensemble that predicts what the calibrated geometric model
gets wrong, and the compensator built on it (kind ``"residual-mlp"``).

Two formulations (``variant``):

- ``"structured"`` (ours, the strong one). The transmission and joint errors of a chain are
  functions of that chain's joint angle, so the model learns one scalar function per chain in
  joint space, ``eps_n(alpha_n)`` [rad], and carries it to the pose through the servo-weighted
  error-transfer matrix: ``r(pose) = Je_W(model, pose)[:, dalpha_n] · eps(alpha(pose))``.
  Each ``eps_n`` is an MLP on a Fourier basis of the chain's angle plus a linear read-out of the same
  basis. The basis is chosen by cross-validation on the measurements (``selection``): half-range sines
  and cosines over the angle span seen in training, or the harmonics of a reducer period 360°/N,
  N = 2..60, that a screen of the residuals ranks first. No preset's period is given to it.

  A geometric calibration run on data with periodic joint errors absorbs part of them into
  wrong (mm-sized) geometric parameters, and relative to that model the residual is no longer a
  function of the joint angles alone (measured: 30 µm of misfit on robot ``paper#0``). So the
  structured variant first *re-identifies* the geometry jointly with a linear Fourier joint-error
  term (``calibration.reidentify``: Gauss-Newton on the servo-compliant model, noise-weighted rows,
  Tikhonov on the absolute parameters), then trains the ensemble on the residual left by that
  geometry. The geometry saved with the model is the re-identified one.
- ``"pose"`` (the naive one): a plain MLP from the normalised pose (x, y, phi) to the pose
  residual of the calibrated geometric model (method ``"geometric"``).

Modules: ``features`` (inputs), ``domain`` (where it was trained), ``network`` (the torch
ensemble, its hyper-parameters and training loop), ``training`` (:func:`train`), ``compensator``
(:class:`LearnedCompensator`, its file), ``selection`` (the cross-validation that chooses the
structured model's capacity), ``schema`` and ``loader`` (the model file).
"""

from fourrrr.calibration import EPS_SCALE_RAD, Reidentification, reidentify
from fourrrr.compensation.residual_mlp.compensator import PREDISTORT_MAX_ITER, PREDISTORT_TOL_MM, LearnedCompensator
from fourrrr.compensation.residual_mlp.domain import DOMAIN_PAD_MM, DOMAIN_RAMP_MM, Domain, Support
from fourrrr.compensation.residual_mlp.features import (
    ANGLE_MARGIN,
    JOINT_FEATURES,
    FourierFeatures,
    JointFeatures,
    PeriodicFeatures,
    dalpha_transfer,
    link_angles,
    pose_in_scale_mm,
    pose_inputs,
)
from fourrrr.compensation.residual_mlp.loader import from_payload, load_learned
from fourrrr.compensation.residual_mlp.network import (
    DEFAULTS,
    HYPERPARAMETERS,
    POSE_OUT_SCALE,
    Hyperparameters,
    MLPTrainConfig,
    data_hash,
    expected_shapes,
    noise_weights,
)
from fourrrr.compensation.residual_mlp.schema import (
    KIND,
    MAX_HARMONICS,
    MAX_HIDDEN,
    MAX_MEMBERS,
    PAYLOAD_SCHEMA,
    VARIANTS,
    WEIGHTS_FORMAT,
)
from fourrrr.compensation.residual_mlp.selection import Selection
from fourrrr.compensation.residual_mlp.training import TrainResult, noise_sigma, train

__all__ = [
    "ANGLE_MARGIN",
    "DEFAULTS",
    "DOMAIN_PAD_MM",
    "DOMAIN_RAMP_MM",
    "Domain",
    "Support",
    "Selection",
    "EPS_SCALE_RAD",
    "FourierFeatures",
    "JOINT_FEATURES",
    "JointFeatures",
    "PeriodicFeatures",
    "HYPERPARAMETERS",
    "Hyperparameters",
    "KIND",
    "LearnedCompensator",
    "MAX_HARMONICS",
    "MAX_HIDDEN",
    "MAX_MEMBERS",
    "PAYLOAD_SCHEMA",
    "POSE_OUT_SCALE",
    "PREDISTORT_MAX_ITER",
    "PREDISTORT_TOL_MM",
    "Reidentification",
    "MLPTrainConfig",
    "TrainResult",
    "VARIANTS",
    "WEIGHTS_FORMAT",
    "dalpha_transfer",
    "data_hash",
    "expected_shapes",
    "from_payload",
    "link_angles",
    "load_learned",
    "noise_weights",
    "pose_in_scale_mm",
    "pose_inputs",
    "reidentify",
    "noise_sigma",
    "train",
]
