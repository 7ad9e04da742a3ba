# rl-baselines3-zoo hyperparameters for FourRRR-v0 (the defaults of fourrrr.rl.TrainConfig and
# training/train_rl.py; tests/test_rl.py checks that they agree). Run from the repository root:
#
#   python -m rl_zoo3.train --algo sac --env FourRRR-v0 --gym-packages fourrrr \
#       --conf-file hyperparams/sac.yml --seed 0
#
# This is plain stable-baselines3 SAC: rl-zoo builds SB3's own classes, so it cannot use what
# train_rl.py trains with by default (fourrrr.rl.parts: the error-model critic ErrorModelSAC, the
# reward-shaped critic and the hindsight twins in the replay buffer). Expect it to need far more
# measurements for the same gain; it is the reference point, and the way to run rl-zoo's tuning.
FourRRR-v0:
  n_timesteps: 20000            # env steps = tracker measurements (TrainConfig.total_timesteps)
  policy: 'MlpPolicy'
  learning_rate: 0.001
  batch_size: 256
  buffer_size: 20000            # every transition kept (no hindsight twins here)
  gamma: 0.0                    # a contextual bandit: each move's error depends on that move alone
  learning_starts: 2000
  train_freq: 1
  gradient_steps: 2
  ent_coef: 0.01
  policy_kwargs: "dict(net_arch=[64, 64], activation_fn=nn.Tanh)"
  env_kwargs:
    base_compensator: models/residual_mlp.json   # relative to the working directory
    preset: paper
    backend: pymunk
    action_scale_rad: 0.0003    # joint correction at |action| = 1 [rad]
    reward_scale_mm: 0.01       # reward -1 per 10 µm of weighted measured error [mm]
    reward_shape: quadratic
    episode_length: 50
    workspace_half_width_mm: 60.0
