# rl-zoo3 hyperparameters for MecanumTrack-v0 (docs/ecosystem.md). Run from the repository root:
#   python -m rl_zoo3.train --algo ppo --env MecanumTrack-v0 --gym-packages mecanum_env \
#     -conf hyperparams/ppo.yml --eval-env-kwargs dt:0.01 duration:5.0 max_episode_steps:500 \
#     --seed 0 --log-folder runs/zoo
# (rl-zoo3 2.x gives its evaluation env the CLI's --env-kwargs only, not this file's env_kwargs:
# without --eval-env-kwargs it evaluates on the default 30 s episodes at 1 kHz.)
# The env at 100 Hz (dt = 10 ms, 500-step episodes of 5 s): plain RL gets a horizon it can credit-assign;
# max_episode_steps makes gym.make's TimeLimit (and env.spec) match the env's own round(duration/dt).
MecanumTrack-v0:
  n_envs: 8
  n_timesteps: !!float 2e5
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
  normalize: "{'norm_obs': True, 'norm_reward': True}"
  n_steps: 512
  batch_size: 256
  n_epochs: 10
  gamma: 0.98
  gae_lambda: 0.95
  learning_rate: !!float 3e-4
  ent_coef: 0.0
  clip_range: 0.2
  policy_kwargs: "dict(net_arch=dict(pi=[64, 64], vf=[64, 64]), log_std_init=-1.0)"

# MecanumTrackAgent-v0 (mecanum_env.agent_env): the agent-rate id, by id, with no env kwargs:
#   python -m rl_zoo3.train --algo ppo --env MecanumTrackAgent-v0 --gym-packages mecanum_env \
#     -conf hyperparams/ppo.yml --seed 0 --log-folder runs/zoo
# Its observations are already scaled (norm_obs off: the policy needs no statistics to run elsewhere,
# e.g. in mecanum-bench); returns are normalised. python -m train.scratch reads this entry too
# (plain values only: policy_kwargs is a mapping, not code).
MecanumTrackAgent-v0:
  n_envs: 16
  n_timesteps: !!float 2e6
  policy: 'MlpPolicy'
  normalize: "{'norm_obs': False, 'norm_reward': True}"
  n_steps: 256
  batch_size: 512
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 0.95
  learning_rate: !!float 3e-4
  ent_coef: 0.0
  clip_range: 0.2
  policy_kwargs:
    net_arch:
      pi: [64, 64]
      vf: [64, 64]
    log_std_init: -1.0
