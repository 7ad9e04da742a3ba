"""fourrrr.rl.parts: the hindsight twins are exact (same command, same measured pose, the env's own
reward) and the error-model critic has the shape of the reward."""

from __future__ import annotations

import io

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
torch = pytest.importorskip("torch")

import fourrrr  # noqa: E402,F401  registers FourRRR-v0
from fourrrr.compensation import GeometricCompensator  # noqa: E402
from fourrrr.model.geometry import Geometry  # noqa: E402
from fourrrr.rl import hindsight, parts  # noqa: E402
from fourrrr.rl.spaces import normalise_observation, spaces_of  # noqa: E402
from fourrrr.rl.training import silent_logger  # noqa: E402

SCALE_RAD = 3e-4
COPIES = 6
# twin targets are read back from the float32 observation: x / 80 mm to 2^-24 relative -> ~5 nm
OBS_TARGET_RESOLUTION_MM = 80.0 * 2.0**-23


def _deterministic_env(reward_shape: str):
    """No servo noise, no clearance, ideal tracker: the same command gives the same pose."""
    base = GeometricCompensator(Geometry.nominal())
    env = gym.make(
        "FourRRR-v0",
        preset="nominal",
        backend="analytic",
        nongeometric=False,
        tracker_noise=False,
        base_compensator=base,
        action_scale_rad=SCALE_RAD,
        reward_shape=reward_shape,
        reward_scale_mm=0.01,
    ).unwrapped
    return env, base


@pytest.mark.parametrize("reward_shape", ["linear", "squared", "quadratic"])
def test_hindsight_twins_are_what_the_robot_would_have_scored(reward_shape):
    env, base = _deterministic_env(reward_shape)
    h = hindsight.Hindsight(
        base_command=base.command,
        reward_for=env.reward_for,
        normalise=normalise_observation,
        action_scale_rad=SCALE_RAD,
        error_for=env.reward_error,
        copies=COPIES,
        sigma_mm=0.015,
        seed=3,
        batch=4,
    )
    buf = hindsight.HindsightReplayBuffer(100, env.observation_space, env.action_space, device="cpu", hindsight=h)
    obs, _ = env.reset(seed=0)
    rng = np.random.default_rng(0)
    cmds, rows, next_obs = [], [], []
    for _ in range(4):
        a = rng.uniform(-0.3, 0.3, 4).astype(np.float32)
        nxt, r, term, trunc, info = env.step(a)
        buf.add(obs[None], nxt[None], a[None], np.array([r]), np.array([term]), [info])
        cmds.append(info["alpha_cmd_rad"])
        rows.append(info)
        next_obs.append(nxt)
        obs = nxt
    assert buf.size() == 4 + buf.relabelled and buf.relabelled + buf.dropped == 4 * COPIES
    assert buf.relabelled >= 3 * COPIES
    # the transitions in storage order: real i, then (after the flush at 4) the twins of 0..3
    twins_obs = buf.observations[4 : buf.size(), 0]
    twins_act = buf.actions[4 : buf.size(), 0].astype(np.float64)
    twins_rew = buf.rewards[4 : buf.size(), 0].astype(np.float64)
    targets = twins_obs[:, :3].astype(np.float64) * spaces_of().obs_scale[:3] + spaces_of().obs_offset[:3]
    # which measurement each twin came from: its command is base(g) + scale * a'
    implied = base.command(targets) + SCALE_RAD * twins_act
    src = np.argmin(np.abs(implied[:, None, :] - np.array(cmds)[None]).max(axis=2), axis=1)
    assert np.all(np.diff(src) >= 0)  # twins of measurement 0 first, then 1, ...
    jac_rad_per_mm = 0.01  # |d alpha / d pose| of the 4RRR is below 1/100 mm per rad
    np.testing.assert_allclose(
        implied, np.array(cmds)[src], atol=jac_rad_per_mm * OBS_TARGET_RESOLUTION_MM * 4 + 1e-7 * SCALE_RAD
    )
    # the robot, given that command again, reaches the same pose: the twin's reward is the env's reward for it
    for k in range(len(src)):
        info = rows[src[k]]
        env.cell.move(info["alpha_cmd_rad"])
        again = env.cell.true_pose
        np.testing.assert_allclose(again, info["measured_pose"], atol=1e-9)
        expected = env.reward_for(again, targets[k], info)
        # reward = -w / 0.01 mm (or its square): the float32 target moves w by <= 2 resolutions
        slope = 1.0 / 0.01 * (1.0 if reward_shape == "linear" else 2.0 * abs(float(expected)) ** 0.5)
        assert abs(twins_rew[k] - expected) <= 4 * OBS_TARGET_RESOLUTION_MM * slope + 1e-4 * abs(expected)
        # the stored error vector is the env's, the one the reward is a norm of (float32 storage)
        np.testing.assert_allclose(
            buf.errors[4 + k, 0],
            env.reward_error(again, targets[k]),
            atol=4 * OBS_TARGET_RESOLUTION_MM * 112 / 0.01,
            rtol=1e-6,
        )
    for i, info in enumerate(rows):  # and the real rows'
        np.testing.assert_allclose(
            buf.errors[i, 0], env.reward_error(info["measured_pose"], info["target_pose"]), rtol=1e-6, atol=1e-6
        )
        assert float(buf.rewards[i, 0]) == pytest.approx(
            float(env.reward_for(info["measured_pose"], info["target_pose"], info)), rel=1e-6
        )
    assert np.all(np.abs(twins_act) <= 1.0)
    # the rest of each twin's observation: the real move's previous target and the base's command for g
    res = OBS_TARGET_RESOLUTION_MM / 80.0  # float32 resolution of a normalised slot
    prev = np.array([rows[i]["previous_target_pose"] for i in src])
    np.testing.assert_allclose(
        twins_obs[:, 3:6], normalise_observation(prev, prev, base.command(prev))[:, :3], atol=2 * res
    )
    np.testing.assert_allclose(
        twins_obs[:, 6:10], normalise_observation(targets, prev, base.command(targets))[:, 6:], atol=2 * res
    )
    # twin targets are drawn about the real target (not about the noisy measured pose), ~15 µm
    spread = targets[:, :2] - np.array([rows[i]["target_pose"][:2] for i in src])
    assert 0.005 < np.sqrt(np.mean(spread**2)) < 0.03
    # successor and episode end as the real step's
    np.testing.assert_array_equal(buf.next_observations[4 : buf.size(), 0], np.array(next_obs)[src])
    assert not buf.dones[: buf.size()].any() and not buf.timeouts[: buf.size()].any()


