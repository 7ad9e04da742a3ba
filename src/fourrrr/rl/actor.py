"""The deployable policy: the actor's weights as plain tensors, its architecture as JSON, and a
pure-torch forward pass that gives what SB3's ``model.predict(obs, deterministic=True)`` gives.

Why. An SB3 ``.zip`` carries cloudpickled objects (spaces, classes, schedules): loading one runs
whatever code its author put there, and recomputing the JSON's hashes is all a crafted policy
needs. A deployed policy is only the deterministic actor, a small MLP, so that is all a policy
file holds: a flat dict of float32 tensors (``torch.save``, read back with
``torch.load(weights_only=True)``, which refuses any object that is not a tensor) and the layer
sizes, activation and output squashing, as JSON. Nothing is unpickled to command the robot.

The forward pass runs the same torch ops, in float32, as SB3's networks (``F.linear`` as
``nn.Linear``, ``torch.tanh`` / ``F.relu`` as ``nn.Tanh`` / ``nn.ReLU``), then SB3's own numpy
post-processing (``unscale_action`` for a squashed actor, ``np.clip`` to the action space
otherwise), so its actions equal SB3's bit for bit (``tests/test_rl_policy_file.py``):

- SAC: ``latent_pi`` (Linear, act, ...) -> ``mu`` (Linear) -> tanh (the mode of the squashed Gaussian);
- TD3: ``mu`` = (Linear, act, ..., Linear, Tanh);
- PPO: ``mlp_extractor.policy_net`` (Linear, act, ...) -> ``action_net`` (Linear) (the Gaussian's
  mean), clipped to the action space.

This module imports torch only inside functions, and never SB3: :meth:`PolicyNet.from_sb3`
reads the modules of a model it is given.
"""

from __future__ import annotations

import io
import re
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from fourrrr.errors import ActorError, InputError

#: Layout of the weights file: ``hidden.<i>.weight`` (units_i, inputs_i), ``hidden.<i>.bias``
#: (units_i,), ``out.weight`` (action_size, units_last), ``out.bias`` (action_size,), all float32.
WEIGHTS_FORMAT = "fourrrr-rl-actor-1"
ACTIVATIONS = ("tanh", "relu")
#: Output of each algorithm's deterministic actor: tanh-squashed, then SB3's ``unscale_action``
#: (SAC, TD3), or the raw Gaussian mean clipped to the action space (PPO).
SQUASHED = {"SAC": True, "TD3": True, "PPO": False}
# Bounds a policy file must respect (a crafted file could otherwise ask for a 10^9-unit layer):
# today's actor is 10 -> 64 -> 64 -> 4.
MAX_HIDDEN_LAYERS = 8  # [-]
MAX_LAYER_UNITS = 4096  # units per hidden layer [-]; 8 such layers are 512 MB of float32, past the sidecar limit
MAX_IO_SIZE = 256  # observation or action entries [-]
MAX_ACTION_BOUND = 1e6  # |low|, |high| of the action space [action units]


def architecture_schema() -> dict:
    """JSON Schema of :attr:`PolicyNet.architecture`."""
    size = {"type": "integer", "minimum": 1, "maximum": MAX_IO_SIZE}
    bounds = {
        "type": "array",
        "minItems": 1,
        "maxItems": MAX_IO_SIZE,
        "items": {"type": "number", "minimum": -MAX_ACTION_BOUND, "maximum": MAX_ACTION_BOUND},
    }
    return {
        "type": "object",
        "additionalProperties": False,
        "required": ["obs_size", "action_size", "hidden", "activation", "squash_output", "action_low", "action_high"],
        "properties": {
            "obs_size": size,
            "action_size": size,
            "hidden": {
                "type": "array",
                "minItems": 1,
                "maxItems": MAX_HIDDEN_LAYERS,
                "items": {"type": "integer", "minimum": 1, "maximum": MAX_LAYER_UNITS},
            },
            "activation": {"enum": list(ACTIVATIONS)},
            "squash_output": {"type": "boolean"},
            "action_low": bounds,
            "action_high": bounds,
        },
    }


def expected_shapes(architecture: dict) -> dict[str, tuple[int, ...]]:
    """Name -> shape of every tensor of the weights file of ``architecture``."""
    shapes: dict[str, tuple[int, ...]] = {}
    inputs = int(architecture["obs_size"])
    for i, units in enumerate(architecture["hidden"]):
        shapes[f"hidden.{i}.weight"] = (int(units), inputs)
        shapes[f"hidden.{i}.bias"] = (int(units),)
        inputs = int(units)
    shapes["out.weight"] = (int(architecture["action_size"]), inputs)
    shapes["out.bias"] = (int(architecture["action_size"]),)
    return shapes


