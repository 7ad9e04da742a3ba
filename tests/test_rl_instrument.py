"""The RL policy on a base calibrated with a lab's instrument (``train_rl.py --instrument``, SPEC §12):
the env reads with the instrument, the hindsight twins are scored where the reward reads them, and the
saved policy takes targets in the instrument's frame, as its base does."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest

import fourrrr  # noqa: F401 - registers the envs
from fourrrr.cli import main
from fourrrr.compensation import load_compensator
from fourrrr.compensation.framed import FramedCompensator
from fourrrr.measure import test_points
from fourrrr.measure.instrument import shipped_instrument

# its module fixture is built once: the whole file runs on one pytest-xdist worker
pytestmark = pytest.mark.xdist_group("test_rl_instrument")

INSTRUMENT = "tracker-2smr"
SETUP_SEED = 2  # the lab's (simulated) setup: where the tracker stands, its reflectors' mounts


@pytest.fixture(scope="module")
def framed_base(tmp_path_factory):
    """The embedded paper robot read by a two-reflector tracker in setup SETUP_SEED (metres away, turned),
    calibrated through the CLI (geometric + IDW: the model's default)."""
    d = tmp_path_factory.mktemp("rl-instrument")
    common = ["--backend", "analytic", "--no-progress"]
    place = ["--instrument", INSTRUMENT, "--setup-seed", str(SETUP_SEED)]
    assert main(["measure", *common, *place, "-o", str(d / "lab.csv")]) == 0
    assert main(["calibrate", str(d / "lab.csv"), "--instrument", INSTRUMENT, "-o", str(d / "base.json")]) == 0
    return d


def _env(base):
    return gym.make(
        "FourRRR-v0",
        base_compensator=base,
        backend="analytic",
        instrument=INSTRUMENT,
        instrument_setup_seed=SETUP_SEED,
    )


def test_twins_of_a_move_are_scored_where_the_reward_reads_them(framed_base):
    """A twin at the real target itself (spread → 0) scores what the step scored: the relabeller observes
    base-frame poses and reads the reward in the instrument's frame, as the env does. Mixed frames would
    put the twin metres from the measured point (a reward of order -1e10)."""
    from fourrrr.rl import hindsight

    base = load_compensator(framed_base / "base.json")
    env = _env(base)
    env.reset(seed=3)
    u = env.unwrapped
    infos, rewards = [], []
    for _ in range(6):
        _, r, _, _, info = env.step(np.zeros(4, dtype=np.float32))
        infos.append(info)
        rewards.append(r)
    assert all(np.hypot(*i["target_pose"][:2]) > 1000.0 for i in infos)  # the reward's targets: metres away
    h = hindsight.Hindsight(
        base_command=u.base_commands,
        reward_for=u.reward_for,
        normalise=u.spaces.normalise,
        action_scale_rad=1e-3,
        copies=2,
        sigma_mm=1e-9,
        reward_frame=u.instrument_view.targets,
    )
    buf = hindsight.HindsightReplayBuffer(64, u.observation_space, u.action_space, device="cpu", hindsight=h)
    buf._pending = [(np.zeros(u.observation_space.shape, dtype=np.float32), np.array(False), i) for i in infos]
    buf.flush()
    twins = buf.rewards[: buf.pos, 0]
    assert len(twins) == 2 * len(infos)
    np.testing.assert_allclose(twins, np.repeat(rewards, 2), rtol=1e-6, atol=1e-9)


def test_a_policy_on_a_framed_base_trains_saves_and_commands_in_the_instruments_frame(framed_base, capsys):
    """train_rl.py --instrument: the held-out test is scored in the instrument's frame (a calibrated
    level of µm, the policy about its base); the policy file records the base's instrument, loads framed,
    and commands instrument-frame targets as the trained policy does."""
    from fourrrr.measure.setup import simulated_setup
    from fourrrr.rl.train_cli import cli

    out = framed_base / "policy.json"
    args = ["--base", str(framed_base / "base.json"), "--backend", "analytic", "--total-timesteps", "400"]
    args += ["--learning-starts", "100", "--batch-size", "32", "--seeds", "0", "--approaches", "2", "--workers", "1"]
    args += ["--no-progress", "--out", str(out)]
    assert cli([*args, "--instrument", INSTRUMENT, "--setup-seed", str(SETUP_SEED)]) == 0
    printed = capsys.readouterr().out
    meta = json.loads(out.read_text())
    ev = meta["payload"]["evaluation"]["per_seed"][0]
    base_um, policy_um = ev["base_true"]["pos_rms_um"], ev["policy_true"]["pos_rms_um"]
    # geometric + IDW leaves ~35 µm on this robot in the base frame too (the uncalibrated robot ~300 µm);
    # a target handed over in the wrong frame would be metres off, or out of reach
    assert base_um < 50.0 and policy_um < 1.5 * base_um, (base_um, policy_um)
    source = meta["payload"]["source"]
    assert source["instrument"]["name"] == INSTRUMENT and source["instrument"]["setup_seed"] == SETUP_SEED
    assert f"read by instrument '{INSTRUMENT}'" in source["note"] and "held-out" in printed.lower()
    policy = load_compensator(out)
    assert isinstance(policy, FramedCompensator) and policy.kind == "rl-policy"
    assert policy.registration == load_compensator(framed_base / "base.json").registration
    # the policy sees base-frame poses: instrument-frame targets reach it through the registration
    truth = simulated_setup(shipped_instrument(INSTRUMENT), SETUP_SEED)
    targets = truth.tool_points(test_points())
    np.testing.assert_array_equal(policy.command(targets), policy.inner.command(policy.to_base(targets)))
    assert np.abs(policy.command(targets) - policy.inner.base.command(policy.to_base(targets))).max() <= 3e-4
    # the policy file is refused with another instrument, as its base is
    with pytest.raises(Exception, match=f"calibrated with instrument '{INSTRUMENT}'"):
        load_compensator(out, instrument=shipped_instrument("camera-3marker"))


def test_a_framed_base_without_its_instrument_is_refused_before_training(framed_base, capsys):
    from fourrrr.rl.train_cli import cli

    base = ["--base", str(framed_base / "base.json"), "--out", str(framed_base / "never.json"), "--no-progress"]
    assert cli(base) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"calibrated with instrument '{INSTRUMENT}'" in err
    assert cli([*base, "--instrument", "camera-3marker"]) == 2
    assert "not 'camera-3marker'" in capsys.readouterr().err
    with pytest.raises(SystemExit) as usage:  # out of the field's range: a usage error, at parse time
        cli([*base, "--instrument", INSTRUMENT, "--setup-seed", "-1"])
    assert usage.value.code == 2
    assert "--setup-seed" in capsys.readouterr().err
    assert not (framed_base / "never.json").exists()


def test_a_policy_is_refused_as_the_base_of_another_before_training(tmp_path, capsys):
    """Issue 28, class 7: train_rl.py --base given an RL policy started a 20,000-step training on it."""
    from fourrrr.io.shipped import shipped_model
    from fourrrr.rl.train_cli import cli

    policy = shipped_model("rl_policy.json")
    assert cli(["--base", str(policy), "--out", str(tmp_path / "p.json"), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "is an rl-policy file; the base must be a model" in err
    assert list(tmp_path.iterdir()) == []
