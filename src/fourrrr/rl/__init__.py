"""Residual policy learning: an RL policy adds a joint-space correction to the best compensator.

The policy is trained in ``FourRRR-v0`` (``fourrrr_env``) on top of a base compensator (by default
the residual MLP of ``models/``) and learns, from *measured* errors on the robot, what a model fitted
to 48 poses (each approached from home) cannot know: the dependence of the error on the direction
the robot came from (joint clearance) and the use of the redundant fourth servo as preload.

This package is the only library code that imports stable-baselines3: :mod:`fourrrr.rl.parts`
holds the SB3 subclasses, and this module imports it inside functions, for training only
(``import fourrrr`` never imports SB3, ``import fourrrr.rl`` imports neither SB3 nor torch, and
commanding a saved policy imports torch but not SB3).

- :func:`train`: train SAC (default), TD3 or PPO; every env step is one tracker measurement, so the
  training budget in measurements equals ``total_timesteps`` (plus one home move per episode).
  SAC and TD3 use, by default, the pieces of :mod:`fourrrr.rl.parts` that make the reward's
  information usable at this noise level: hindsight twins of every measurement in the replay buffer
  (the reward the same command would have earned for nearby targets: exact, and free of
  measurements), a critic shaped like the reward (a norm of an error affine in the action), and
  that critic fitted to the measured error vector the reward is a norm of (``ErrorModelSAC``).
- :class:`RLCompensator` (kind ``"rl-policy"``): a compensator with the shared interface.
  ``command(targets)`` treats the rows as a *sequence*: row i is approached from row i-1 (home for
  row 0), exactly as the env's observation does, and adds ``action_scale_rad * policy(obs)``
  (deterministic) to the base command.
- Files (:func:`save_policy`, each written atomically by ``compensation.write_model_file``):
  ``<stem>.json`` (algorithm, the actor's architecture, base compensator file + digest, env
  options, training budget, seed, versions; validated against :data:`PAYLOAD_SCHEMA`),
  ``<stem>-<sha16>.pt`` (the deterministic actor's weights, plain tensors: :mod:`fourrrr.rl.actor`)
  and ``<stem>-<sha16>.zip`` (SB3's ``model.save``, for resuming training only). :func:`load` (what
  ``fourrrr compensate`` and ``compensation.load`` use) reads the JSON and the tensors and never
  opens the zip: an SB3 zip is cloudpickle, and loading it runs any code it holds, whatever its
  hashes say. :func:`load_sb3_for_training` opens it, on ``trust=True`` only, with a warning.
  :func:`from_payload` refuses a changed weights file or base with
  :class:`fourrrr.compensation.base.ModelFileError`.
- :func:`evaluate_approaches`: the held-out test: each of P1..P8 approached ``approaches`` times
  from random previous targets (seeded), open loop (no tracker in the loop), true and measured
  errors; the same approach sequence and noise streams for every compensator compared.
- :func:`repeatability_floor`: the error a perfect deterministic model would still show.
- :func:`run_study`: what ``python training/train_rl.py`` runs: train over seeds, evaluate policy vs
  base, floor, table, save.
"""

from __future__ import annotations

import concurrent.futures as cf
import hashlib
import io
import json
import math
import os
import platform
import sys
import time
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any, Literal, Optional

import numpy as np
import numpy.typing as npt

from fourrrr.determinism import single_thread_pool
from fourrrr.compensation import (KINDS, Compensator, ModelFileError, load as load_compensator, read_model_file,
                                  read_sidecar, sidecar_name, validate, write_model_file)
from fourrrr.model.geometry import N_CHAINS
from fourrrr.model.kinematics import as_batch as _as_batch
from fourrrr.measure import TEST_POINTS, LaserTracker
from fourrrr.rl.actor import (SQUASHED, WEIGHTS_FORMAT, ActorError, PolicyNet,
                              architecture_schema as actor_architecture_schema)
from fourrrr.errors import InputError, MissingDependencyError

FloatArray = npt.NDArray[np.float64]

KIND = "rl-policy"
ALGORITHMS = ("SAC", "TD3", "PPO")
#: Version of the observation normalisation of ``fourrrr_env.env`` this module rebuilds in
#: :meth:`RLCompensator.observations`; a file trained with another one is refused.
OBS_NORMALISATION_VERSION = 1
DEFAULT_BASE = "models/residual_mlp.json"
DEFAULT_OUT = "models/rl_policy.json"
# Env options for training. The base compensator leaves ~8 µm RMS on the paper robot, of which
# ~6 µm is a systematic bias per target. 3e-4 rad moves the pose ~34 µm per unit action: the bias
# needs actions of ~0.2, and the hindsight twins (targets ~15 µm about the target) keep
# actions inside [-1, 1] (95 % of them at 20k steps). The reward scale puts the typical reward near -1.
ACTION_SCALE_RAD = 3e-4  # joint correction at |action| = 1 [rad]
REWARD_SCALE_MM = 0.01  # reward -1 per 10 µm of weighted measured error [mm]
EPISODE_LENGTH = 50  # targets per episode [-]
WORKSPACE_HALF_WIDTH_MM = 60.0  # targets over the calibration plan's 120 mm square [mm]
APPROACHES = 20  # approaches per held-out point in the evaluation [-]
EVAL_SEED = 1000  # evaluation streams are derived from [EVAL_SEED, seed]
FLOOR_REPEATS = 20  # repeated identical approaches per point for the repeatability floor [-]
TARGET_IMPROVEMENT = 0.20  # the bar: the policy must beat its base by this fraction [-]
FLOOR_RATIO_LIMIT = 1.25  # base within this factor of the floor: a 20 % gain is out of reach [-]
# Outside its training domain the policy's correction fades out (RLCompensator). The hindsight twins
# reach ~15 µm past the square and ~1e-4 rad (0.006°) in phi, hence the phi margin.
DOMAIN_RAMP_MM = 3.0  # x, y distance beyond the training square over which the correction fades [mm]
DOMAIN_PHI_MARGIN_DEG = 0.01  # |phi| beyond the training range still fully corrected [deg]
DOMAIN_RAMP_PHI_DEG = 0.1  # then faded out over this [deg]


# --- helpers ---------------------------------------------------------------------------------

def sha256_file(path: str | os.PathLike) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def _sb3():
    import stable_baselines3

    return stable_baselines3


def algorithm_class(name: str):
    """The SB3 class of ``name`` (``"SAC"``, ``"TD3"`` or ``"PPO"``)."""
    if name.upper() not in ALGORITHMS:
        raise InputError(f"algorithm must be one of {', '.join(ALGORITHMS)}, got {name!r}")
    return getattr(_sb3(), name.upper())


def versions() -> dict[str, str]:
    import gymnasium
    import torch

    import fourrrr

    return {"stable_baselines3": _sb3().__version__, "torch": torch.__version__, "gymnasium": gymnasium.__version__,
            "numpy": np.__version__, "fourrrr": fourrrr.__version__, "python": platform.python_version()}


# --- the policy as a compensator ---------------------------------------------------------------