@dataclass
class PolicyNet:
    """A deterministic MLP actor. ``architecture``: :func:`architecture_schema`; ``params``: name ->
    float32 tensor of :func:`expected_shapes`. ``predict`` has SB3's signature, so the compensator
    takes either."""

    architecture: dict
    params: dict[str, Any]

    def __post_init__(self) -> None:
        arch = self.architecture
        low, high = (np.asarray(arch[k], dtype=np.float32) for k in ("action_low", "action_high"))
        if low.shape != (arch["action_size"],) or high.shape != low.shape:
            raise ActorError(
                f"action_low / action_high must have action_size = {arch['action_size']} entries, "
                f"got {low.size} and {high.size}"
            )
        if not np.all(low < high):
            raise ActorError("action_low must be below action_high in every entry")
        # SB3 holds the bounds as the action space's float32 arrays; its arithmetic is on those
        self._low, self._high = low, high

    # --- forward ---
    def forward(self, obs: Any) -> Any:
        """The network's output tensor (n, action_size) float32 for observations (n, obs_size)."""
        import torch
        from torch.nn import functional as F

        act = torch.tanh if self.architecture["activation"] == "tanh" else F.relu
        x = obs
        for i in range(len(self.architecture["hidden"])):
            x = act(F.linear(x, self.params[f"hidden.{i}.weight"], self.params[f"hidden.{i}.bias"]))
        x = F.linear(x, self.params["out.weight"], self.params["out.bias"])
        return torch.tanh(x) if self.architecture["squash_output"] else x

    def predict(
        self, observation: npt.ArrayLike, state: Any = None, episode_start: Any = None, deterministic: bool = True
    ) -> tuple[npt.NDArray[np.float32], None]:
        """Actions (n, action_size) or (action_size,) float32 in [action_low, action_high] for
        observations (n, obs_size) or (obs_size,), as SB3's ``predict(..., deterministic=True)``."""
        import torch

        if not deterministic:
            raise InputError("a deployed policy is deterministic: predict(..., deterministic=True)")
        obs = np.array(observation)
        size = self.architecture["obs_size"]
        if not (obs.shape == (size,) or (obs.ndim == 2 and obs.shape[1] == size and obs.shape[0] > 0)):
            raise InputError(f"observation: expected shape ({size},) or (n, {size}), got {obs.shape}")
        single = obs.ndim == 1
        with torch.no_grad():
            # SB3: torch.as_tensor keeps the dtype, preprocess_obs casts a Box observation to float32
            out = self.forward(torch.as_tensor(obs.reshape(-1, size)).float()).numpy()
        if self.architecture["squash_output"]:
            # SB3's unscale_action, in its float32 arithmetic: not the identity to the last bit on [-1, 1]
            out = self._low + (0.5 * (out + 1.0) * (self._high - self._low))
        else:
            out = np.clip(out, self._low, self._high)
        return (out[0] if single else out), None

    # --- files ---
    def weights_bytes(self) -> bytes:
        """The weights file: ``torch.save`` of the flat dict, each tensor contiguous in its own storage."""
        import torch

        buf = io.BytesIO()
        torch.save({k: v.detach().cpu().contiguous().clone() for k, v in sorted(self.params.items())}, buf)
        return buf.getvalue()

    @classmethod
    def from_weights(cls, architecture: dict, data: bytes) -> PolicyNet:
        """The actor of a weights file (its bytes) and an architecture that a schema has accepted.
        Nothing is unpickled: ``torch.load(weights_only=True)`` builds tensors only, and refuses any
        other object. Raises :class:`ActorError` (one line) for anything but the expected tensors."""
        import torch

        try:
            state = torch.load(io.BytesIO(data), weights_only=True, map_location="cpu")
        except Exception as exc:  # noqa: BLE001 - whatever torch says, the file is not plain tensors
            raise ActorError(f"not a plain tensor file, refused without unpickling it ({_reason(exc)})") from None
        expect = expected_shapes(architecture)
        if not isinstance(state, dict) or set(state) != set(expect):
            names = sorted(state) if isinstance(state, dict) else type(state).__name__
            raise ActorError(f"holds {_short(str(names))}, not the tensors {sorted(expect)} of the architecture")
        params = {}
        for name, shape in expect.items():
            t = state[name]
            if (
                not isinstance(t, torch.Tensor)
                or t.layout != torch.strided
                or t.dtype != torch.float32
                or tuple(t.shape) != shape
            ):
                what = f"{t.dtype} {tuple(t.shape)}" if isinstance(t, torch.Tensor) else type(t).__name__
                raise ActorError(f"tensor {name} is {what}, the architecture needs float32 {shape}")
            if not bool(torch.isfinite(t).all()):
                raise ActorError(f"tensor {name} holds NaN or infinite values")
            params[name] = t.detach().contiguous()
        return cls(architecture, params)

    @classmethod
    def from_sb3(cls, model: Any) -> PolicyNet:
        """The deterministic actor of an SB3 SAC, TD3 or PPO model with a flat Box observation and action
        space and an MLP policy; anything else (gSDE, image or dict observations, another network) is
        an :class:`ActorError`: it would not be what ``predict`` does."""
        from torch import nn

        name = _algorithm_name(model)
        policy = model.policy
        if getattr(policy, "use_sde", False) or getattr(getattr(model, "actor", None), "use_sde", False):
            raise ActorError(f"{name} with gSDE is not exported (its deterministic action is not a plain MLP)")
        obs_space, act_space = model.observation_space, model.action_space
        if (
            type(obs_space).__name__ != "Box"
            or len(obs_space.shape) != 1
            or type(act_space).__name__ != "Box"
            or len(act_space.shape) != 1
        ):
            raise ActorError(f"only flat Box observation and action spaces are exported, got {obs_space} / {act_space}")
        if name == "SAC":
            extractor, layers = model.actor.features_extractor, [*model.actor.latent_pi, model.actor.mu]
        elif name == "TD3":
            extractor, layers = model.actor.features_extractor, list(model.actor.mu)
        else:
            extractor, layers = policy.pi_features_extractor, [*policy.mlp_extractor.policy_net, policy.action_net]
        if type(extractor).__name__ != "FlattenExtractor":
            raise ActorError(f"features extractor {type(extractor).__name__} is not exported (FlattenExtractor only)")
        squash = SQUASHED[name]
        if bool(policy.squash_output) != squash:
            raise ActorError(f"{name} policy with squash_output={policy.squash_output} is not exported")
        if squash and name == "TD3":
            if not layers or not isinstance(layers[-1], nn.Tanh):
                raise ActorError("TD3 actor does not end with Tanh")
            layers = layers[:-1]
        linears = [m for m in layers if isinstance(m, nn.Linear)]
        acts = [m for m in layers if not isinstance(m, nn.Linear)]
        kinds = {type(m) for m in acts}
        # the exported layout: Linear, act, Linear, act, ..., Linear (no activation after the last)
        if (
            not linears
            or any(isinstance(m, nn.Linear) != (i % 2 == 0) for i, m in enumerate(layers))
            or len(linears) != len(acts) + 1
            or len(kinds) > 1
            or not kinds <= {nn.Tanh, nn.ReLU}
        ):
            raise ActorError(f"{name} actor is not Linear, (Tanh | ReLU), ..., Linear: {layers}")
        if len(linears) < 2:
            raise ActorError(f"{name} actor has no hidden layer")
        architecture = {
            "obs_size": int(obs_space.shape[0]),
            "action_size": int(act_space.shape[0]),
            "hidden": [int(m.out_features) for m in linears[:-1]],
            "activation": "tanh" if kinds == {nn.Tanh} else "relu",
            "squash_output": squash,
            "action_low": [float(v) for v in act_space.low],
            "action_high": [float(v) for v in act_space.high],
        }
        params = {}
        for i, m in enumerate(linears):
            key = "out" if i == len(linears) - 1 else f"hidden.{i}"
            params[f"{key}.weight"] = m.weight.detach().cpu().float().clone()
            params[f"{key}.bias"] = m.bias.detach().cpu().float().clone()
        return cls(architecture, params)


