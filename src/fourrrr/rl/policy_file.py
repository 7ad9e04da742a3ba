"""The files of a policy: save (:func:`save_policy`), load to command (:func:`load_policy`, no unpickling),
and the SB3 training zip (:func:`load_sb3_for_training`, unpickles, on ``trust=True`` only)."""

from __future__ import annotations

import hashlib
import io
import json
import os
import platform
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

import numpy as np

from fourrrr.compensation import (
    KINDS,
    ModelFileError,
    read_model_envelope,
    read_model_file,
    read_sidecar,
    sidecar_name,
    validate,
    write_model_file,
)
from fourrrr.compensation.framed import as_recorded, parse_instrument_record
from fourrrr.errors import InputError
from fourrrr.model.description import RobotDescription, expect_robot
from fourrrr.rl.actor import SQUASHED, WEIGHTS_FORMAT, ActorError, PolicyNet
from fourrrr.rl.algos import algorithm_class
from fourrrr.rl.policy import KIND, RLCompensator, robot_of_compensator
from fourrrr.rl.schema import PAYLOAD_SCHEMA
from fourrrr.rl.spaces import FEEDBACK_SLOTS, OBS_NORMALISATION_VERSION, spaces_of

if TYPE_CHECKING:
    from stable_baselines3.common.base_class import BaseAlgorithm

__all__ = [
    "UnpicklingWarning",
    "WRITTEN_BY_SAVE",
    "base_digest",
    "check_policy_robot",
    "from_payload",
    "load_policy",
    "load_sb3_for_training",
    "save_policy",
    "sb3_from_zip",
    "sha256_file",
    "versions",
    "zip_bytes",
]


def sha256_file(path: str | os.PathLike) -> str:
    """SHA-256 of the model file ``path`` (read bounded, regular files only)."""
    from fourrrr.io.files import read_input_bytes
    from fourrrr.io.model_file import MAX_MODEL_FILE_BYTES

    return hashlib.sha256(read_input_bytes(path, "model file", MAX_MODEL_FILE_BYTES)).hexdigest()


def versions() -> dict[str, str]:
    import gymnasium
    import stable_baselines3
    import torch

    import fourrrr

    return {
        "stable_baselines3": stable_baselines3.__version__,
        "torch": torch.__version__,
        "gymnasium": gymnasium.__version__,
        "numpy": np.__version__,
        "fourrrr": fourrrr.__version__,
        "python": platform.python_version(),
    }


def zip_bytes(model: Any) -> bytes:
    """An SB3 model's ``save`` output (the zip) in memory."""
    buf = io.BytesIO()
    model.save(buf)
    return buf.getvalue()


#: Payload fields :func:`save_policy` writes itself (the rest of a policy's metadata is ``extra``).
WRITTEN_BY_SAVE = (
    "algorithm",
    "architecture",
    "weights_file",
    "weights_sha256",
    "weights_format",
    "training_zip_file",
    "training_zip_sha256",
    "base_file",
    "base_sha256",
    "base_payload_sha256",
    "obs_normalisation_version",
    "action_scale_rad",
    "versions",
)


def save_policy(
    model: Any,
    path: str | os.PathLike,
    *,
    base_file: str | os.PathLike,
    algorithm: str,
    action_scale_rad: float,
    extra: dict | None = None,
    training_zip: bytes | None = None,
) -> Path:
    """Save a policy as an ``rl-policy`` compensator; returns the JSON's path.

    ``model``: an SB3 model (its actor is exported, and its ``save`` zip kept for resuming
    training) or a :class:`~fourrrr.rl.actor.PolicyNet` (then ``training_zip``, if given, is kept).
    Files, each written atomically by ``compensation.write_model_file``, sidecars first:
    ``<stem>-<sha16>.pt`` (the actor's tensors, what :func:`load_policy` reads), ``<stem>-<sha16>.zip``
    (the SB3 zip, opened only by :func:`load_sb3_for_training`), then ``<stem>.json`` (architecture,
    both files' names and SHA-256, the base compensator file and its digest, versions, ``extra``).
    ``base_file`` is stored relative to the JSON's directory. The envelope records the robot the
    policy was trained for: the base model's (``compensation.recorded_robot``); a policy whose
    sizes are not that robot's (6 + n observations, n actions) is refused before anything is written.
    """
    path = Path(path)
    if path.suffix != ".json":
        path = path.with_suffix(".json")
    if isinstance(model, PolicyNet):
        actor, zdata = model, training_zip
    else:
        actor, zdata = PolicyNet.from_sb3(model), training_zip if training_zip is not None else zip_bytes(model)
    from fourrrr.compensation import recorded_robot, robot_record
    from fourrrr.io.shipped import model_or_shipped

    # as every reader of a model file does: "models/<name>" is the shipped model from any working directory
    base_file = model_or_shipped(base_file)

    robot = recorded_robot(base_file)
    # a base calibrated with a lab's instrument: the policy takes targets in that frame too
    instrument = read_model_envelope(base_file).instrument
    _check_sizes(actor.architecture, robot, path, bool((extra or {}).get("env_options", {}).get("observe_error")))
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
        **{k: v for k, v in (extra or {}).items() if k not in WRITTEN_BY_SAVE},
    }
    sidecars = {"weights_file": (".pt", actor.weights_bytes())}
    if zdata is not None:
        sidecars["training_zip_file"] = (".zip", zdata)
    # never write a file load_policy would refuse: the schema, with the names write_model_file will give
    named = {
        f"{field.removesuffix('_file')}_sha256": hashlib.sha256(data).hexdigest()
        for field, (_, data) in sidecars.items()
    }
    named.update({field: sidecar_name(path, data, suffix) for field, (suffix, data) in sidecars.items()})
    validate({**payload, **named}, PAYLOAD_SCHEMA, path, f"{KIND} model to save")
    return write_model_file(path, KIND, payload, sidecars=sidecars, robot=robot_record(robot), instrument=instrument)