class RLCompensator:
    """Base compensator + ``action_scale_rad`` · deterministic policy(observation) (kind ``"rl-policy"``).

    ``model``: anything with SB3's ``predict(obs, deterministic=True) -> (actions, state)``: the
    :class:`~fourrrr.rl.actor.PolicyNet` of a policy file (what :func:`load` gives; no SB3 needed),
    or an SB3 model while training and evaluating.

    ``command(target_poses)`` treats the rows as a sequence of moves: the observation of row i has
    row i-1 as the previous target (home (0, 0, 0) for row 0), the base compensator's command for
    row i, and the target itself, normalised exactly as ``FourRRR-v0`` does. A single (3,) target is
    a move from home. The policy is open loop: no measurement is needed to command.

    The policy has only seen targets of its training square (``workspace_half_width_mm``, from
    ``meta["env_options"]``, φ = 0): beyond it its correction fades out linearly over
    ``DOMAIN_RAMP_MM`` (and over ``DOMAIN_RAMP_PHI_DEG`` past ``DOMAIN_PHI_MARGIN_DEG`` in φ), leaving
    the base alone, rather than extrapolating a correction of up to ``action_scale_rad`` per servo.
    A move from a previous target outside the domain fades the same way (the policy has not seen
    such a start either).

    A target the base cannot reach raises :class:`~fourrrr.model.kinematics.WorkspaceError` whose
    ``index`` is that target's row (0-based) in ``target_poses``, whatever rows the base reported.
    """

    kind = KIND

    def __init__(self, model: Any, base: Compensator, action_scale_rad: float, meta: dict | None = None):
        self.model = model
        self.base = base
        self.action_scale_rad = float(action_scale_rad)
        self.meta = dict(meta or {})
        options = self.meta.get("env_options", {})
        self.domain_half_width_mm = float(options.get("workspace_half_width_mm", WORKSPACE_HALF_WIDTH_MM))
        self.domain_phi_half_range_rad = math.radians(float(options.get("phi_half_range_deg", 0.0)))

    def domain_weight(self, target_poses: FloatArray) -> FloatArray:
        """Share of the policy's correction applied at targets (n, 3): 1 inside the training
        domain, falling linearly to 0 over the ramps outside it; shape (n,)."""
        t = np.asarray(target_poses, dtype=np.float64).reshape(-1, 3)
        over_mm = np.max(np.abs(t[:, :2]), axis=1) - self.domain_half_width_mm
        over_phi = np.abs(t[:, 2]) - self.domain_phi_half_range_rad - math.radians(DOMAIN_PHI_MARGIN_DEG)
        w_xy = np.clip(1.0 - over_mm / DOMAIN_RAMP_MM, 0.0, 1.0)
        w_phi = np.clip(1.0 - over_phi / math.radians(DOMAIN_RAMP_PHI_DEG), 0.0, 1.0)
        return w_xy * w_phi

    def command(self, target_poses: npt.ArrayLike, previous: npt.ArrayLike | None = None) -> FloatArray:
        """Commands (4,) or (n, 4) [rad] for targets (3,) or (n, 3) visited in order (see the class doc);
        ``previous``: the pose the robot is at before row 0 (default home)."""
        from fourrrr_env.env import HOME_POSE

        t, single = _as_batch(target_poses, 3, "target_poses")
        start = HOME_POSE if previous is None else np.asarray(previous, dtype=np.float64).reshape(3)
        out = self._commands(t, np.vstack([start[None, :], t[:-1]]))
        return out[0] if single else out

    def command_from(self, target_poses: npt.ArrayLike, previous_poses: npt.ArrayLike) -> FloatArray:
        """Commands (n, 4) [rad] for targets (n, 3), row i approached from ``previous_poses[i]`` (n, 3)
        [mm, mm, rad] rather than from the row before (e.g. home before every pose, as
        ``pipeline.evaluate`` moves)."""
        t, _ = _as_batch(target_poses, 3, "target_poses")
        prev, _ = _as_batch(previous_poses, 3, "previous_poses")
        if prev.shape != t.shape:
            raise InputError(f"previous_poses has {prev.shape[0]} rows for {t.shape[0]} targets")
        return self._commands(t, prev)

    def _commands(self, t: FloatArray, prev: FloatArray) -> FloatArray:
        """Base command + scaled deterministic action for targets (n, 3) approached from prev (n, 3)."""
        from fourrrr_env.env import normalise_observation

        base = np.asarray(self._base_commands(t), dtype=np.float64).reshape(t.shape[0], N_CHAINS)
        action, _ = self.model.predict(normalise_observation(t, prev, base), deterministic=True)
        a = np.clip(np.asarray(action, dtype=np.float64).reshape(t.shape[0], N_CHAINS), -1.0, 1.0)
        weight = np.minimum(self.domain_weight(t), self.domain_weight(prev))
        return base + self.action_scale_rad * weight[:, None] * a

    def _base_commands(self, t: FloatArray) -> FloatArray:
        """The base's commands (n, 4) [rad] for targets (n, 3); an unreachable target is a
        WorkspaceError naming *its* row of ``t``."""
        from fourrrr.model.kinematics import WorkspaceError

        try:
            return self.base.command(t)
        except WorkspaceError as exc:
            first = exc
        # A base may number the rows of a subset it commanded (the residual MLP's fallback does), so
        # its index is not trusted: the base is row-wise, so the first unreachable row is the
        # shortest failing prefix, found by bisection (log2(n) calls, on the error path only).
        good, bad = 0, t.shape[0]  # t[:good] commands, t[:bad] does not
        while bad - good > 1:
            mid = (good + bad) // 2
            try:
                self.base.command(t[:mid])
                good = mid
            except WorkspaceError:
                bad = mid
        try:
            self.base.command(t[bad - 1:bad])
        except WorkspaceError as exc:
            x, y, phi = t[bad - 1]
            raise WorkspaceError(f"target_poses row {bad - 1} (x={x:.6g} mm, y={y:.6g} mm, phi={phi:.6g} rad) is out "
                                 f"of reach of chain {exc.chain} (base compensator {self.base.kind})",
                                 chain=exc.chain, index=bad - 1) from None
        # not row-wise after all: the base's own words, without a row that may be wrong
        raise WorkspaceError(str(first), chain=first.chain, index=None) from None

    def save(self, path: str | os.PathLike) -> Path:
        """Write the policy files (:func:`save_policy`); needs ``meta["base_file"]``. Returns the JSON.
        The SB3 training zip is written only when ``model`` is an SB3 model."""
        return save_policy(self.model, path, base_file=self.meta["base_file"], algorithm=self.meta["algorithm"],
                           action_scale_rad=self.action_scale_rad,
                           extra={k: v for k, v in self.meta.items() if k not in _WRITTEN_BY_SAVE})


def zip_bytes(model: Any) -> bytes:
    """An SB3 model's ``save`` output (the zip) in memory."""
    buf = io.BytesIO()
    model.save(buf)
    return buf.getvalue()


