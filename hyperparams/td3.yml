# rl-baselines3-zoo hyperparameters for FourRRR-v0 with TD3: stable-baselines3's own defaults (the
# reference point of issue 26's benchmark), on the task of hyperparams/sac.yml (the same env_kwargs;
# tests/test_rl.py checks that they agree and trains each file a few hundred steps). Run from the
# repository root:
#
#   python -m rl_zoo3.train --algo td3 --env FourRRR-v0 --gym-packages fourrrr \
#       --conf-file hyperparams/td3.yml --seed 0
FourRRR-v0:
  n_timesteps: 20000            # env steps = tracker measurements
  policy: 'MlpPolicy'
  env_kwargs:
    base_compensator: models/residual_mlp.json   # relative to the working directory
    preset: paper
    backend: pymunk
    action_scale_rad: 0.0003    # joint correction at |action| = 1 [rad]
    reward_scale_mm: 0.01       # reward -1 per 10 µm of weighted measured error [mm]
    reward_shape: quadratic
    episode_length: 50
    workspace_half_width_mm: 60.0
