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
FourRRR-v0: &defaults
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
  env_kwargs: &task
    base_compensator: models/residual_mlp.json   # relative to the working directory
    preset: paper-no-backlash   # FourRRR-v0's robot (the paper preset without its dead band)
    backend: pymunk
    action_scale_rad: 0.0003    # joint correction at |action| = 1 [rad]
    reward_scale_mm: 0.01       # reward -1 per 10 µm of weighted measured error [mm]
    reward_shape: quadratic
    episode_length: 50
    workspace_half_width_mm: 60.0
# The registered variants (fourrrr_env.TASKS, docs/environment.md): the same settings; each env_kwargs
# repeats its task's own options (a different one here would override the task's).
FourRRR-Backlash-v0:
  <<: *defaults
  env_kwargs:
    <<: *task
    preset: paper               # the paper preset: its reducers' dead bands, the approach moves the platform
FourRRR-Drift-v0:
  <<: *defaults
  env_kwargs:
    <<: *task
    drift: thermal              # the robot expands with the hall's temperature
    observe_error: true         # the last measured error is observed, to follow it
ThreeRRR-v0:
  <<: *defaults
  env_kwargs:
    <<: *task
    base_compensator: models/residual_mlp_3rrr-120.json   # the shipped 3RRR's structured model