#: Payload fields :func:`save_policy` writes itself (the rest of a policy's metadata is ``extra``).
_WRITTEN_BY_SAVE = ("algorithm", "architecture", "weights_file", "weights_sha256", "weights_format",
                    "training_zip_file", "training_zip_sha256", "base_file", "base_sha256", "base_payload_sha256",
                    "obs_normalisation_version", "action_scale_rad", "versions")


def save_policy(model: Any, path: str | os.PathLike, *, base_file: str | os.PathLike, algorithm: str,
                action_scale_rad: float, extra: dict | None = None, training_zip: bytes | None = None) -> Path:
    """Save a policy as an ``rl-policy`` compensator; returns the JSON's path.

    ``model``: an SB3 model (its actor is exported, and its ``save`` zip kept for resuming
    training) or a :class:`~fourrrr.rl.actor.PolicyNet` (then ``training_zip``, if given, is kept).
    Files, each written atomically by ``compensation.write_model_file``, sidecars first:
    ``<stem>-<sha16>.pt`` (the actor's tensors, what :func:`load` reads), ``<stem>-<sha16>.zip``
    (the SB3 zip, opened only by :func:`load_sb3_for_training`), then ``<stem>.json`` (architecture,
    both files' names and SHA-256, the base compensator file and its digest, versions, ``extra``).
    ``base_file`` is stored relative to the JSON's directory.
    """
    path = Path(path)
    if path.suffix != ".json":
        path = path.with_suffix(".json")
    if isinstance(model, PolicyNet):
        actor, zdata = model, training_zip
    else:
        actor, zdata = PolicyNet.from_sb3(model), training_zip if training_zip is not None else zip_bytes(model)
    base_file = Path(base_file)
    payload = {
        "algorithm": algorithm.upper(),
        "architecture": actor.architecture,
        "weights_format": WEIGHTS_FORMAT,
        "base_file": os.path.relpath(base_file.resolve(), path.parent.resolve()),
        "base_sha256": sha256_file(base_file),
        "base_payload_sha256": base_digest(base_file),
        "obs_normalisation_version": OBS_NORMALISATION_VERSION,
        "action_scale_rad": float(action_scale_rad),
        "versions": versions(),
        **{k: v for k, v in (extra or {}).items() if k not in _WRITTEN_BY_SAVE},
    }
    sidecars = {"weights_file": (".pt", actor.weights_bytes())}
    if zdata is not None:
        sidecars["training_zip_file"] = (".zip", zdata)
    # never write a file load would refuse: the schema, with the names write_model_file will give
    named = {f"{field.removesuffix('_file')}_sha256": hashlib.sha256(data).hexdigest() for field, (_, data) in
             sidecars.items()}
    named.update({field: sidecar_name(path, data, suffix) for field, (suffix, data) in sidecars.items()})
    validate({**payload, **named}, PAYLOAD_SCHEMA, path, f"{KIND} model to save")
    return write_model_file(path, KIND, payload, sidecars=sidecars)


#: Metadata of a compensator file that does not change what it commands: a base retrained to the
#: same weights under other library versions is still the base the policy was trained on.
_VOLATILE_KEYS = ("versions",)


def _payload_digest(payload: dict) -> str:
    """SHA-256 of a payload (sorted-key JSON) without :data:`_VOLATILE_KEYS` and without the names of
    its sidecars: ``write_model_file`` names a sidecar after the JSON's stem and the sidecar's
    content, whose SHA-256 (``<field>_sha256``) stays in. A base copied or re-saved under another
    name is the same model."""
    kept = {k: v for k, v in payload.items() if k not in _VOLATILE_KEYS
            and not (k.endswith("_file") and f"{k.removesuffix('_file')}_sha256" in payload)}
    return hashlib.sha256(json.dumps(kept, sort_keys=True).encode()).hexdigest()


def base_digest(path: str | os.PathLike) -> str:
    """What a policy pins its base compensator file by (:func:`_payload_digest` of its payload): for a
    residual MLP the payload holds its weights' SHA-256, so the weights are covered."""
    return _payload_digest(read_model_file(path)[1])


def _find_base(path: Path, name: str) -> Path:
    """The base compensator file: ``name`` relative to the JSON's folder, else beside the JSON."""
    cand = path.parent / name
    if cand.is_file():
        return cand
    beside = path.parent / Path(name).name
    if beside.is_file():
        return beside
    raise ModelFileError(f"{path}: its base compensator {name} is missing (looked in {cand} and {beside})")


def from_payload(payload: dict, path: str | os.PathLike) -> RLCompensator:
    """Loader of ``compensation.KINDS["rl-policy"]``: the actor from its weights file (tensors only,
    ``torch.load(weights_only=True)``) and the base compensator, both checked against the SHA-256
    in the payload. Nothing is unpickled and SB3 is not imported; the training zip is not opened."""
    path = Path(path)
    validate(payload, PAYLOAD_SCHEMA, path, f"{KIND} model")  # also when called without read_model_file
    from fourrrr_env.env import OBS_NAMES

    arch = payload["architecture"]
    if arch["obs_size"] != len(OBS_NAMES) or arch["action_size"] != N_CHAINS:
        raise ModelFileError(f"{path}: policy takes {arch['obs_size']} observations and gives {arch['action_size']} "
                             f"actions; FourRRR-v0 has {len(OBS_NAMES)} and {N_CHAINS}")
    if arch["squash_output"] != SQUASHED[payload["algorithm"]]:
        raise ModelFileError(f"{path}: a {payload['algorithm']} actor has squash_output="
                             f"{SQUASHED[payload['algorithm']]}, the file says {arch['squash_output']}")
    bpath = _find_base(path, payload["base_file"])
    # the base is read once: its digest is checked on the very payload it is built from
    bkind, bpayload = read_model_file(bpath)
    if bkind == KIND:
        raise ModelFileError(f"{path}: its base compensator {bpath} is itself an {KIND}; the base must be a model")
    if _payload_digest(bpayload) != payload["base_payload_sha256"]:
        raise ModelFileError(f"{path}: base compensator {bpath} has changed since the policy was trained on it "
                             f"(SHA-256 mismatch); retrain the policy on the new base")
    wpath, data = read_sidecar(path, "weights_file", payload["weights_file"], payload["weights_sha256"],
                               "policy weights")
    try:
        actor = PolicyNet.from_weights(arch, data)
    except ActorError as exc:
        raise ModelFileError(f"{path}: policy weights file {wpath}: {exc}") from None
    try:
        base = KINDS[bkind].load(bpayload, bpath)
    except ModelFileError:
        raise
    except (KeyError, TypeError, ValueError) as exc:
        raise ModelFileError(f"{bpath}: {bkind} payload is invalid ({exc})") from None
    return RLCompensator(actor, base, payload["action_scale_rad"], dict(payload))


def load(path: str | os.PathLike) -> RLCompensator:
    """Load an ``rl-policy`` file (``<stem>.json``) to command the robot: no unpickling, no SB3."""
    return from_payload(read_model_file(path, KIND)[1], Path(path))


