# rl-baselines3-zoo hyperparameters for FourRRR-v0 with TD3: stable-baselines3's own defaults (the
# reference point of issue 26's benchmark), on the task of hyperparams/sac.yml (the same env_kwargs;
# tests/test_rl.py checks that they agree and trains each file a few hundred steps). Run from the
# repository root:
#
#   python -m rl_zoo3.train --algo td3 --env FourRRR-v0 --gym-packages fourrrr \
#       --conf-file hyperparams/td3.yml --seed 0
FourRRR-v0: &defaults
  n_timesteps: 20000            # env steps = tracker measurements
  policy: 'MlpPolicy'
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
