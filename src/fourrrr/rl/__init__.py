"""Residual policy learning: an RL policy adds a joint-space correction to the best compensator.

The policy is trained in ``FourRRR-v0`` (``fourrrr_env``; the paper's 4RRR) or ``PlanarRRR-v0`` (any
planar n-RRR, ``RLTrainConfig.robot``) on top of a base compensator of that robot (by default the
residual MLP of ``models/``) and learns, from *measured* errors on the robot, what a model fitted
to 48 poses (each approached from home) cannot know: the dependence of the error on the direction
the robot came from (joint clearance) and the use of the redundant servos as preload. A policy is
one robot's: its sizes are that robot's (6 + n observations, n actions), its file records the robot
(the envelope's, that of its base model), and :func:`load_policy` with ``robot=`` refuses another's.

This package is the only library code that imports stable-baselines3: :mod:`fourrrr.rl.parts` and
its replay buffer, :mod:`fourrrr.rl.hindsight`, hold the SB3 subclasses, and the modules import them
inside functions, for training only
(``import fourrrr`` never imports SB3, ``import fourrrr.rl`` imports neither SB3 nor torch, and
commanding a saved policy imports torch but not SB3). No module here imports the env package
``fourrrr_env`` (it sits above the library): training makes the env with ``gymnasium.make``.

Modules, one concept each: :mod:`~fourrrr.rl.spaces` (the env's observation and reward per robot,
:func:`spaces_of`, shared with the policy), :mod:`~fourrrr.rl.algos` (:data:`ALGOS`, the algorithm registry), :mod:`~fourrrr.rl.config`
(:class:`RLTrainConfig`), :mod:`~fourrrr.rl.policy` (:class:`RLCompensator`),
:mod:`~fourrrr.rl.policy_file` and :mod:`~fourrrr.rl.schema` (its files), :mod:`~fourrrr.rl.actor`
(the exported actor), :mod:`~fourrrr.rl.training`, :mod:`~fourrrr.rl.evaluation`,
:mod:`~fourrrr.rl.study`; :mod:`~fourrrr.rl.parts` (the SB3 subclasses).

- :func:`train`: train SAC (default), TD3, PPO or any algorithm of :data:`ALGOS`; every env step
  is one tracker measurement, so the training budget in measurements equals ``total_timesteps``
  (plus one home move per episode).
  SAC and TD3 use, by default, the pieces of :mod:`fourrrr.rl.parts` (and its replay buffer, :mod:`fourrrr.rl.hindsight`) that make the reward's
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
  and ``<stem>-<sha16>.zip`` (SB3's ``model.save``, for resuming training only). :func:`load_policy` (what
  ``fourrrr compensate`` and ``compensation.load_compensator`` use) reads the JSON and the tensors and never
  opens the zip: an SB3 zip is cloudpickle, and loading it runs any code it holds, whatever its
  hashes say. :func:`load_sb3_for_training` opens it, on ``trust=True`` only, with a warning.
  :func:`from_payload` refuses a changed weights file or base with
  :class:`fourrrr.errors.ModelFileError`.
- :func:`evaluate_approaches`: the held-out test: each of the robot's P1..P8 approached ``approaches`` times
  from random previous targets (seeded), open loop (no tracker in the loop), true and measured
  errors; the same approach sequence and noise streams for every compensator compared.
- :func:`repeatability_floor`: the error a perfect deterministic model would still show.
- :func:`run_study`: what ``python training/train_rl.py`` runs: train over seeds, evaluate policy vs
  base, floor, table, save.
"""

from __future__ import annotations

from fourrrr.rl.algos import ALGOS, algorithm_class
from fourrrr.rl.config import (
    DEFAULT_BASE,
    DEFAULT_OUT,
    POLICY_ACTION_SCALE_RAD,
    POLICY_REWARD_SCALE_MM,
    RLSettings,
    RLTrainConfig,
)
from fourrrr.rl.evaluation import (
    APPROACHES,
    EVAL_SEED,
    FLOOR_REPEATS,
    approach_sequence,
    evaluate_approaches,
    repeatability_floor,
    rms_stats,
    run_sequence,
    target_only_floor,
)
from fourrrr.rl.policy import (
    KIND,
    POLICY_DOMAIN_PHI_MARGIN_DEG,
    POLICY_DOMAIN_RAMP_MM,
    POLICY_DOMAIN_RAMP_PHI_DEG,
    RLCompensator,
)
from fourrrr.rl.policy_file import (
    UnpicklingWarning,
    base_digest,
    check_policy_robot,
    from_payload,
    load_policy,
    load_sb3_for_training,
    save_policy,
    sb3_from_zip,
    sha256_file,
    versions,
    zip_bytes,
)
from fourrrr.rl.schema import (
    MAX_ACTION_SCALE_RAD,
    MAX_DOMAIN_HALF_WIDTH_MM,
    MAX_FILE_PHI_HALF_RANGE_DEG,
    PAYLOAD_SCHEMA,
)
from fourrrr.rl.spaces import EPISODE_LENGTH, OBS_NORMALISATION_VERSION, WORKSPACE_HALF_WIDTH_MM, RobotSpaces, spaces_of
from fourrrr.rl.study import FLOOR_RATIO_LIMIT, TARGET_IMPROVEMENT, StudyResult, format_table, run_study
from fourrrr.rl.training import make_env, train

__all__ = [
    "ALGOS",
    "APPROACHES",
    "DEFAULT_BASE",
    "DEFAULT_OUT",
    "EPISODE_LENGTH",
    "EVAL_SEED",
    "FLOOR_RATIO_LIMIT",
    "FLOOR_REPEATS",
    "KIND",
    "MAX_ACTION_SCALE_RAD",
    "MAX_DOMAIN_HALF_WIDTH_MM",
    "MAX_FILE_PHI_HALF_RANGE_DEG",
    "OBS_NORMALISATION_VERSION",
    "PAYLOAD_SCHEMA",
    "POLICY_ACTION_SCALE_RAD",
    "POLICY_DOMAIN_PHI_MARGIN_DEG",
    "POLICY_DOMAIN_RAMP_MM",
    "POLICY_DOMAIN_RAMP_PHI_DEG",
    "POLICY_REWARD_SCALE_MM",
    "RLCompensator",
    "RobotSpaces",
    "StudyResult",
    "TARGET_IMPROVEMENT",
    "RLSettings",
    "RLTrainConfig",
    "UnpicklingWarning",
    "WORKSPACE_HALF_WIDTH_MM",
    "algorithm_class",
    "approach_sequence",
    "base_digest",
    "check_policy_robot",
    "evaluate_approaches",
    "format_table",
    "from_payload",
    "load_policy",
    "load_sb3_for_training",
    "make_env",
    "repeatability_floor",
    "rms_stats",
    "run_sequence",
    "run_study",
    "save_policy",
    "sb3_from_zip",
    "sha256_file",
    "spaces_of",
    "target_only_floor",
    "train",
    "versions",
    "zip_bytes",
]