#: Metadata of a compensator file that does not change what it commands: a base retrained to the
#: same weights under other library versions is still the base the policy was trained on.
_VOLATILE_KEYS = ("versions",)


def _payload_digest(payload: dict) -> str:
    """SHA-256 of a payload (sorted-key JSON) without :data:`_VOLATILE_KEYS` and without the names of
    its sidecars: ``write_model_file`` names a sidecar after the JSON's stem and the sidecar's
    content, whose SHA-256 (``<field>_sha256``) stays in. A base copied or re-saved under another
    name is the same model."""
    kept = {
        k: v
        for k, v in payload.items()
        if k not in _VOLATILE_KEYS and not (k.endswith("_file") and f"{k.removesuffix('_file')}_sha256" in payload)
    }
    return hashlib.sha256(json.dumps(kept, sort_keys=True).encode()).hexdigest()


def _frame_of(record: Any, path: str | os.PathLike) -> tuple[str, dict | None]:
    """What a model file's instrument record means: (its instrument's SHA-256, its registration as a
    dict; None in the base frame); a format-2 or 3 file's absent record is the paper's tracker."""
    instrument, registration = parse_instrument_record(record, path)
    return instrument.sha256, None if registration is None else registration.to_dict()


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


def _check_sizes(arch: dict, robot: RobotDescription, path: Path, observe_error: bool = False) -> None:
    """Refuse an actor whose sizes are not those of ``robot``'s env (6 + n observations, n actions;
    3 observations more where it observes the last measured error)."""
    sp = spaces_of(robot)
    obs_size = sp.obs_size + (FEEDBACK_SLOTS if observe_error else 0)
    if arch["obs_size"] != obs_size or arch["action_size"] != sp.n_chains:
        raise ModelFileError(
            f"{path}: policy takes {arch['obs_size']} observations and gives {arch['action_size']} "
            f"actions; the env of robot {robot.name!r} ({robot.n_chains} chains"
            f"{', observing the last error' if observe_error else ''}) has {obs_size} and {sp.n_chains}"
        )


def check_policy_robot(policy_robot: RobotDescription, wanted: RobotDescription, path: str | os.PathLike) -> None:
    """Refuse (one line) a policy trained for another robot than ``wanted``."""
    want = expect_robot(wanted, f"policy {path}")
    if policy_robot != want:
        raise ModelFileError(
            f"{path}: policy was trained for robot {policy_robot.name!r} (sha256 {policy_robot.sha256[:16]}), "
            f"not {want.name!r} (sha256 {want.sha256[:16]})"
        )