class UnpicklingWarning(UserWarning):
    """An SB3 zip is being unpickled: it can run any code its author put in it."""


def sb3_from_zip(data: bytes, algorithm: str, *, trust: bool, what: str = "SB3 zip", critic: str | None = None) -> Any:
    """An SB3 model from its ``save`` zip (bytes). This **unpickles** (cloudpickle): the zip can run
    any code. Refused unless ``trust=True``; warns (:class:`UnpicklingWarning`) when it goes ahead.
    ``critic="error-model"`` loads it as :class:`~fourrrr.rl.parts.ErrorModelSAC` / ``TD3``."""
    if trust is not True:
        raise InputError(f"{what}: loading an SB3 zip unpickles it, which runs any code it holds; pass trust=True "
                         f"only for a file you made (a deployed policy needs only fourrrr.rl.load)")
    import warnings

    warnings.warn(f"{what}: unpickling an SB3 zip (it can run code); do this only with a file you trust",
                  UnpicklingWarning, stacklevel=3)
    cls = algorithm_class(algorithm)
    if critic == "error-model" and algorithm.upper() in ("SAC", "TD3"):
        from fourrrr.rl import parts

        cls = parts.ErrorModelSAC if algorithm.upper() == "SAC" else parts.ErrorModelTD3
    return cls.load(io.BytesIO(data), device="cpu")


def load_sb3_for_training(path: str | os.PathLike, *, trust: bool = False) -> Any:
    """The SB3 model of a policy file's training zip (``training_zip_file``), to resume training.

    This **unpickles** the zip: a crafted one runs arbitrary code, whatever its hashes say (they
    only prove the files belong together). Refused unless ``trust=True`` (a file you trained
    yourself); warns when it goes ahead. Deploying a policy never needs this: :func:`load`.
    The model comes without a replay buffer or env: set them before ``learn``."""
    path = Path(path)
    _, payload = read_model_file(path, KIND)
    if "training_zip_file" not in payload:
        raise ModelFileError(f"{path}: this policy file has no SB3 training zip (training_zip_file)")
    zpath, data = read_sidecar(path, "training_zip_file", payload["training_zip_file"],
                               payload["training_zip_sha256"], "SB3 training zip")
    return sb3_from_zip(data, payload["algorithm"], trust=trust, what=str(zpath),
                        critic=payload.get("training", {}).get("critic"))


# --- training -----------------------------------------------------------------------------------

@dataclass
class TrainConfig:
    """Training settings of one policy (``training/train_rl.py`` adds the study's own arguments)."""

    algorithm: Literal["SAC", "TD3", "PPO"] = "SAC"
    """RL algorithm (stable-baselines3)"""
    total_timesteps: int = 20_000
    """env steps per training seed; each is one tracker measurement (the training budget)"""
    seed: int = 0
    """SB3, env and evaluation seed of a single training run (the study sets it per seed)"""
    preset: Literal["paper", "nominal"] = "paper"
    """robot preset to train and test on"""
    backend: Literal["pymunk", "analytic"] = "pymunk"
    """pymunk rigid-body simulation or the analytic compliant equilibrium"""
    action_scale_rad: float = ACTION_SCALE_RAD
    """joint correction at |action| = 1 [rad] (3e-4 rad moves the platform ~34 µm)"""
    reward_scale_mm: float = REWARD_SCALE_MM
    """error unit of the reward: reward = -h(weighted measured error / this), h the reward_shape's norm [mm]"""
    reward_shape: Literal["linear", "squared", "quadratic"] = "quadratic"
    """env reward: minus the weighted measured error, its square, or minus its squared Euclidean norm
    ("quadratic": the policy then minimises the mean squared error, what an RMS figure measures)"""
    episode_length: int = EPISODE_LENGTH
    """targets per episode"""
    workspace_half_width_mm: float = WORKSPACE_HALF_WIDTH_MM
    """training targets drawn over |x|, |y| <= this [mm]"""
    gamma: float = 0.0
    """discount factor (0: a contextual bandit, each move's error depends on that move and the one before)"""
    learning_rate: float = 1e-3
    """optimizer learning rate"""
    batch_size: int = 256
    """minibatch size (SAC / TD3)"""
    net_arch: tuple[int, ...] = (64, 64)
    """hidden layers of actor and critic"""
    learning_starts: int = 2000
    """random-action steps before the first update (SAC / TD3)"""
    train_freq: int = 1
    """env steps between updates (SAC / TD3)"""
    ent_coef: str = "0.01"
    """SAC entropy coefficient: "auto", "auto_<initial>" or a number"""
    action_noise_std: float = 0.3
    """TD3 exploration: Gaussian action noise std (action units)"""
    gradient_steps: int = 2
    """gradient steps per update (SAC / TD3)"""
    critic: Literal["error-model", "reward-fit", "mlp"] = "error-model"
    """SAC / TD3 critic: shaped like the reward (``fourrrr.rl.parts.ErrorModelCritic``) and fitted to the
    measured error vector the reward is a norm of ("error-model", ``parts.ErrorModelSAC``), the same critic
    fitted to the scalar reward as SB3 does ("reward-fit"), or SB3's plain MLP critic ("mlp")"""
    activation: Literal["tanh", "relu"] = "tanh"
    """hidden-layer activation of actor and critic (the error field is smooth: tanh fits it with far less data)"""
    hindsight_copies: int = 4
    """relabelled twins of each measurement in the replay buffer (SAC / TD3; 0: off); they cost no measurement"""
    hindsight_sigma_um: float = 15.0
    """spread of the relabelled targets about the move's target [µm] (phi: this / 112 mm)"""
    threads: int = 1
    """torch threads"""
    tensorboard: Optional[str] = None
    """log to TensorBoard under this folder (needs the tensorboard package)"""
    progress: bool = True
    """show a progress bar on stderr"""

    def env_options(self) -> dict:
        return {"preset": self.preset, "backend": self.backend, "action_scale_rad": self.action_scale_rad,
                "reward_scale_mm": self.reward_scale_mm, "reward_shape": self.reward_shape,
                "episode_length": self.episode_length,
                "workspace_half_width_mm": self.workspace_half_width_mm}


# --- the policy file's schema ---------------------------------------------------------------------

MAX_ACTION_SCALE_RAD = 1e-2  # joint correction at |action| = 1 [rad]: ~1 mm at the platform, 30x today's
MAX_DOMAIN_HALF_WIDTH_MM = 1e4  # training square half width [mm]: 10 m, past any planar positioner
MAX_PHI_HALF_RANGE_DEG = 180.0  # training phi range [deg]
_HEX64 = {"type": "string", "pattern": "^[0-9a-f]{64}$"}
_TEXT = {"type": "string", "maxLength": 4096}
_COUNT = {"type": "integer", "minimum": 0}


def _sidecar_name(suffix: str) -> dict:
    """A file name beside the JSON as ``write_model_file`` makes them: ``<stem>-<sha16><suffix>``."""
    return {"type": "string", "maxLength": 255, "pattern": r"^[A-Za-z0-9_.+-]+-[0-9a-f]{16}" + suffix.replace(".", r"\.") + "$"}


