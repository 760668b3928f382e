# rl-zoo3 hyperparameters for MecanumTrack-v0 (docs/ecosystem.md). Run from the repository root:
#   python -m rl_zoo3.train --algo sac --env MecanumTrack-v0 --gym-packages mecanum_env \
#     -conf hyperparams/sac.yml --eval-env-kwargs dt:0.01 duration:5.0 max_episode_steps:500 \
#     --seed 0 --log-folder runs/zoo
# (rl-zoo3 2.x gives its evaluation env the CLI's --env-kwargs only, not this file's env_kwargs:
# without --eval-env-kwargs it evaluates on the default 30 s episodes at 1 kHz.)
# The env at 100 Hz (dt = 10 ms, 500-step episodes of 5 s); max_episode_steps makes gym.make's
# TimeLimit (and env.spec) match the env's own round(duration/dt).
MecanumTrack-v0:
  n_envs: 1
  n_timesteps: !!float 3e4
  policy: 'MlpPolicy'
  env_kwargs:
    preset: ideal
    dt: 0.01
    duration: 5.0
    max_episode_steps: 500
  env_wrapper:
    - gymnasium.wrappers.RescaleAction:
        min_action: -1.0
        max_action: 1.0
  learning_starts: 1000
  buffer_size: 100000
  batch_size: 256
  gamma: 0.98
  tau: 0.02
  learning_rate: !!float 7.3e-4
  train_freq: 8
  gradient_steps: 8
  policy_kwargs: "dict(net_arch=[128, 128])"
