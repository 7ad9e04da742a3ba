"""The RL policy file is safe to deploy (issue 12, class 1 and the RL part of class 6).

- A policy commands the robot from plain tensors and JSON: nothing is unpickled, SB3 is not
  imported, and a crafted SB3 zip (cloudpickle that creates a file), its hashes recomputed, named in
  any field of a policy file, never runs: the file loads from its tensors or is refused in one line.
- A weights file that is a pickle of such an object is refused by ``weights_only`` in one line of
  ours, without torch's advice to turn ``weights_only`` off.
- The exported actor's actions are SB3's ``predict(deterministic=True)`` bit for bit (shipped policy,
  fresh SAC / TD3 / PPO with tanh / ReLU).
- The payload schema refuses wrong types, missing fields, absurd sizes and NaN, one line each.
- An unreachable target is named by its own row.
"""

from __future__ import annotations

import base64
import hashlib
import io
import json
import pickle
import re
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("stable_baselines3")

from fourrrr.cli import main  # noqa: E402
from fourrrr.compensation import (  # noqa: E402
    GeometricCompensator,
    ModelFileError,
    load_compensator,
    read_model_file,
    recorded_robot,
    robot_record,
    write_model_file,
)
from fourrrr.io.shipped import shipped_model  # noqa: E402
from fourrrr.measure import TEST_POINTS  # noqa: E402
from fourrrr.model.description import shipped_robot  # noqa: E402
from fourrrr.model.geometry import Geometry  # noqa: E402
from fourrrr.model.kinematics import WorkspaceError  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
MODELS = shipped_model("rl_policy.json").parent  # the shipped models (the repository's models/ links there)
UNREACHABLE_MM = 400.0  # x of a target no chain of the paper robot reaches [mm]
TORCH_ADVICE = "weights_only"  # torch's refusal tells the reader to set weights_only=False, i.e. to run the file


class _CreatesFile:
    """Unpickling this creates ``path``: the stand-in for arbitrary code."""

    def __init__(self, path: Path):
        self.path = str(path)

    def __reduce__(self):
        return (open, (self.path, "w"))


def _shipped_copy(tmp_path: Path) -> Path:
    """models/rl_policy.json, its sidecars and its base, copied into tmp_path; the copy's JSON."""
    for f in [*MODELS.glob("rl_policy*"), *MODELS.glob("residual_mlp*")]:
        shutil.copy(f, tmp_path / f.name)
    return tmp_path / "rl_policy.json"


def _shipped_zip(policy: Path) -> bytes:
    _, payload = read_model_file(policy)
    return (policy.parent / payload.get("training_zip_file", payload.get("zip_file"))).read_bytes()


def _crafted_zip(zdata: bytes, target: Path, hostile: str) -> bytes:
    """The SB3 zip ``zdata`` with a payload that creates ``target`` when SB3 loads it: a cloudpickled
    entry of its ``data`` JSON, or its ``policy.pth`` replaced by a pickle."""
    src = zipfile.ZipFile(io.BytesIO(zdata))
    out = io.BytesIO()
    with zipfile.ZipFile(out, "w") as z:
        for item in src.infolist():
            body = src.read(item.filename)
            if hostile == "cloudpickle-in-data" and item.filename == "data":
                data = json.loads(body)
                data["observation_space"][":serialized:"] = base64.b64encode(
                    pickle.dumps(_CreatesFile(target))
                ).decode()
                body = json.dumps(data).encode()
            elif hostile == "pickle-in-policy.pth" and item.filename == "policy.pth":
                buf = io.BytesIO()
                torch.save(_CreatesFile(target), buf)
                body = buf.getvalue()
            z.writestr(item, body)
    return out.getvalue()


def _rewrite(policy: Path, payload: dict, sidecars: dict | None = None) -> None:
    """``write_model_file`` of ``payload``, re-passing the sidecars it already names (same bytes, same
    names) unless ``sidecars`` replaces them: a valid envelope, whatever the payload holds."""
    sidecars = dict(sidecars or {})
    for field, suffix in (("weights_file", ".pt"), ("training_zip_file", ".zip")):
        if field not in sidecars and field in payload:
            sidecars[field] = (suffix, (policy.parent / payload[field]).read_bytes())
    # the robot the policy records, given explicitly: the envelope would otherwise read it from the base file
    robot = robot_record(recorded_robot(policy))
    write_model_file(policy, "rl-policy", payload, sidecars=sidecars, robot=robot)