def _training_schema() -> dict:
    """The ``training`` metadata: :class:`TrainConfig`'s saved fields, each of its type."""
    def kind(value: Any) -> dict:
        if isinstance(value, bool):
            return {"type": "boolean"}
        if isinstance(value, int):
            return {"type": "integer"}
        if isinstance(value, float):
            return {"type": "number"}
        if isinstance(value, str):
            return _TEXT
        if isinstance(value, tuple):
            return {"type": "array", "maxItems": 64, "items": {"type": "integer"}}
        return {"type": ["string", "null"], "maxLength": 4096}

    props = {f.name: kind(getattr(TrainConfig, f.name, None)) for f in fields(TrainConfig)}
    return {"type": "object", "additionalProperties": False, "properties": props}


def _payload_schema() -> dict:
    env_options = {
        "type": "object", "additionalProperties": False,
        "properties": {
            "preset": _TEXT, "backend": {"enum": ["pymunk", "analytic"]},
            "action_scale_rad": {"type": "number", "exclusiveMinimum": 0, "maximum": MAX_ACTION_SCALE_RAD},
            "reward_scale_mm": {"type": "number", "exclusiveMinimum": 0},
            "reward_shape": {"enum": ["linear", "squared", "quadratic"]},
            "episode_length": {"type": "integer", "minimum": 1},
            "workspace_half_width_mm": {"type": "number", "exclusiveMinimum": 0, "maximum": MAX_DOMAIN_HALF_WIDTH_MM},
            "phi_half_range_deg": {"type": "number", "minimum": 0, "maximum": MAX_PHI_HALF_RANGE_DEG},
        },
    }
    return {
        "type": "object", "additionalProperties": False,
        "required": ["algorithm", "architecture", "weights_file", "weights_sha256", "weights_format", "base_file",
                     "base_payload_sha256", "obs_normalisation_version", "action_scale_rad"],
        "dependentRequired": {"training_zip_file": ["training_zip_sha256"],
                              "training_zip_sha256": ["training_zip_file"]},
        "properties": {
            "algorithm": {"enum": list(ALGORITHMS)},
            "architecture": actor_architecture_schema(),
            "weights_file": _sidecar_name(".pt"), "weights_sha256": _HEX64,
            "weights_format": {"const": WEIGHTS_FORMAT},
            # the SB3 zip, for resuming training only: load never opens it
            "training_zip_file": _sidecar_name(".zip"), "training_zip_sha256": _HEX64,
            "base_file": {"type": "string", "minLength": 1, "maxLength": 4096},
            "base_sha256": _HEX64, "base_payload_sha256": _HEX64,
            "obs_normalisation_version": {"const": OBS_NORMALISATION_VERSION},
            "action_scale_rad": {"type": "number", "exclusiveMinimum": 0, "maximum": MAX_ACTION_SCALE_RAD},
            "versions": {"type": "object", "maxProperties": 64, "additionalProperties": _TEXT},
            "training": _training_schema(),
            "env_options": env_options,
            "source": {"type": "object", "additionalProperties": False, "properties": {
                "preset": _TEXT, "robot_seed": {"type": ["integer", "null"]}, "noise_seed": {"type": ["integer", "null"]},
                "seed": {"type": ["integer", "null"]}, "backend": _TEXT, "note": _TEXT}},
            "budget": {"type": "object", "additionalProperties": False, "properties": {
                "env_steps": _COUNT, "measurements": _COUNT, "relabelled_transitions": _COUNT, "note": _TEXT}},
            "seed": {"type": "integer"},
            # figures of the training study, for the reader; nothing is computed from them
            "evaluation": {"type": "object", "additionalProperties": False, "properties": {
                "approaches_per_point": {"type": "integer", "minimum": 1}, "per_seed": {"type": "array"},
                "summary": {"type": "object"}, "floor": {"type": "object"}}},
            "converted": {"type": "object", "additionalProperties": False, "properties": {
                "from_zip_sha256": _HEX64, "from_policy_weights_sha256": _HEX64, "from_json_sha256": _HEX64,
                "trained_base_sha256": _HEX64, "trained_base_payload_sha256": _HEX64,
                "trained_versions": {"type": "object", "additionalProperties": _TEXT}, "note": _TEXT}},
        },
    }


#: JSON Schema (Draft 2020-12) of an ``rl-policy`` payload, checked by ``compensation.read_model_file``
#: before anything is built from it (no SB3 or torch needed to check it).
PAYLOAD_SCHEMA: dict = _payload_schema()


class _Progress:
    """An SB3 callback factory showing a tqdm bar over the env steps (measurements)."""

    @staticmethod
    def make(total: int, desc: str, disable: bool):
        from stable_baselines3.common.callbacks import BaseCallback
        from tqdm import tqdm

        class Bar(BaseCallback):
            def _on_training_start(self) -> None:
                self.bar = tqdm(total=total, desc=desc, unit="meas", file=sys.stderr, disable=disable,
                                leave=False, mininterval=1.0)

            def _on_step(self) -> bool:
                self.bar.update(self.training_env.num_envs)
                rewards = [ep["r"] / ep["l"] for ep in list(self.model.ep_info_buffer)[-5:]] if \
                    self.model.ep_info_buffer else []
                if rewards and self.n_calls % 500 == 0:
                    # mean reward per step of the last episodes
                    self.bar.set_postfix(reward=f"{np.mean(rewards):.3f}")
                return True

            def _on_training_end(self) -> None:
                self.bar.close()

        return Bar()


def make_env(base: Compensator, cfg: TrainConfig, seed: int):
    """``FourRRR-v0`` on ``base`` with the config's options, counting measurements, Monitor-wrapped, seeded."""
    import gymnasium as gym
    from stable_baselines3.common.monitor import Monitor

    import fourrrr  # noqa: F401  registers FourRRR-v0

    class CountMeasurements(gym.Wrapper):
        """Counts env steps and resets: each is one tracker measurement."""

        def __init__(self, env):
            super().__init__(env)
            self.measurement_counts = {"steps": 0, "resets": 0}

        def reset(self, **kwargs):
            self.measurement_counts["resets"] += 1
            return self.env.reset(**kwargs)

        def step(self, action):
            self.measurement_counts["steps"] += 1
            return self.env.step(action)

    env = gym.make("FourRRR-v0", base_compensator=base, **cfg.env_options())
    env = Monitor(CountMeasurements(env))
    env.reset(seed=seed)
    env.action_space.seed(seed)
    return env