def from_payload(payload: dict, path: str | os.PathLike) -> RLCompensator:
    """Loader of ``compensation.KINDS["rl-policy"]``: the actor from its weights file (tensors only,
    ``torch.load(weights_only=True)``) and the base compensator, both checked against the SHA-256
    in the payload. Nothing is unpickled and SB3 is not imported; the training zip is not opened.

    The policy's robot is the one its file records (the paper's for a file from before robot files);
    the base must be a model of that robot and the actor of that robot's sizes."""
    from fourrrr.compensation import recorded_robot

    path = Path(path)
    validate(payload, PAYLOAD_SCHEMA, path, f"{KIND} model")  # also when called without read_model_file
    robot = recorded_robot(path)
    arch = payload["architecture"]
    _check_sizes(arch, robot, path, bool(payload.get("env_options", {}).get("observe_error")))
    if arch["squash_output"] != SQUASHED[payload["algorithm"]]:
        raise ModelFileError(
            f"{path}: a {payload['algorithm']} actor has squash_output="
            f"{SQUASHED[payload['algorithm']]}, the file says {arch['squash_output']}"
        )
    bpath = _find_base(path, payload["base_file"])
    # the base is read once: its digest is checked on the very payload it is built from
    benvelope = read_model_envelope(bpath)
    bkind, bpayload = benvelope.kind, benvelope.payload
    if bkind == KIND:
        raise ModelFileError(f"{path}: its base compensator {bpath} is itself an {KIND}; the base must be a model")
    if _payload_digest(bpayload) != payload["base_payload_sha256"]:
        raise ModelFileError(
            f"{path}: base compensator {bpath} has changed since the policy was trained on it "
            f"(SHA-256 mismatch); retrain the policy on the new base"
        )
    wpath, data = read_sidecar(
        path, "weights_file", payload["weights_file"], payload["weights_sha256"], "policy weights"
    )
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
    base_robot = robot_of_compensator(base)
    if base_robot is not None and base_robot != robot:
        raise ModelFileError(
            f"{path}: policy was trained for robot {robot.name!r} (sha256 {robot.sha256[:16]}), its base "
            f"compensator {bpath} is a model of {base_robot.name!r} (sha256 {base_robot.sha256[:16]})"
        )
    if _frame_of(read_model_envelope(path).instrument, path) != _frame_of(benvelope.instrument, bpath):
        raise ModelFileError(
            f"{path}: the policy records another instrument or registration than its base compensator {bpath}"
        )
    # in the base frame: a policy whose base was calibrated with a lab's instrument is framed as its
    # file records (load_compensator, load_policy), so the policy sees base-frame poses, as in the env
    return RLCompensator(actor, base, payload["action_scale_rad"], dict(payload), robot=robot)


def load_policy(path: str | os.PathLike, robot: RobotDescription | None = None) -> Any:
    """Load an ``rl-policy`` file (``<stem>.json``) to command the robot: no unpickling, no SB3.
    ``robot``: refuse, with one line, a policy trained for another robot (None: no check). An
    :class:`~fourrrr.rl.policy.RLCompensator`, framed (``compensation.framed.as_recorded``) when its
    base was calibrated with a lab's instrument: its targets are then in that instrument's frame."""
    found = read_model_envelope(path, KIND)
    comp = as_recorded(from_payload(found.payload, Path(path)), found.instrument, path)
    if robot is not None:
        check_policy_robot(comp.robot, robot, path)
    return comp


class UnpicklingWarning(UserWarning):
    """An SB3 zip is being unpickled: it can run any code its author put in it."""


def sb3_from_zip(data: bytes, algorithm: str, *, trust: bool, what: str = "SB3 zip", critic: str | None = None) -> Any:
    """An SB3 model from its ``save`` zip (bytes). This **unpickles** (cloudpickle): the zip can run
    any code. Refused unless ``trust=True``; warns (:class:`UnpicklingWarning`) when it goes ahead.
    ``critic="error-model"`` loads it as :class:`~fourrrr.rl.parts.ErrorModelSAC` / ``TD3``."""
    if trust is not True:
        raise InputError(
            f"{what}: loading an SB3 zip unpickles it, which runs any code it holds; pass trust=True "
            f"only for a file you made (a deployed policy needs only fourrrr.rl.load_policy)"
        )
    import warnings

    warnings.warn(
        f"{what}: unpickling an SB3 zip (it can run code); do this only with a file you trust",
        UnpicklingWarning,
        stacklevel=3,
    )
    cls = cast("type[BaseAlgorithm]", algorithm_class(algorithm))
    if critic == "error-model":
        from fourrrr.rl import parts

        cls = cast("type[BaseAlgorithm]", (parts.error_model_classes(cls) or (cls,))[0])
    return cls.load(io.BytesIO(data), device="cpu")


def load_sb3_for_training(path: str | os.PathLike, *, trust: bool = False) -> Any:
    """The SB3 model of a policy file's training zip (``training_zip_file``), to resume training.

    This **unpickles** the zip: a crafted one runs arbitrary code, whatever its hashes say (they
    only prove the files belong together). Refused unless ``trust=True`` (a file you trained
    yourself); warns when it goes ahead. Deploying a policy never needs this: :func:`load_policy`.
    The model comes without a replay buffer or env: set them before ``learn``."""
    path = Path(path)
    _, payload = read_model_file(path, KIND)
    if "training_zip_file" not in payload:
        raise ModelFileError(f"{path}: this policy file has no SB3 training zip (training_zip_file)")
    zpath, data = read_sidecar(
        path, "training_zip_file", payload["training_zip_file"], payload["training_zip_sha256"], "SB3 training zip"
    )
    return sb3_from_zip(
        data, payload["algorithm"], trust=trust, what=str(zpath), critic=payload.get("training", {}).get("critic")
    )