def test_twins_cost_no_measurement_and_are_seeded():
    from fourrrr import rl

    cfg = rl.RLTrainConfig(total_timesteps=300, learning_starts=100, batch_size=32, backend="analytic", progress=False)
    runs = [rl.train(rl.DEFAULT_BASE, cfg) for _ in range(2)]
    (m1, _, i1), (m2, _, i2) = runs
    assert i1["measurements"] == cfg.total_timesteps + i1["resets"]
    assert i1["relabelled_transitions"] > cfg.total_timesteps  # ~copies per measurement, after a 256 batch
    assert i1["relabelled_transitions"] == i2["relabelled_transitions"]
    np.testing.assert_array_equal(m1.replay_buffer.actions, m2.replay_buffer.actions)
    # the saved policy holds neither the helper (base, env) nor the buffer; the critic keeps its shape
    zip_data = rl.zip_bytes(m1)
    loaded = rl.algorithm_class("SAC").load(io.BytesIO(zip_data), device="cpu")
    assert loaded.replay_buffer_kwargs == {} and getattr(loaded.replay_buffer, "hindsight", None) is None
    assert isinstance(loaded.critic, parts.ErrorModelCritic) and loaded.critic.reward_shape == cfg.reward_shape
    assert not any(w in zip_data for w in (b"base_command", b"reward_for", b"LearnedCompensator"))


def test_one_step_pieces_refuse_a_discount():
    from fourrrr import rl

    with pytest.raises(ValueError, match="gamma must be 0"):
        rl.train(rl.DEFAULT_BASE, rl.RLTrainConfig(total_timesteps=10, gamma=0.5, progress=False))