def train(base_file: str | os.PathLike, cfg: TrainConfig) -> tuple[Any, Compensator, dict]:
    """Train a policy on top of the compensator in ``base_file``. Returns (SB3 model, base, info).

    info: ``measurements`` (env steps = tracker measurements used), ``train_s``.
    """
    import torch

    algo = algorithm_class(cfg.algorithm)
    if cfg.critic not in ("error-model", "reward-fit", "mlp"):
        raise InputError(f"critic must be 'error-model', 'reward-fit' or 'mlp', got {cfg.critic!r}")
    if cfg.activation not in ("tanh", "relu"):
        raise InputError(f"activation must be 'tanh' or 'relu', got {cfg.activation!r}")
    if cfg.hindsight_copies < 0:
        raise InputError(f"hindsight_copies must be >= 0, got {cfg.hindsight_copies}")
    off_policy = cfg.algorithm.upper() in ("SAC", "TD3")
    if off_policy and (cfg.critic != "mlp" or cfg.hindsight_copies > 0) and cfg.gamma != 0:
        # the error-model critic is a one-step reward model, and a twin's successor is the real one
        raise InputError(f"gamma must be 0 with critic={cfg.critic!r} or hindsight twins (got gamma={cfg.gamma}); "
                         "use --critic mlp --hindsight-copies 0 for gamma > 0")
    if cfg.tensorboard:
        try:
            import tensorboard  # noqa: F401
        except ImportError:
            raise MissingDependencyError('--tensorboard needs the tensorboard package (pip install -e ".[tensorboard]")') from None
    base = load_compensator(base_file)
    threads = torch.get_num_threads()
    torch.set_num_threads(max(1, int(cfg.threads)))
    try:
        env = make_env(base, cfg, cfg.seed)
        kwargs: dict[str, Any] = dict(seed=cfg.seed, device="cpu", verbose=0, learning_rate=cfg.learning_rate,
                                      gamma=cfg.gamma, tensorboard_log=cfg.tensorboard or None,
                                      policy_kwargs={"net_arch": list(cfg.net_arch),
                                                     "activation_fn": {"tanh": torch.nn.Tanh, "relu": torch.nn.ReLU}[cfg.activation]})
        policy: Any = "MlpPolicy"
        if off_policy:
            from fourrrr.rl import parts
            from fourrrr_env.env import normalise_observation

            copies = cfg.hindsight_copies
            kwargs.update(batch_size=cfg.batch_size, learning_starts=min(cfg.learning_starts, cfg.total_timesteps),
                          train_freq=cfg.train_freq, gradient_steps=cfg.gradient_steps,
                          buffer_size=max(cfg.total_timesteps, 1) * (1 + copies))
            if cfg.algorithm.upper() == "SAC":
                kwargs["ent_coef"] = cfg.ent_coef if cfg.ent_coef.startswith("auto") else float(cfg.ent_coef)
            else:
                from stable_baselines3.common.noise import NormalActionNoise

                kwargs["action_noise"] = NormalActionNoise(np.zeros(N_CHAINS), np.full(N_CHAINS, cfg.action_noise_std))
            sac = cfg.algorithm.upper() == "SAC"
            if cfg.critic != "mlp":
                policy = parts.ErrorModelSACPolicy if sac else parts.ErrorModelTD3Policy
                kwargs["policy_kwargs"]["reward_shape"] = cfg.reward_shape
            if cfg.critic == "error-model":
                algo = parts.ErrorModelSAC if sac else parts.ErrorModelTD3
            if copies or cfg.critic == "error-model":
                kwargs["replay_buffer_class"] = parts.HindsightReplayBuffer
                kwargs["replay_buffer_kwargs"] = {"hindsight": parts.Hindsight(
                    base_command=base.command, reward_for=env.unwrapped.reward_for, normalise=normalise_observation,
                    action_scale_rad=cfg.action_scale_rad, copies=copies,
                    error_for=env.unwrapped.reward_error if cfg.critic == "error-model" else None,
                    sigma_mm=cfg.hindsight_sigma_um * 1e-3, seed=cfg.seed)}
        else:  # PPO: no replay buffer, no Q critic
            kwargs.update(n_steps=min(1024, max(64, cfg.total_timesteps)), batch_size=64)
        model = algo(policy, env, **kwargs)
        bar = _Progress.make(cfg.total_timesteps, f"{cfg.algorithm} seed {cfg.seed}", not cfg.progress)
        bar.reward_scale_mm = cfg.reward_scale_mm
        t0 = time.perf_counter()
        model.learn(total_timesteps=cfg.total_timesteps, callback=bar,
                    tb_log_name=f"{cfg.algorithm.lower()}_seed{cfg.seed}")
        train_s = time.perf_counter() - t0
        counter = env.get_wrapper_attr("measurement_counts")
        steps, resets = counter["steps"], counter["resets"]
        buffer = getattr(model, "replay_buffer", None)
        relabelled = int(getattr(buffer, "relabelled", 0))
        # the buffer (and its hindsight helper, which holds the base and the env) is not part of a policy
        if hasattr(model, "replay_buffer_kwargs"):
            model.replay_buffer_kwargs = {}
        env.close()
    finally:
        torch.set_num_threads(threads)
    # every step measures once; every reset moves the robot home and measures it too
    return model, base, {"steps": steps, "measurements": steps + resets, "resets": resets,
                         "relabelled_transitions": relabelled, "train_s": train_s}


# --- evaluation -----------------------------------------------------------------------------------

def _cell(preset: str, backend: str, seed: int):
    from fourrrr.measure.cell import SimulatedCell
    from fourrrr.robots.presets import make_robot

    cell = SimulatedCell(make_robot(preset, backend=backend, seed=0), LaserTracker())
    cell.reset(seed)
    return cell


def approach_sequence(approaches: int = APPROACHES, seed: int = 0, points: FloatArray = TEST_POINTS,
                      half_width_mm: float = WORKSPACE_HALF_WIDTH_MM) -> tuple[FloatArray, npt.NDArray[np.int64]]:
    """Targets visited in the held-out test: for each point, ``approaches`` times (random previous
    target, the point), interleaved over the points in a seeded random order.

    Returns (targets (2 n_points approaches, 3), index (n_points approaches,) of the rows that are
    held-out points) and the point number of each such row via ``targets``.
    """
    rng = np.random.default_rng([EVAL_SEED, seed])
    order = rng.permutation(np.repeat(np.arange(len(points)), approaches))
    prev = np.column_stack([rng.uniform(-half_width_mm, half_width_mm, (order.size, 2)), np.zeros(order.size)])
    seq = np.empty((2 * order.size, 3))
    seq[0::2] = prev
    seq[1::2] = points[order]
    return seq, order


def _commands(comp: Compensator | None, seq: FloatArray) -> FloatArray:
    if comp is None:
        from fourrrr.model.geometry import Geometry
        from fourrrr.model.kinematics import inverse

        return inverse(Geometry.nominal(), seq)
    return np.asarray(comp.command(seq), dtype=np.float64).reshape(seq.shape[0], N_CHAINS)


def run_sequence(cmds: FloatArray, targets: FloatArray, *, preset: str = "paper", backend: str = "pymunk",
                 seed: int = 0) -> dict[str, FloatArray]:
    """Move a fresh robot cell (noise streams from ``seed``) through ``cmds``; true and measured errors (n, 3)."""
    from fourrrr.measure import pose_from_points

    cell = _cell(preset, backend, seed)
    true = np.empty_like(targets)
    meas = np.empty_like(targets)
    for i, c in enumerate(cmds):
        m1, m2 = cell.move(c)
        meas[i] = pose_from_points(np.asarray(m1), np.asarray(m2))
        true[i] = cell.true_pose
    return {"true": _err(true, targets), "measured": _err(meas, targets)}