def _targets_csv(tmp_path: Path, rows: np.ndarray) -> Path:
    p = tmp_path / "targets.csv"
    p.write_text(
        "x_mm,y_mm,phi_deg\n" + "".join(f"{float(x)!r},{float(y)!r},{float(np.degrees(phi))!r}\n" for x, y, phi in rows)
    )
    return p


def _compensate(tmp_path: Path, policy: Path, capsys, rows: np.ndarray = TEST_POINTS) -> tuple[int, str]:
    """``fourrrr compensate`` (its main, in this process): exit code and stderr."""
    capsys.readouterr()
    rc = main(
        [
            "compensate",
            "--model",
            str(policy),
            "--targets",
            str(_targets_csv(tmp_path, rows)),
            "-o",
            str(tmp_path / "commands.csv"),
        ]
    )
    return rc, capsys.readouterr().err


def _one_line_refusal(text: str) -> None:
    assert text.strip() and text.strip().count("\n") == 0, text
    assert TORCH_ADVICE not in text and "trusted source" not in text, text


# --- (a) nothing a policy file names is unpickled ------------------------------------------------


@pytest.mark.parametrize("hostile", ["cloudpickle-in-data", "pickle-in-policy.pth"])
@pytest.mark.parametrize("place", ["zip_file", "training_zip_file", "weights_file", "base_file"])
def test_a_crafted_zip_named_anywhere_never_runs(tmp_path, capsys, place, hostile):
    policy = _shipped_copy(tmp_path)
    target = tmp_path / "pwned"
    zdata = _crafted_zip(_shipped_zip(policy), target, hostile)
    _, payload = read_model_file(policy)
    if place == "base_file":
        name = f"crafted-{hashlib.sha256(zdata).hexdigest()[:16]}.zip"
        (tmp_path / name).write_bytes(zdata)
        _rewrite(policy, {**payload, "base_file": name})
    else:  # named, and its SHA-256 recomputed, by write_model_file: the hashes are no protection
        _rewrite(policy, payload, {place: (".pt" if place == "weights_file" else ".zip", zdata)})

    try:
        comp = load_compensator(policy)
    except ModelFileError as exc:
        _one_line_refusal(str(exc))
        comp = None
    assert not target.exists(), f"loading the policy ran the crafted {place}"
    rc, err = _compensate(tmp_path, policy, capsys)
    assert not target.exists(), f"fourrrr compensate ran the crafted {place}"
    if rc != 0:
        assert rc == 2
        _one_line_refusal(err)
    if place == "training_zip_file":
        # the deployable files are intact: the policy commands from them, the zip is never opened
        assert comp is not None and rc == 0


def test_a_the_crafted_zip_is_real_and_only_the_explicit_trusted_loader_opens_it(tmp_path):
    """Control: the crafted training zip does run when SB3 unpickles it, which only
    ``load_sb3_for_training(trust=True)`` does, and only after a warning."""
    from fourrrr import rl

    policy = _shipped_copy(tmp_path)
    target = tmp_path / "pwned"
    zdata = _crafted_zip(_shipped_zip(policy), target, "cloudpickle-in-data")
    _rewrite(policy, read_model_file(policy)[1], {"training_zip_file": (".zip", zdata)})
    with pytest.raises(ValueError, match="trust=True"):
        rl.load_sb3_for_training(policy)
    assert not target.exists()
    load_compensator(policy).command(TEST_POINTS)
    assert not target.exists()
    with pytest.warns(rl.UnpicklingWarning, match="unpickling"):
        with pytest.raises(Exception):  # noqa: B017 - the unpickled object is no observation space
            rl.load_sb3_for_training(policy, trust=True)
    assert target.exists()