def test_error_model_critic_is_a_norm_of_an_affine_error():
    env, _ = _deterministic_env("linear")
    torch.manual_seed(0)
    critic = parts.ErrorModelCritic(env.observation_space, env.action_space, [8], torch.nn.Flatten(), 10, n_critics=1)
    last = critic.q_networks[0][-1]
    with torch.no_grad():  # e = (1, -2, 0.5), G = [I3 | 0], c: softplus(0) = log 2, for every observation
        last.weight.zero_()
        g = np.zeros((3, 4))
        g[:, :3] = np.eye(3)
        last.bias.copy_(torch.tensor(np.concatenate([[1.0, -2.0, 0.5], g.ravel(), [0.0]]), dtype=torch.float32))
    obs = torch.zeros(5, 10)
    best = torch.tensor([[-1.0, 2.0, -0.5, 0.7]] * 5)  # G a = -e; the 4th action is G's null direction
    q_best = critic(obs, best)[0]
    torch.testing.assert_close(q_best, torch.full((5, 1), -float(np.log(2.0))))
    other = best + torch.tensor(
        [[0.3, 0.0, 0.0, 0.0], [0.0, -0.4, 0.0, 0.0], [0.0, 0.0, 0.1, 0.0], [0.0, 0.0, 0.0, 0.9], [0.3, 0.4, 0.2, 0.0]]
    )
    q = critic(obs, other)[0][:, 0]
    expected = -torch.tensor([0.3, 0.4, 0.1, 0.0, 0.5 + 0.2]) - float(np.log(2.0))
    torch.testing.assert_close(q, expected, atol=1e-5, rtol=0)


def test_hindsight_rejects_bad_settings():
    env, base = _deterministic_env("linear")
    with pytest.raises(ValueError, match="copies"):
        hindsight.Hindsight(base.command, env.reward_for, normalise_observation, SCALE_RAD, copies=-1)
    with pytest.raises(ValueError, match="sigma"):
        hindsight.Hindsight(base.command, env.reward_for, normalise_observation, SCALE_RAD, sigma_mm=0.0)
    with pytest.raises(ValueError, match="reward_shape"):
        parts.ErrorModelCritic(
            env.observation_space, env.action_space, [8], torch.nn.Flatten(), 10, reward_shape="cubic"
        )


def test_hindsight_buffer_takes_one_env():
    env, base = _deterministic_env("linear")
    h = hindsight.Hindsight(base.command, env.reward_for, normalise_observation, SCALE_RAD)
    with pytest.raises(ValueError, match="n_envs=2"):
        hindsight.HindsightReplayBuffer(
            100, env.observation_space, env.action_space, device="cpu", n_envs=2, hindsight=h
        )
    with pytest.raises(ValueError, match="optimize_memory_usage"):
        hindsight.HindsightReplayBuffer(
            100,
            env.observation_space,
            env.action_space,
            device="cpu",
            optimize_memory_usage=True,
            handle_timeout_termination=False,
            hindsight=h,
        )


class _PlantedBias:
    """Nominal inverse kinematics aimed off by a known offset: the robot lands at target + offset."""

    kind = "planted-bias"

    def __init__(self, offset_mm_rad):
        self.offset = np.asarray(offset_mm_rad, dtype=np.float64)
        self.nominal = GeometricCompensator(Geometry.nominal())

    def command(self, targets):
        return self.nominal.command(np.asarray(targets, dtype=np.float64) + self.offset)


def _planted_sac(offset, *, gamma=0.0, error_for=True):
    base = _PlantedBias(offset)
    env = gym.make(
        "FourRRR-v0",
        preset="nominal",
        backend="analytic",
        nongeometric=False,
        tracker_noise=False,
        base_compensator=base,
        action_scale_rad=SCALE_RAD,
        reward_shape="quadratic",
        reward_scale_mm=0.01,
        workspace_half_width_mm=20.0,
    )
    u = env.unwrapped
    h = hindsight.Hindsight(
        base_command=base.command,
        reward_for=u.reward_for,
        normalise=normalise_observation,
        action_scale_rad=SCALE_RAD,
        error_for=u.reward_error if error_for else None,
        copies=2,
        seed=0,
    )
    model = parts.ErrorModelSAC(
        parts.ErrorModelSACPolicy,
        env,
        gamma=gamma,
        learning_starts=300,
        batch_size=256,
        learning_rate=3e-3,
        ent_coef=0.001,
        seed=0,
        device="cpu",
        replay_buffer_class=hindsight.HindsightReplayBuffer,
        replay_buffer_kwargs={"hindsight": h},
        policy_kwargs={"net_arch": [32, 32], "activation_fn": torch.nn.Tanh, "reward_shape": "quadratic"},
    )
    model.set_logger(silent_logger())  # SB3's default logger leaves a folder SB3-<date> in the temp dir
    return model, env, base