def _err(poses: FloatArray, targets: FloatArray) -> FloatArray:
    e = poses - targets
    e[:, 2] = (e[:, 2] + np.pi) % (2 * np.pi) - np.pi
    return e


def evaluate_approaches(compensators: dict[str, Compensator | None], *, approaches: int = APPROACHES, seed: int = 0,
                        preset: str = "paper", backend: str = "pymunk") -> dict[str, dict[str, FloatArray]]:
    """The held-out test (module doc): errors at the held-out rows, ``{name: {"true", "measured", "point"}}``.

    Every compensator gets the same approach sequence and the same robot noise streams
    (``[EVAL_SEED, seed]``); commands are computed open loop for the whole sequence at once
    (an :class:`RLCompensator` sees each row's previous target). None = nominal inverse kinematics.
    """
    seq, order = approach_sequence(approaches, seed)
    out = {}
    for name, comp in compensators.items():
        r = run_sequence(_commands(comp, seq), seq, preset=preset, backend=backend, seed=EVAL_SEED + seed)
        out[name] = {"true": r["true"][1::2], "measured": r["measured"][1::2], "point": order}
    return out


def rms_stats(errors: FloatArray) -> dict[str, float]:
    """RMS position error [µm] and RMS phi error [deg] of errors (n, 3)."""
    pos = np.hypot(errors[:, 0], errors[:, 1])
    return {"pos_rms_um": float(np.sqrt(np.mean(pos ** 2)) * 1e3),
            "phi_rms_deg": float(np.degrees(np.sqrt(np.mean(errors[:, 2] ** 2)))),
            "pos_max_um": float(np.max(pos) * 1e3)}


def repeatability_floor(base: Compensator | None, *, repeats: int = FLOOR_REPEATS, seed: int = 0,
                        preset: str = "paper", backend: str = "pymunk") -> dict[str, float]:
    """The error a perfect deterministic model would still leave on P1..P8.

    Each point is approached ``repeats`` times along the *same* path (the same previous target and
    the same commands); a deterministic compensator can at best remove the mean of those attained
    poses, so the RMS scatter about each point's mean (servo noise + slips; plus tracker noise in
    the measured version) is the floor. Also returned: the scatter about each point's mean over
    *random* approaches, what a model that knows the target but not the approach can at best reach.
    """
    rng = np.random.default_rng([EVAL_SEED, seed, 1])
    prev = np.column_stack([rng.uniform(-WORKSPACE_HALF_WIDTH_MM, WORKSPACE_HALF_WIDTH_MM, (len(TEST_POINTS), 2)),
                            np.zeros(len(TEST_POINTS))])
    order = np.repeat(np.arange(len(TEST_POINTS)), repeats)
    seq = np.empty((2 * order.size, 3))
    seq[0::2] = prev[order]
    seq[1::2] = TEST_POINTS[order]
    cmds = _commands(base, seq)
    r = run_sequence(cmds, seq, preset=preset, backend=backend, seed=EVAL_SEED + seed + 1)
    out = {}
    for key in ("true", "measured"):
        e = r[key][1::2]
        dev = np.concatenate([e[order == i] - e[order == i].mean(axis=0) for i in range(len(TEST_POINTS))])
        dev *= math.sqrt(repeats / (repeats - 1))  # unbiased scatter about an estimated mean
        s = rms_stats(dev)
        out[f"{key}_pos_rms_um"], out[f"{key}_phi_rms_deg"] = s["pos_rms_um"], s["phi_rms_deg"]
    return out


def target_only_floor(errors: FloatArray, point: npt.NDArray[np.int64]) -> dict[str, float]:
    """RMS scatter of errors about each held-out point's mean (random approaches): what a model of
    the target alone (no approach direction) can at best reach on this sequence."""
    dev = []
    for i in np.unique(point):
        e = errors[point == i]
        dev.append((e - e.mean(axis=0)) * math.sqrt(len(e) / max(len(e) - 1, 1)))
    s = rms_stats(np.concatenate(dev))
    return {"pos_rms_um": s["pos_rms_um"], "phi_rms_deg": s["phi_rms_deg"]}


# --- the study ------------------------------------------------------------------------------------

@dataclass
class StudyResult:
    per_seed: list[dict] = field(default_factory=list)
    summary: dict = field(default_factory=dict)
    floor: dict = field(default_factory=dict)
    table: str = ""
    model_path: Path | None = None
    timings: dict = field(default_factory=dict)


def _mean_std(values: list[float]) -> tuple[float, float]:
    a = np.asarray(values, dtype=np.float64)
    return float(a.mean()), float(a.std(ddof=1)) if a.size > 1 else 0.0


def run_study(*, base_file: str | os.PathLike = DEFAULT_BASE, out: str | os.PathLike | None = DEFAULT_OUT,
              seeds: tuple[int, ...] = (0, 1, 2), approaches: int = APPROACHES, evaluate: bool = True,
              config: TrainConfig | None = None, quiet: bool = False, workers: int | None = None) -> StudyResult:
    """Train one policy per seed, evaluate each against its base on the same approaches, print a table.

    The seeds train in parallel, one process each, up to ``workers`` (default: the CPU count);
    each run is seeded, so the result does not depend on how many run at once.

    The policy of the first seed is saved to ``out`` (:func:`save_policy`: ``<stem>.json`` with the
    evaluation figures in its metadata, the actor's weights and the SB3 training zip beside it).
    """
    cfg = config or TrainConfig()
    if cfg.algorithm.upper() not in ALGORITHMS:
        raise InputError(f"algorithm must be one of {', '.join(ALGORITHMS)}, got {cfg.algorithm!r}")
    if approaches < 1:
        raise InputError(f"approaches must be >= 1, got {approaches}")
    log = (lambda *a: None) if quiet else (lambda *a: print(*a, flush=True))
    t_start = time.perf_counter()
    res = StudyResult()
    saved = None
    configs = [TrainConfig(**{**asdict(cfg), "seed": int(seed)}) for seed in seeds]
    n_workers = max(1, min(len(configs), workers or os.cpu_count() or 1))
    jobs = [(str(base_file), c, approaches, evaluate, k == 0 and bool(out)) for k, c in enumerate(configs)]
    rows: dict[int, tuple[dict, tuple[PolicyNet, bytes] | None]] = {}
    if n_workers == 1:
        for k, job in enumerate(jobs):
            rows[k] = _seed_job(*job)
            _log_seed(log, rows[k][0], evaluate)
    else:
        # one seed per process: the seeds are independent
        with single_thread_pool(n_workers) as ex:
            futs = {ex.submit(_seed_job, *job): k for k, job in enumerate(jobs)}
            for f in cf.as_completed(futs):
                rows[futs[f]] = f.result()
                _log_seed(log, rows[futs[f]][0], evaluate)
    res.per_seed = [rows[k][0] for k in range(len(jobs))]
    if out:
        saved = (rows[0][1], configs[0], rows[0][0])
    if evaluate:
        res.floor = repeatability_floor(load_compensator(base_file), seed=0, preset=cfg.preset, backend=cfg.backend)
        res.summary = _summarise(res.per_seed)
        res.table = format_table(res, cfg, approaches)
        log(res.table)
    if saved is not None:
        (actor, zdata), c, row = saved
        meta = {"training": {**{k: v for k, v in asdict(c).items() if k not in ("tensorboard", "progress")},
                             "net_arch": list(c.net_arch)},
                "env_options": c.env_options(),
                "source": {"preset": c.preset, "robot_seed": None, "backend": c.backend,
                           "note": "trained in FourRRR-v0 on the preset's embedded robot"},
                "budget": {"env_steps": row["steps"], "measurements": row["measurements"],
                           "relabelled_transitions": row.get("relabelled_transitions", 0),
                           "note": "every env step (and every episode's home move) is one tracker measurement; "
                                   "hindsight twins are relabelled copies of those, no measurement"},
                "seed": int(c.seed)}
        if evaluate:
            meta["evaluation"] = {"approaches_per_point": approaches, "per_seed": _jsonable(res.per_seed),
                                  "summary": _jsonable(res.summary), "floor": _jsonable(res.floor)}
        res.model_path = Path(out).with_suffix(".json")
        save_policy(actor, res.model_path, base_file=base_file, algorithm=c.algorithm,
                    action_scale_rad=c.action_scale_rad, extra=meta, training_zip=zdata)
        log(f"saved {res.model_path} (+ the actor's weights and the SB3 training zip beside it)")
    res.timings["total_s"] = time.perf_counter() - t_start
    log(f"(total {res.timings['total_s']:.0f} s)")
    return res