def test_a_pickled_weights_file_is_refused_in_one_line_of_ours(tmp_path, capsys):
    policy = _shipped_copy(tmp_path)
    target = tmp_path / "pwned"
    buf, control = io.BytesIO(), io.BytesIO()
    torch.save({"hidden.0.weight": _CreatesFile(target)}, buf)
    torch.save({"hidden.0.weight": _CreatesFile(tmp_path / "control")}, control)
    torch.load(io.BytesIO(control.getvalue()), weights_only=False)
    assert (tmp_path / "control").exists()  # unpickled, such a file runs
    _rewrite(policy, read_model_file(policy)[1], {"weights_file": (".pt", buf.getvalue())})
    with pytest.raises(ModelFileError, match="not a plain tensor file") as exc:
        load_compensator(policy)
    _one_line_refusal(str(exc.value))
    assert "Unsupported global" in str(exc.value) and ".open" in str(exc.value)  # what torch objected to
    rc, err = _compensate(tmp_path, policy, capsys)
    assert rc == 2 and "not a plain tensor file" in err
    _one_line_refusal(err)
    assert not target.exists()


def test_a_commanding_a_policy_imports_no_sb3(tmp_path):
    policy = _shipped_copy(tmp_path)
    csv = _targets_csv(tmp_path, TEST_POINTS)
    code = (
        "import sys; from fourrrr.cli import main; "
        f"rc = main(['compensate', '--model', {str(policy)!r}, '--targets', {str(csv)!r}, '-o', "
        f"{str(tmp_path / 'c.csv')!r}]); "
        "assert rc == 0, rc; assert 'stable_baselines3' not in sys.modules, 'SB3 imported'"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    assert len((tmp_path / "c.csv").read_text().strip().splitlines()) == 1 + len(TEST_POINTS)


# --- (b) the exported actor is SB3's predict -------------------------------------------------------


def _grid(side: int = 25, half_width_mm: float = 60.0) -> np.ndarray:
    g = np.linspace(-half_width_mm, half_width_mm, side)
    x, y = np.meshgrid(g, g, indexing="ij")
    return np.column_stack([x.ravel(), y.ravel(), np.zeros(x.size)])


def test_b_shipped_policy_commands_equal_its_sb3_zip(tmp_path):
    from fourrrr import rl
    from fourrrr.rl.actor import PolicyNet

    policy = _shipped_copy(tmp_path)
    comp = load_compensator(policy)
    assert isinstance(comp.model, PolicyNet)
    with pytest.warns(rl.UnpicklingWarning):
        model = rl.load_sb3_for_training(policy, trust=True)  # the committed, trusted zip
    obs = np.random.default_rng(0).uniform(-1, 1, (4000, 10)).astype(np.float32)
    np.testing.assert_array_equal(comp.model.predict(obs)[0], model.predict(obs, deterministic=True)[0])
    sb3 = rl.RLCompensator(model, comp.base, comp.action_scale_rad, comp.meta)
    for t in (TEST_POINTS, _grid()):
        np.testing.assert_array_equal(comp.command(t), sb3.command(t))
        np.testing.assert_array_equal(comp.command_from(t, np.zeros_like(t)), sb3.command_from(t, np.zeros_like(t)))
    assert np.any(comp.command(TEST_POINTS) != comp.base.command(TEST_POINTS))  # the policy does correct


class _BoxEnv:
    """The smallest env SB3 builds a model on: FourRRR-v0's observation and action sizes."""

    def __init__(self, low: float = -1.0, high: float = 1.0):
        import gymnasium as gym

        class Env(gym.Env):
            observation_space = gym.spaces.Box(-1.0, 1.0, (10,), np.float32)
            action_space = gym.spaces.Box(low, high, (4,), np.float32)

            def reset(self, seed=None, options=None):
                return np.zeros(10, np.float32), {}

            def step(self, action):
                return np.zeros(10, np.float32), 0.0, False, False, {}

        self.env = Env()


@pytest.mark.parametrize("algorithm", ["SAC", "TD3", "PPO"])
@pytest.mark.parametrize("activation", ["tanh", "relu"])
def test_b_fresh_models_predict_as_sb3(algorithm, activation):
    from fourrrr import rl
    from fourrrr.rl.actor import PolicyNet

    obs = np.random.default_rng(1).uniform(-1, 1, (2000, 10)).astype(np.float32)
    for low, high in ((-1.0, 1.0), (-2.0, 0.5)):  # SAC / TD3 unscale, PPO clips: also off [-1, 1]
        act = {"tanh": torch.nn.Tanh, "relu": torch.nn.ReLU}[activation]
        model = rl.algorithm_class(algorithm)(
            "MlpPolicy",
            _BoxEnv(low, high).env,
            seed=3,
            device="cpu",
            policy_kwargs={"net_arch": [32, 16, 8], "activation_fn": act},
        )
        with torch.no_grad():  # outputs well past the bounds, so that squashing and clipping matter
            for p in model.policy.parameters():
                p.mul_(4.0)
            if algorithm == "PPO":  # its action_net starts at gain 0.01
                model.policy.action_net.weight.mul_(300.0)
        want, _ = model.predict(obs, deterministic=True)
        net = PolicyNet.from_weights(PolicyNet.from_sb3(model).architecture, PolicyNet.from_sb3(model).weights_bytes())
        got, _ = net.predict(obs)
        assert got.dtype == want.dtype == np.float32
        np.testing.assert_array_equal(got, want)
        np.testing.assert_array_equal(net.predict(obs[5])[0], model.predict(obs[5], deterministic=True)[0])
        near = 1e-3 * (high - low)  # the bounds were (all but) reached: the squashing or clipping mattered
        assert np.any(want <= low + near) and np.any(want >= high - near)


def _geometric_base(tmp_path: Path) -> Path:
    base = tmp_path / "base.json"
    GeometricCompensator(Geometry.nominal()).save(base)
    return base


def _small_policy(tmp_path: Path, algorithm: str = "SAC", seed: int = 0) -> tuple[Path, object]:
    """An untrained SB3 model on the nominal geometry, saved as a policy file: (JSON, model)."""
    from fourrrr import rl

    model = rl.algorithm_class(algorithm)(
        "MlpPolicy", _BoxEnv().env, seed=seed, device="cpu", policy_kwargs={"net_arch": [16, 16]}
    )
    path = tmp_path / "policy.json"
    rl.save_policy(
        model,
        path,
        base_file=_geometric_base(tmp_path),
        algorithm=algorithm,
        action_scale_rad=3e-4,
        extra={"env_options": {"workspace_half_width_mm": 60.0}},
    )
    return path, model


@pytest.mark.parametrize("algorithm", ["SAC", "TD3", "PPO"])
def test_b_saved_policy_commands_as_the_sb3_model(tmp_path, algorithm):
    from fourrrr import rl

    path, model = _small_policy(tmp_path, algorithm)
    comp = load_compensator(path)
    sb3 = rl.RLCompensator(model, comp.base, 3e-4, comp.meta)
    t = _grid(9)
    np.testing.assert_array_equal(comp.command(t), sb3.command(t))
    names = sorted(p.name for p in tmp_path.iterdir())
    assert sorted(n.rsplit(".", 1)[1] for n in names if n.startswith("policy")) == ["json", "pt", "zip"], names


def test_b_a_replaced_policy_is_whole(tmp_path):
    """Saving over a policy leaves the new one's files only, and the JSON names them."""
    first, _ = _small_policy(tmp_path, seed=0)
    before = load_compensator(first).command(TEST_POINTS)
    second, _ = _small_policy(tmp_path, seed=1)
    assert second == first
    after = load_compensator(second).command(TEST_POINTS)
    assert np.any(after != before)
    _, payload = read_model_file(second)
    assert sorted(p.name for p in tmp_path.glob("policy*")) == sorted(
        ["policy.json", payload["weights_file"], payload["training_zip_file"]]
    )


# --- (c) the schema ----------------------------------------------------------------------------


def _set(doc: dict, dotted: str, value) -> None:
    *path, last = dotted.split(".")
    for key in path:
        doc = doc[key]
    if value is _DELETE:
        del doc[last]
    else:
        doc[last] = value


_DELETE = object()
SCHEMA_CASES = [
    ("action_scale_rad", "0.0003", "action_scale_rad"),
    ("action_scale_rad", 0.0, "action_scale_rad"),
    ("action_scale_rad", 1.0, "action_scale_rad"),
    ("architecture", _DELETE, "architecture"),
    ("weights_sha256", _DELETE, "weights_sha256"),
    ("architecture.hidden", [10**9], "architecture.hidden[0]"),
    ("architecture.hidden", [16] * 100, "architecture.hidden"),
    ("architecture.activation", "sigmoid", "architecture.activation"),
    ("architecture.obs_size", "10", "architecture.obs_size"),
    ("architecture.obs_size", 11, "robot 'paper-4rrr' (4 chains) has 10 and 4"),
    ("architecture.squash_output", False, "squash_output"),
    ("weights_file", "../policy-0123456789abcdef.pt", "weights_file"),
    ("zip_file", "policy.zip", "zip_file"),
    ("env_options.workspace_half_width_mm", -1.0, "env_options.workspace_half_width_mm"),
    ("training", {"total_timesteps": "many"}, "training.total_timesteps"),
    ("obs_normalisation_version", 2, "obs_normalisation_version"),
    ("base_file", 7, "base_file"),
]


@pytest.mark.parametrize("field,value,named", SCHEMA_CASES, ids=[c[0] + "=" + repr(c[1])[:20] for c in SCHEMA_CASES])
def test_c_schema_refuses_in_one_line(tmp_path, field, value, named):
    path, _ = _small_policy(tmp_path)
    _, payload = read_model_file(path)
    _set(payload, field, value)
    # refused before any sidecar is read (the robot given: the envelope cannot read a broken base_file's)
    write_model_file(path, "rl-policy", payload, robot=robot_record(recorded_robot(path)))
    with pytest.raises(ModelFileError) as exc:
        load_compensator(path)
    msg = str(exc.value)
    assert named in msg and str(path) in msg and "\n" not in msg, msg


def test_c_cli_exit_2_for_a_huge_layer_and_nan(tmp_path, capsys):
    path, _ = _small_policy(tmp_path)
    _, payload = read_model_file(path)
    payload["architecture"]["hidden"] = [10**9, 16]
    _rewrite(path, payload)
    rc, err = _compensate(tmp_path, path, capsys)
    assert rc == 2 and "architecture.hidden[0]" in err and err.count("\n") == 1, err
    # NaN in the JSON: no valid envelope can hold it
    doc = json.loads(path.read_text())
    doc["payload"]["action_scale_rad"] = float("nan")
    path.write_text(json.dumps(doc))
    rc, err = _compensate(tmp_path, path, capsys)
    assert rc == 2 and "NaN" in err and err.count("\n") == 1, err


@pytest.mark.parametrize("defect", ["nan", "shape", "float64", "missing", "not-a-dict"])
def test_c_bad_weights_are_refused_in_one_line(tmp_path, defect):
    path, _ = _small_policy(tmp_path)
    _, payload = read_model_file(path)
    state = torch.load(tmp_path / payload["weights_file"], weights_only=True)
    if defect == "nan":
        state["hidden.1.bias"][3] = float("nan")
    elif defect == "shape":
        state["hidden.0.weight"] = torch.zeros(16, 9)
    elif defect == "float64":
        state["out.weight"] = state["out.weight"].double()
    elif defect == "missing":
        del state["out.bias"]
    else:
        state = [state["out.bias"]]
    buf = io.BytesIO()
    torch.save(state, buf)
    _rewrite(path, payload, {"weights_file": (".pt", buf.getvalue())})
    with pytest.raises(ModelFileError, match="policy weights file") as exc:
        load_compensator(path)
    assert "\n" not in str(exc.value)


def test_c_changed_weights_or_base_are_refused(tmp_path):
    path, _ = _small_policy(tmp_path)
    _, payload = read_model_file(path)
    w = tmp_path / payload["weights_file"]
    w.write_bytes(w.read_bytes() + b"x")
    with pytest.raises(ModelFileError, match="SHA-256"):
        load_compensator(path)
    path, _ = _small_policy(tmp_path)
    GeometricCompensator(Geometry.nominal(), mode=-1).save(tmp_path / "base.json")
    with pytest.raises(ModelFileError, match="base compensator .* has changed"):
        load_compensator(path)
    # a policy as its own base (or another policy as its base) is refused, not recursed into
    path, _ = _small_policy(tmp_path)
    _, payload = read_model_file(path)
    shutil.copy(path, tmp_path / "other.json")
    _rewrite(path, {**payload, "base_file": "other.json", "base_payload_sha256": hashlib.sha256(b"x").hexdigest()})
    with pytest.raises(ModelFileError, match="itself an rl-policy"):
        load_compensator(path)


# --- (d) rows ------------------------------------------------------------------------------------


class _SubsetBase:
    """A base that, like the residual MLP's fallback, commands some rows as a subset and so numbers
    an unreachable target by its place in that subset."""

    kind = "subset"

    def __init__(self):
        self.geometric = GeometricCompensator(Geometry.nominal())

    def command(self, targets):
        t = np.asarray(targets, dtype=np.float64).reshape(-1, 3)
        far = np.max(np.abs(t[:, :2]), axis=1) > 100.0
        out = np.zeros((len(t), 4))
        out[~far] = self.geometric.command(t[~far]) if (~far).any() else out[~far]
        if far.any():
            out[far] = self.geometric.command(t[far])  # raises with the index within t[far]
        return out


def _row4_targets() -> np.ndarray:
    t = TEST_POINTS[:4].copy()
    t[3] = [UNREACHABLE_MM, 0.0, 0.0]
    return t


def test_d_unreachable_target_is_named_by_its_row_whatever_the_base_says():
    from fourrrr.rl import RLCompensator

    class Zero:
        def predict(self, obs, deterministic=True):
            return np.zeros((len(obs), 4), np.float32), None

    comp = RLCompensator(Zero(), _SubsetBase(), 3e-4, {})
    t = _row4_targets()
    for call in (lambda: comp.command(t), lambda: comp.command_from(t, np.zeros_like(t))):
        with pytest.raises(WorkspaceError) as exc:
            call()
        assert exc.value.index == 3 and exc.value.chain in (1, 2, 3, 4)
        assert "row 3" in str(exc.value)
    with pytest.raises(WorkspaceError) as exc:  # a single unreachable target is its row 0
        comp.command(t[3])
    assert exc.value.index == 0


def test_d_shipped_policy_names_row_4(tmp_path, capsys):
    policy = _shipped_copy(tmp_path)
    comp = load_compensator(policy)
    with pytest.raises(WorkspaceError) as exc:
        comp.command(_row4_targets())
    assert exc.value.index == 3
    rc, err = _compensate(tmp_path, policy, capsys, _row4_targets())
    assert rc == 2 and re.search(r"\brow 4\b", err) and not re.search(r"\brow 1\b", err), err
    assert err.count("\n") == 1, err
    assert not (tmp_path / "commands.csv").exists()


def test_c_base_resaved_under_another_name_is_still_the_base(tmp_path):
    """A policy pins its base by content: a base copied and re-saved under another name (its weights
    file renamed after the new stem, ``write_model_file``'s rule) is the same base; another model is not."""
    policy = _shipped_copy(tmp_path)
    kind, base_payload = read_model_file(tmp_path / "residual_mlp.json")
    weights = (tmp_path / base_payload["weights_file"]).read_bytes()
    moved = tmp_path / "moved_base.json"
    write_model_file(moved, kind, base_payload, sidecars={"weights_file": (".pt", weights)})
    assert read_model_file(moved)[1]["weights_file"].startswith("moved_base-")
    _, payload = read_model_file(policy)
    _rewrite(policy, {**payload, "base_file": moved.name})
    before = load_compensator(MODELS / "rl_policy.json").command(TEST_POINTS)
    np.testing.assert_array_equal(load_compensator(policy).command(TEST_POINTS), before)
    write_model_file(moved, kind, {**base_payload, "mode": -1}, sidecars={"weights_file": (".pt", weights)})
    with pytest.raises(ModelFileError, match="has changed"):
        load_compensator(policy)


def test_c_save_writes_nothing_load_would_refuse(tmp_path):
    from fourrrr import rl

    model = rl.algorithm_class("SAC")(
        "MlpPolicy", _BoxEnv().env, seed=0, device="cpu", policy_kwargs={"net_arch": [16, 16]}
    )
    with pytest.raises(ModelFileError, match="env_options.workspace_half_width_mm"):
        rl.save_policy(
            model,
            tmp_path / "p.json",
            base_file=_geometric_base(tmp_path),
            algorithm="SAC",
            action_scale_rad=3e-4,
            extra={"env_options": {"workspace_half_width_mm": -1.0}},
        )
    assert sorted(p.name for p in tmp_path.iterdir()) == ["base.json"]


# --- (d) a policy is one robot's ---------------------------------------------------------------------


def test_d_a_paper_policy_is_refused_for_the_3rrr_in_one_line(tmp_path):
    from fourrrr import rl

    policy = _shipped_copy(tmp_path)  # a file from before robot files: the paper's robot
    assert rl.load_policy(policy).robot.name == "paper-4rrr"
    for loader in (rl.load_policy, load_compensator):
        with pytest.raises(ModelFileError) as exc:
            loader(policy, robot=shipped_robot("3rrr-120"))
        _one_line_refusal(str(exc.value))
        assert "paper-4rrr" in str(exc.value) and "3rrr-120" in str(exc.value) and str(policy) in str(exc.value)
    np.testing.assert_array_equal(  # the paper's robot named: the same policy, the same commands
        rl.load_policy(policy, robot=shipped_robot("paper-4rrr")).command(TEST_POINTS),
        rl.load_policy(policy).command(TEST_POINTS),
    )


def _box_env(n: int):
    """The smallest env SB3 builds a model on, of a robot of ``n`` chains: 6 + n observations, n actions."""
    import gymnasium as gym

    class Env(gym.Env):
        observation_space = gym.spaces.Box(-1.0, 1.0, (6 + n,), np.float32)
        action_space = gym.spaces.Box(-1.0, 1.0, (n,), np.float32)

        def reset(self, seed=None, options=None):
            return np.zeros(6 + n, np.float32), {}

        def step(self, action):
            return np.zeros(6 + n, np.float32), 0.0, False, False, {}

    return Env()


def test_d_a_3rrr_policy_records_its_robot_and_commands_three_servos(tmp_path):
    from fourrrr import rl
    from fourrrr.compensation import read_model_envelope
    from fourrrr.measure import test_points
    from fourrrr.model.description import load_robot

    robot = load_robot("3rrr-120")
    base = tmp_path / "base3.json"
    GeometricCompensator(Geometry.nominal(robot)).save(base)
    model = rl.algorithm_class("SAC")("MlpPolicy", _box_env(3), seed=0, device="cpu", policy_kwargs={"net_arch": [8]})
    path = rl.save_policy(model, tmp_path / "p3.json", base_file=base, algorithm="SAC", action_scale_rad=3e-4)
    assert read_model_envelope(path).robot.sha256 == robot.sha256  # the envelope records the 3RRR
    comp = rl.load_policy(path, robot=shipped_robot("3rrr-120"))
    t = test_points(robot)
    cmd = comp.command(t)
    assert cmd.shape == (len(t), 3) and comp.geometry.robot == robot
    sb3 = rl.RLCompensator(model, comp.base, 3e-4, comp.meta)  # the robot from the base
    np.testing.assert_array_equal(sb3.command(t), cmd)
    assert np.all(np.abs(cmd - comp.base.command(t)) <= 3e-4 + 1e-15)
    with pytest.raises(ModelFileError) as exc:
        rl.load_policy(path, robot=shipped_robot("paper-4rrr"))
    _one_line_refusal(str(exc.value))
    # an actor of another action size is refused before anything is written
    four = rl.algorithm_class("SAC")("MlpPolicy", _box_env(4), seed=0, device="cpu", policy_kwargs={"net_arch": [8]})
    with pytest.raises(ModelFileError) as exc:
        rl.save_policy(four, tmp_path / "p4.json", base_file=base, algorithm="SAC", action_scale_rad=3e-4)
    _one_line_refusal(str(exc.value))
    assert "gives 4 actions" in str(exc.value) and "'3rrr-120' (3 chains)" in str(exc.value)
    assert not (tmp_path / "p4.json").exists()