def test_error_model_sac_recovers_a_planted_bias():
    """Plant a 25 µm aiming error on a noise-free robot: the critic's error at zero action must find
    it, and the deterministic policy must cancel it."""
    offset = np.array([0.02, -0.015, 0.0])  # [mm, mm, rad]: |offset| = 25 µm
    torch.manual_seed(0)
    model, env, base = _planted_sac(offset)
    model.learn(1500)
    rng = np.random.default_rng(5)
    targets = np.column_stack([rng.uniform(-15.0, 15.0, (20, 2)), np.zeros(20)])
    prev = np.column_stack([rng.uniform(-15.0, 15.0, (20, 2)), np.zeros(20)])
    obs = torch.tensor(normalise_observation(targets, prev, base.command(targets)))
    with torch.no_grad():
        err, _ = model.critic.errors(obs, torch.zeros(20, 4))[0]
    planted = offset * np.array([1.0, 1.0, 112.0]) / 0.01  # the reward's units: (2, -1.5, 0)
    np.testing.assert_allclose(err.numpy(), np.broadcast_to(planted, (20, 3)), atol=0.25)  # 2.5 µm of 25
    action, _ = model.predict(obs.numpy(), deterministic=True)
    cell = env.unwrapped.cell
    left = []
    for t, a in zip(targets, action, strict=False):
        cell.move(base.command(t) + SCALE_RAD * a)
        left.append(np.hypot(*(cell.true_pose[:2] - t[:2])))
    assert np.sqrt(np.mean(np.square(left))) < 0.004  # 25 µm -> under 4 µm [mm]


def test_error_model_sac_needs_its_pieces():
    """Refused when learning starts, before a single measurement."""
    model, env, _ = _planted_sac(np.zeros(3), gamma=0.5)
    with pytest.raises(ValueError, match="gamma must be 0"):
        model.learn(310)
    assert model.num_timesteps == 0 and model.replay_buffer.size() == 0
    model, _, _ = _planted_sac(np.zeros(3), error_for=False)
    with pytest.raises(ValueError, match="error_for"):
        model.learn(310)
    model, _, _ = _planted_sac(np.zeros(3))
    model.critic.reward_shape = "linear"  # the env's is quadratic
    with pytest.raises(ValueError, match="reward_shape"):
        model.learn(310)


def test_error_model_sac_saves_and_loads_as_sac():
    """What RLCompensator does: a trained ErrorModelSAC saved, loaded by SB3's plain SAC (and by
    itself), predicts the same actions."""
    from stable_baselines3 import SAC

    model, _, base = _planted_sac(np.array([0.01, 0.0, 0.0]))
    model.learn(400)
    data = io.BytesIO()
    model.replay_buffer_kwargs = {}
    model.save(data)
    obs = normalise_observation(
        np.array([[1.0, 2.0, 0.0]] * 3), np.zeros((3, 3)), base.command(np.array([[1.0, 2.0, 0.0]] * 3))
    )
    want, _ = model.predict(obs, deterministic=True)
    for cls in (SAC, parts.ErrorModelSAC):
        data.seek(0)
        got, _ = cls.load(data, device="cpu").predict(obs, deterministic=True)
        np.testing.assert_array_equal(got, want)


def test_relu_and_plain_sb3_settings_train():
    from fourrrr import rl

    for critic, copies in (("mlp", 0), ("error-model", 2)):
        cfg = rl.RLTrainConfig(
            total_timesteps=120,
            learning_starts=60,
            batch_size=16,
            backend="analytic",
            progress=False,
            activation="relu",
            critic=critic,
            hindsight_copies=copies,
        )
        model, _, _ = rl.train(rl.DEFAULT_BASE, cfg)
        assert isinstance(model.actor.latent_pi[1], torch.nn.ReLU)