def _seed_job(base_file: str, c: TrainConfig, approaches: int, evaluate: bool,
              want_policy: bool) -> tuple[dict, tuple[PolicyNet, bytes] | None]:
    """Train one seed and test it (in a worker process): (row of figures, (the exported actor, the SB3
    zip) if wanted). The actor is exported here, from the live model, so that saving it never
    needs to unpickle the zip."""
    model, base, info = train(base_file, c)
    comp = RLCompensator(model, base, c.action_scale_rad, {"env_options": c.env_options()})
    row: dict[str, Any] = {"seed": int(c.seed), **info}
    if evaluate:
        t0 = time.perf_counter()
        ev = evaluate_approaches({"base": base, "policy": comp}, approaches=approaches, seed=int(c.seed),
                                 preset=c.preset, backend=c.backend)
        row["eval_s"] = time.perf_counter() - t0
        for name, e in ev.items():
            for key in ("true", "measured"):
                row[f"{name}_{key}"] = rms_stats(e[key])
        row["base_target_only_floor"] = target_only_floor(ev["base"]["true"], ev["base"]["point"])
        row["improvement"] = 1.0 - row["policy_true"]["pos_rms_um"] / row["base_true"]["pos_rms_um"]
    return row, ((PolicyNet.from_sb3(model), zip_bytes(model)) if want_policy else None)


def _log_seed(log, row: dict, evaluate: bool) -> None:
    log(f"seed {row['seed']}: {row['measurements']} measurements, trained in {row['train_s']:.0f} s"
        + (f"; held-out RMS |δxy| base {row['base_true']['pos_rms_um']:.2f} µm -> policy "
           f"{row['policy_true']['pos_rms_um']:.2f} µm ({100 * row['improvement']:+.1f} %)" if evaluate else ""))


def _jsonable(x: Any) -> Any:
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    return x


def _summarise(rows: list[dict]) -> dict:
    s: dict[str, Any] = {}
    for name in ("base", "policy"):
        for key in ("true", "measured"):
            for stat in ("pos_rms_um", "phi_rms_deg"):
                s[f"{name}_{key}_{stat}"] = _mean_std([r[f"{name}_{key}"][stat] for r in rows])
    s["improvement"] = _mean_std([r["improvement"] for r in rows])
    s["measurements"] = _mean_std([r["measurements"] for r in rows])
    s["relabelled_transitions"] = _mean_std([r.get("relabelled_transitions", 0) for r in rows])
    s["target_only_floor_pos_rms_um"] = _mean_std([r["base_target_only_floor"]["pos_rms_um"] for r in rows])
    return s


def format_table(res: StudyResult, cfg: TrainConfig, approaches: int) -> str:
    s, f = res.summary, res.floor
    n = len(res.per_seed)
    pm = lambda v, d=2: f"{v[0]:.{d}f} ± {v[1]:.{d}f}"  # noqa: E731
    lines = [f"Held-out test: P1..P8, {approaches} approaches each from random previous targets, open loop, "
             f"'{cfg.preset}' robot ({cfg.backend}); mean ± std over {n} training seed(s)",
             f"{'':<26}{'RMS |δxy| true [µm]':>22}{'RMS δφ true [°]':>22}{'RMS |δxy| meas. [µm]':>24}",
             f"{'base compensator':<26}{pm(s['base_true_pos_rms_um']):>22}{pm(s['base_true_phi_rms_deg'], 5):>22}"
             f"{pm(s['base_measured_pos_rms_um']):>24}",
             f"{cfg.algorithm + ' policy + base':<26}{pm(s['policy_true_pos_rms_um']):>22}"
             f"{pm(s['policy_true_phi_rms_deg'], 5):>22}{pm(s['policy_measured_pos_rms_um']):>24}",
             f"improvement of the policy on its base (true |δxy| RMS): {100 * s['improvement'][0]:.1f} ± "
             f"{100 * s['improvement'][1]:.1f} %  (bar: {100 * TARGET_IMPROVEMENT:.0f} %)",
             f"measurement budget of the policy: {s['measurements'][0]:.0f} tracker measurements per seed "
             f"({cfg.total_timesteps} env steps + one home move per episode), on top of the base's 48"
             + (f"; plus {s['relabelled_transitions'][0]:.0f} hindsight twins (no measurements)"
                if s["relabelled_transitions"][0] > 0 else ""),
             f"repeatability floor (same path repeated {FLOOR_REPEATS}x, perfect deterministic model): "
             f"{f['true_pos_rms_um']:.2f} µm, {f['true_phi_rms_deg']:.5f}° true; "
             f"{f['measured_pos_rms_um']:.2f} µm measured",
             f"target-only floor (scatter about each point's mean over random approaches, base): "
             f"{pm(s['target_only_floor_pos_rms_um'])} µm",
             f"base / floor = {s['base_true_pos_rms_um'][0] / f['true_pos_rms_um']:.2f} "
             f"(a {100 * TARGET_IMPROVEMENT:.0f} % gain needs base/floor > {1 / (1 - TARGET_IMPROVEMENT):.2f}; "
             f"within {FLOOR_RATIO_LIMIT}x of the floor it is out of reach)"]
    return "\n".join(lines)