def exported_algorithm(algorithm: type) -> str | None:
    """``"SAC"``, ``"TD3"`` or ``"PPO"`` for one of those SB3 classes (or a subclass); None otherwise."""
    for cls in algorithm.__mro__:
        if cls.__name__ in SQUASHED and cls.__module__.startswith("stable_baselines3"):
            return cls.__name__
    return None


def _algorithm_name(model: Any) -> str:
    """:func:`exported_algorithm` of a model's class; an ActorError if it has none."""
    name = exported_algorithm(type(model))
    if name is None:
        raise ActorError(f"{type(model).__name__} is not an SB3 SAC, TD3 or PPO model")
    return name


_TORCH_REASON = re.compile(r"(Unsupported [^\n]*?)(?: was not|\. |\.?$)", re.MULTILINE)


def _reason(exc: BaseException) -> str:
    """One short line of what torch objected to, without its advice (which is to load the file
    with ``weights_only=False``, i.e. to run it)."""
    found = _TORCH_REASON.search(str(exc))
    if found:
        return _short(found.group(1).strip())
    first = str(exc).strip().splitlines()[0].split(". ")[0] if str(exc).strip() else ""
    if not first or "weights_only" in first or "trust" in first:
        return type(exc).__name__
    return _short(f"{type(exc).__name__}: {first}")


def _short(text: str, limit: int = 160) -> str:
    return text if len(text) <= limit else text[:limit] + " …"
