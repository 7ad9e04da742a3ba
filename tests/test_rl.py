"""training/train_rl.py end to end, tiny (a few hundred steps), in a subprocess writing into tmp_path;
then the saved policy as a compensator, its hash checks, and that ``import fourrrr`` stays SB3-free.
(The policy file's safety, exactness and schema: ``test_rl_policy_file.py``.)"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from fourrrr.io.shipped import shipped_model  # noqa: E402
from fourrrr.model.description import shipped_robot  # noqa: E402

# its module fixtures are built once: the whole file runs on one pytest-xdist worker
pytestmark = pytest.mark.xdist_group("test_rl")

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "training" / "train_rl.py"
BASE = shipped_model("residual_mlp.json")  # the shipped model (the repository's models/ links there)


def _copy_model(src: Path, dst: Path) -> None:
    """A model file and the sidecars its payload names, copied to ``dst`` (a JSON path)."""
    from fourrrr.compensation import read_model_file

    shutil.copy(src, dst)
    for key, name in read_model_file(src)[1].items():
        if key.endswith("_file") and key != "base_file":
            shutil.copy(src.parent / name, dst.parent / name)


def _sidecars(path: Path, payload: dict) -> dict:
    """The sidecars ``payload`` names, as ``write_model_file`` takes them (same bytes, same names)."""
    return {
        key: (Path(name).suffix, (path.parent / name).read_bytes())
        for key, name in payload.items()
        if key.endswith("_file") and key != "base_file"
    }


@pytest.fixture(scope="module")
def trained(tmp_path_factory) -> tuple[Path, subprocess.CompletedProcess]:
    if not BASE.exists():
        pytest.skip("models/residual_mlp.json not present")
    tmp = tmp_path_factory.mktemp("rl")
    base = tmp / "base.json"
    _copy_model(BASE, base)
    out = tmp / "policy.json"
    r = subprocess.run(
        [
            sys.executable,
            str(SCRIPT),
            "--total-timesteps",
            "250",
            "--learning-starts",
            "100",
            "--batch-size",
            "32",
            "--seeds",
            "0",
            "--approaches",
            "2",
            "--backend",
            "analytic",
            "--base",
            str(base),
            "--out",
            str(out),
            "--no-progress",
        ],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=120,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    return out, r


def test_smoke_run_saves_and_reports(trained):
    out, r = trained
    assert out.exists()
    assert "base compensator" in r.stdout and "SAC policy + base" in r.stdout
    assert "measurement budget" in r.stdout and "repeatability floor" in r.stdout
    doc = json.loads(out.read_text())
    assert doc["kind"] == "rl-policy"
    p = doc["payload"]
    assert p["algorithm"] == "SAC" and p["base_file"] == "base.json"
    # the deployable actor and the training zip, each content-addressed beside the JSON
    assert p["weights_file"].startswith("policy-") and p["weights_file"].endswith(".pt")
    assert p["training_zip_file"].startswith("policy-") and p["training_zip_file"].endswith(".zip")
    assert (out.parent / p["weights_file"]).is_file() and (out.parent / p["training_zip_file"]).is_file()
    assert p["architecture"]["hidden"] == [64, 64] and p["architecture"]["squash_output"] is True
    assert p["budget"]["env_steps"] == 250
    assert p["budget"]["measurements"] >= 250 + 250 // 50  # plus one home move per episode
    assert p["seed"] == 0 and "stable_baselines3" in p["versions"]


def test_policy_is_a_compensator(trained, tmp_path):
    from fourrrr.compensation import load_compensator

    out, _ = trained
    comp = load_compensator(out)
    assert comp.kind == "rl-policy"
    targets = np.array([[30.0, 0.0, 0.0], [0.0, 30.0, 0.0], [-30.0, -30.0, 0.0]])
    cmd = comp.command(targets)
    assert cmd.shape == (3, 4) and np.all(np.isfinite(cmd))
    corr = cmd - comp.base.command(targets)
    assert np.all(np.abs(corr) <= comp.action_scale_rad + 1e-15)
    np.testing.assert_array_equal(comp.command(targets), cmd)  # deterministic
    assert comp.command(targets[0]).shape == (4,)
    # the sequence matters: row 1 approached from row 0, not from home
    np.testing.assert_allclose(comp.command(targets[1]), comp.command(targets[1:2], previous=np.zeros(3))[0])

    # approached from given poses: row by row the same as a one-row sequence from there
    prev = np.array([[0.0, 0.0, 0.0], [10.0, -5.0, 0.0], [-40.0, 20.0, 0.0]])
    each = comp.command_from(targets, prev)
    for i in range(3):
        np.testing.assert_allclose(
            each[i], comp.command(targets[i : i + 1], previous=prev[i])[0], rtol=0, atol=1e-10
        )  # float32 policy: batch vs row rounding
    np.testing.assert_allclose(
        comp.command_from(targets[1:], targets[:-1]), cmd[1:], rtol=0, atol=1e-10
    )  # float32 policy: batch vs row rounding

    # `fourrrr compensate` takes it like any other compensator
    tcsv, ccsv = tmp_path / "t.csv", tmp_path / "c.csv"
    tcsv.write_text("x_mm,y_mm,phi_deg\n30,0,0\n0,30,0\n-30,-30,0\n")
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "fourrrr.cli",
            "compensate",
            "--model",
            str(out),
            "--targets",
            str(tcsv),
            "-o",
            str(ccsv),
        ],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=60,
    )
    assert r.returncode == 0, r.stderr
    assert "rl-policy" in r.stdout and len(ccsv.read_text().strip().splitlines()) == 4


def test_refuses_changed_weights_or_base(trained, tmp_path):
    from fourrrr.compensation import ModelFileError, load_compensator, read_model_file, write_model_file

    out, _ = trained
    _copy_model(out, tmp_path / out.name)
    _copy_model(out.parent / "base.json", tmp_path / "base.json")
    policy = tmp_path / out.name
    load_compensator(policy)  # the copy loads

    base = tmp_path / "base.json"
    original = base.read_bytes()
    kind, payload = read_model_file(base)
    # the same model retrained under other library versions: still the policy's base
    write_model_file(
        base,
        kind,
        {**payload, "versions": {**payload["versions"], "torch": "9.9.9"}},
        sidecars=_sidecars(base, payload),
    )
    load_compensator(policy)
    # another model (here: its other working mode): refused
    write_model_file(base, kind, {**payload, "mode": -1}, sidecars=_sidecars(base, payload))
    with pytest.raises(ModelFileError, match="base compensator"):
        load_compensator(policy)
    base.write_bytes(original)
    load_compensator(policy)
    _, ppayload = read_model_file(policy)
    # the training zip is not read to command: a changed or missing one does not matter there
    z = tmp_path / ppayload["training_zip_file"]
    z.unlink()
    load_compensator(policy)
    w = tmp_path / ppayload["weights_file"]
    w.write_bytes(w.read_bytes() + b"x")
    with pytest.raises(ModelFileError, match="SHA-256"):
        load_compensator(policy)
    w.unlink()
    with pytest.raises(ModelFileError, match="no such"):
        load_compensator(policy)
    base.unlink()
    with pytest.raises(ModelFileError, match="missing"):
        load_compensator(policy)


def test_import_fourrrr_does_not_import_sb3():
    code = (
        "import sys, fourrrr, fourrrr.compensation, fourrrr.rl; "
        "assert 'stable_baselines3' not in sys.modules, 'SB3 imported'"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=60)
    assert r.returncode == 0, r.stderr


def test_approach_sequence_is_seeded_and_complete():
    from fourrrr.measure import TEST_POINTS
    from fourrrr.rl import approach_sequence

    seq, order = approach_sequence(20, seed=3)
    seq2, _ = approach_sequence(20, seed=3)
    np.testing.assert_array_equal(seq, seq2)
    assert seq.shape == (2 * 8 * 20, 3) and np.bincount(order).tolist() == [20] * 8
    np.testing.assert_array_equal(seq[1::2], TEST_POINTS[order])
    assert np.all(np.abs(seq[0::2, :2]) <= 60.0)


def test_the_default_base_is_the_shipped_model_from_any_folder(tmp_path, monkeypatch):
    """train_rl.py's default base "models/residual_mlp.json" names the shipped model from a folder with no
    models/: the training read it, and the save (after the training) read "models/..." relative to the
    working directory and failed, the trained policy lost. The saved policy loads, on that base."""
    from fourrrr import rl
    from fourrrr.compensation import load_compensator
    from fourrrr.io.shipped import shipped_model

    monkeypatch.chdir(tmp_path)
    cfg = rl.RLTrainConfig(total_timesteps=120, learning_starts=60, batch_size=16, backend="analytic", progress=False)
    rl.run_study(out="p.json", seeds=(0,), approaches=1, evaluate=False, config=cfg, quiet=True, workers=1)
    payload = json.loads((tmp_path / "p.json").read_text())["payload"]
    assert (tmp_path / payload["base_file"]).resolve() == shipped_model("residual_mlp.json").resolve()
    assert load_compensator(tmp_path / "p.json").kind == rl.KIND


def test_parallel_seeds_equal_sequential(tmp_path):
    """Each seed is its own seeded run: training them in two processes changes no figure."""
    from fourrrr import rl

    if not BASE.exists():
        pytest.skip("models/residual_mlp.json not present")
    cfg = rl.RLTrainConfig(total_timesteps=120, learning_starts=60, batch_size=16, backend="analytic", progress=False)
    kw = dict(base_file=BASE, seeds=(0, 1), approaches=1, config=cfg, quiet=True)
    one = rl.run_study(out=tmp_path / "a.json", workers=1, **kw)
    two = rl.run_study(out=tmp_path / "b.json", workers=2, **kw)
    for a, b in zip(one.per_seed, two.per_seed, strict=False):
        assert a["policy_true"] == b["policy_true"] and a["base_true"] == b["base_true"]
    # same seed, same actor weights file (the zips differ only in SB3's wall-clock bookkeeping)
    pa, pb = (json.loads((tmp_path / f"{n}.json").read_text())["payload"] for n in ("a", "b"))
    assert pa["weights_sha256"] == pb["weights_sha256"]
    from fourrrr.compensation import load_compensator

    t = np.array([[10.0, 20.0, 0.0], [-30.0, 5.0, 0.0]])
    np.testing.assert_array_equal(
        load_compensator(tmp_path / "a.json").command(t), load_compensator(tmp_path / "b.json").command(t)
    )


def test_missing_base_is_one_line(tmp_path):
    r = subprocess.run(
        [
            sys.executable,
            str(SCRIPT),
            "--base",
            str(tmp_path / "none.json"),
            "--out",
            str(tmp_path / "p.json"),
            "--no-progress",
        ],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=60,
    )
    assert r.returncode == 2 and r.stderr.strip().count("\n") == 0 and "none.json" in r.stderr
    assert not (tmp_path / "p.json").exists()


def test_policy_correction_fades_out_beyond_its_training_domain():
    from fourrrr.compensation import GeometricCompensator
    from fourrrr.model.geometry import Geometry
    from fourrrr.rl import POLICY_DOMAIN_RAMP_MM, RLCompensator

    class FullAction:  # an SB3-like model that always asks for the largest correction
        def predict(self, obs, deterministic=True):
            return np.ones((len(obs), 4), dtype=np.float32), None

    base = GeometricCompensator(Geometry.nominal())
    comp = RLCompensator(FullAction(), base, 1e-4, {"env_options": {"workspace_half_width_mm": 60.0}})
    t = np.array(
        [
            [0.0, 0.0, 0.0],
            [60.0, -59.0, 0.0],
            [-61.5, 0.0, 0.0],
            [0.0, 60.0 + POLICY_DOMAIN_RAMP_MM, 0.0],
            [70.0, 0.0, 0.0],
            [10.0, 10.0, np.radians(0.005)],
            [10.0, 10.0, np.radians(0.06)],
            [10.0, 10.0, np.radians(2.0)],
        ]
    )
    corr = (comp.command_from(t, np.zeros_like(t)) - base.command(t)) / 1e-4
    np.testing.assert_allclose(corr, np.outer([1.0, 1.0, 0.5, 0.0, 0.0, 1.0, 0.5, 0.0], np.ones(4)), atol=1e-9)
    # and a move that starts outside the square fades the same way
    start = np.array([[61.5, 0.0, 0.0], [0.0, 0.0, 0.0]])
    inside = np.array([[10.0, 10.0, 0.0], [10.0, 10.0, 0.0]])
    corr = (comp.command_from(inside, start) - base.command(inside)) / 1e-4
    np.testing.assert_allclose(corr, np.outer([0.5, 1.0], np.ones(4)), atol=1e-9)


# --- the algorithm registry --------------------------------------------------------------------


def test_a_registered_algorithm_trains(monkeypatch):
    """Adding an algorithm is one line: an alias of SAC trains, and, being of the SAC family, with the
    error-model critic."""
    from stable_baselines3 import SAC

    from fourrrr import rl
    from fourrrr.rl import parts

    monkeypatch.setitem(rl.ALGOS, "TINYSAC", SAC)
    cfg = rl.RLTrainConfig(
        algorithm="tinysac",
        total_timesteps=40,
        learning_starts=20,
        batch_size=16,
        episode_length=10,
        hindsight_copies=1,
        backend="analytic",
        progress=False,
    )
    model, _, info = rl.train(BASE, cfg)
    assert isinstance(model, parts.ErrorModelSAC) and info["steps"] == 40


def test_a_string_entry_of_a_missing_package_is_one_line(monkeypatch):
    from fourrrr import rl
    from fourrrr.errors import MissingDependencyError

    monkeypatch.setitem(rl.ALGOS, "NOPE", "no_such_rl_package:Nope")
    with pytest.raises(MissingDependencyError, match="pip install no-such-rl-package"):
        rl.algorithm_class("nope")
    with pytest.raises(MissingDependencyError):
        rl.run_study(config=rl.RLTrainConfig(algorithm="NOPE"), quiet=True)


def test_an_unknown_algorithm_is_an_input_error():
    from fourrrr import rl
    from fourrrr.errors import InputError

    with pytest.raises(InputError, match="algorithm must be one of SAC, TD3, PPO"):
        rl.run_study(config=rl.RLTrainConfig(algorithm="A2B"), quiet=True)


# --- the rl-zoo hyperparameter file ---------------------------------------------------------------


def test_rl_zoo_hyperparameters_are_the_training_defaults():
    yaml = pytest.importorskip("yaml")
    import gymnasium as gym
    import torch

    from fourrrr import rl

    hp = yaml.safe_load((ROOT / "hyperparams" / "sac.yml").read_text())["FourRRR-v0"]
    cfg = rl.RLTrainConfig()
    assert hp["policy"] == "MlpPolicy" and hp["n_timesteps"] == cfg.total_timesteps
    for key in ("learning_rate", "batch_size", "gamma", "learning_starts", "train_freq", "gradient_steps"):
        assert hp[key] == getattr(cfg, key), key
    assert hp["ent_coef"] == float(cfg.ent_coef)
    assert hp["buffer_size"] == cfg.total_timesteps  # what train gives plain SAC: no hindsight twins
    policy_kwargs = eval(hp["policy_kwargs"], {"dict": dict, "nn": torch.nn})  # as rl-zoo reads it
    assert policy_kwargs == {"net_arch": list(cfg.net_arch), "activation_fn": torch.nn.Tanh}
    assert cfg.activation == "tanh"
    env_kwargs = dict(hp["env_kwargs"])
    assert env_kwargs.pop("base_compensator") == rl.DEFAULT_BASE
    assert env_kwargs == cfg.env_options()
    env = gym.make("FourRRR-v0", **{**hp["env_kwargs"], "base_compensator": str(BASE)})
    assert env.reset(seed=0)[0].shape == (10,)
    env.close()


@pytest.mark.parametrize("algo", ["sac", "td3", "ppo"])
def test_rl_zoo_files_share_the_task_and_train(algo, tmp_path):
    """Every hyperparams/*.yml poses sac.yml's task, and a few hundred steps of it train as rl-zoo would
    build them (SB3's class with the file's hyperparameters; PPO's rollout shortened to 32 steps)."""
    yaml = pytest.importorskip("yaml")
    import gymnasium as gym
    import torch
    from stable_baselines3.common.env_util import make_vec_env

    from fourrrr.rl.algos import algorithm_class

    files = sorted(p.stem for p in (ROOT / "hyperparams").glob("*.yml"))
    assert files == ["ppo", "sac", "td3"]
    task = yaml.safe_load((ROOT / "hyperparams" / "sac.yml").read_text())["FourRRR-v0"]["env_kwargs"]
    hp = dict(yaml.safe_load((ROOT / "hyperparams" / f"{algo}.yml").read_text())["FourRRR-v0"])
    assert hp.pop("env_kwargs") == task and hp.pop("n_timesteps") == 20_000
    env_kwargs = {**task, "base_compensator": str(BASE), "episode_length": 20}
    venv = make_vec_env(lambda: gym.make("FourRRR-v0", **env_kwargs), n_envs=hp.pop("n_envs", 1), seed=0)
    if "policy_kwargs" in hp:
        hp["policy_kwargs"] = eval(hp["policy_kwargs"], {"dict": dict, "nn": torch.nn})
    if algo == "ppo":
        hp.update(n_steps=32, batch_size=64)
    hp.pop("learning_starts", None) if algo != "sac" else hp.update(learning_starts=100)
    model = algorithm_class(algo)(env=venv, seed=0, device="cpu", **hp)
    before = [p.detach().clone() for p in model.policy.parameters()]
    model.learn(300)
    assert model.num_timesteps >= 256
    assert any(not torch.equal(a, b) for a, b in zip(before, model.policy.parameters(), strict=True))
    action, _ = model.predict(venv.reset(), deterministic=True)
    assert np.all(np.abs(action) <= 1.0) and action.shape == (venv.num_envs, 4)


@pytest.mark.parametrize("algo", ["sac", "td3", "ppo"])
def test_rl_zoo_files_have_every_task_with_its_own_options(algo):
    """Each file poses every registered task with the FourRRR-v0 entry's hyperparameters, and sac.yml's
    env_kwargs for it; those make the task as registered (its preset, robot or drift not overridden),
    and a few random steps run."""
    yaml = pytest.importorskip("yaml")
    import gymnasium as gym

    from fourrrr_env import TASKS

    sac = yaml.safe_load((ROOT / "hyperparams" / "sac.yml").read_text())
    entries = yaml.safe_load((ROOT / "hyperparams" / f"{algo}.yml").read_text())
    assert set(entries) == {"FourRRR-v0", *TASKS}
    first = {k: v for k, v in entries["FourRRR-v0"].items() if k != "env_kwargs"}
    for task, (_, registered) in TASKS.items():
        assert {k: v for k, v in entries[task].items() if k != "env_kwargs"} == first, task
        kwargs = entries[task]["env_kwargs"]
        assert kwargs == sac[task]["env_kwargs"], task
        from fourrrr.io.shipped import model_or_shipped

        base = str(model_or_shipped(kwargs["base_compensator"]))  # a shipped model of the task's robot
        env = gym.make(task, **{**kwargs, "base_compensator": base, "backend": "analytic"})
        for key, value in registered.items():
            assert (env.unwrapped.robot.name if key == "robot" else getattr(env.unwrapped, key)) == value, (task, key)
        env.reset(seed=0)
        for _ in range(3):
            env.step(env.action_space.sample())
        env.close()


# --- layering ---------------------------------------------------------------------------------------


def test_the_library_never_imports_the_env_package():
    """fourrrr_env sits above the library: no module of fourrrr imports it (the env is registered and
    made by its entry-point string)."""
    import ast

    offenders = []
    for path in sorted((ROOT / "src" / "fourrrr").rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            names = (
                [a.name for a in node.names]
                if isinstance(node, ast.Import)
                else [node.module or ""]
                if isinstance(node, ast.ImportFrom)
                else []
            )
            offenders += [f"{path.relative_to(ROOT)}:{node.lineno}" for n in names if n.split(".")[0] == "fourrrr_env"]
    assert not offenders, offenders


def test_a_3rrr_policy_trains_end_to_end(tmp_path):
    """``train_rl.py --robot 3rrr-120`` trains in PlanarRRR-v0 on a 3RRR base and saves a policy of
    three actions that records the 3RRR; the paper's base is refused for it in one line."""
    from fourrrr.compensation import GeometricCompensator, load_compensator, read_model_envelope
    from fourrrr.model.description import load_robot
    from fourrrr.model.geometry import Geometry

    robot = load_robot("3rrr-120")
    base = tmp_path / "base3.json"
    GeometricCompensator(Geometry.nominal(robot)).save(base)
    out = tmp_path / "policy3.json"
    tiny = ["--total-timesteps", "250", "--learning-starts", "100", "--batch-size", "32", "--seeds", "0"]
    tiny += ["--approaches", "2", "--backend", "analytic", "--no-progress"]
    args = [sys.executable, str(SCRIPT), *tiny, "--robot", "3rrr-120", "--out", str(out)]
    r = subprocess.run([*args, "--base", str(base)], capture_output=True, text=True, cwd=ROOT, timeout=180)
    assert r.returncode == 0, r.stderr[-3000:]
    assert "of '3rrr-120'" in r.stdout and "SAC policy + base" in r.stdout
    doc = read_model_envelope(out)
    assert doc.robot.sha256 == robot.sha256
    assert doc.payload["architecture"]["obs_size"] == 9 and doc.payload["architecture"]["action_size"] == 3
    assert doc.payload["budget"]["env_steps"] == 250
    comp = load_compensator(out, robot=shipped_robot("3rrr-120"))
    assert comp.command(np.array([[10.0, -20.0, 0.0]])).shape == (1, 3)
    if BASE.exists():  # the paper's model as the base of a 3RRR policy: one line, before any training
        bad = subprocess.run([*args, "--base", str(BASE)], capture_output=True, text=True, cwd=ROOT, timeout=60)
        assert bad.returncode == 2 and bad.stderr.strip().count("\n") == 0, bad.stderr
        assert "paper-4rrr" in bad.stderr and "3rrr-120" in bad.stderr


def test_training_leaves_no_sb3_log_folder_in_the_temp_dir(tmp_path):
    """SB3's default logger made a folder SB3-<date> in the temp dir for every run (30 in one session)."""
    import os

    tmp = tmp_path / "tmp"
    tmp.mkdir()
    root = Path(__file__).resolve().parents[1]
    r = subprocess.run(
        [sys.executable, str(root / "training" / "train_rl.py"), "--total-timesteps", "300", "--seeds", "0"]
        + ["--out", "", "--no-evaluate", "--no-progress"],
        env=dict(os.environ, TMPDIR=str(tmp)),
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr[-2000:]
    assert not list(tmp.glob("SB3-*")), sorted(p.name for p in tmp.iterdir())
