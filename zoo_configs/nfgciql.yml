# NF-GCIQL hyperparameters, in rl-zoo's format: one complete entry per env id, as rl-zoo's yaml.safe_load reads it.
# Shared settings are written once with YAML anchors and merge keys: `default: &default` holds the reference
# settings, each env entry starts from them (`<<: *default`), and each ENV@PRESET entry starts from its env's
# entry (`<<: *pointmaze-medium`) and overrides what the preset changes.
# GCIQL's reference entries (gciql.yml) with the paper's flow actor: 4 RealNVP couplings of 2x256.
# ENV@cpu: sized for a 2-core CPU. ENV@main: what `sb3-nfhiql train --algo nfgciql` runs without --env.
# cube-single-play-v0@cpu and scene-play-v0@cpu: 50k steps at batch 256, evaluated every 10k on 10 episodes per
# task, with a 3x256 value and a flow of 4 couplings of 2x128.

default: &default
  n_timesteps: 1000000
  policy: MultiInputPolicy
  learning_rate: 0.0003
  batch_size: 1024
  discount: 0.99
  actor_p_curgoal: 0.0
  actor_p_trajgoal: 1.0
  actor_p_randomgoal: 0.0
  eval_episodes: 50
  tau: 0.005
  expectile: 0.7
  alpha: 3.0
  value_p_curgoal: 0.2
  value_p_trajgoal: 0.5
  value_p_randomgoal: 0.3
  policy_kwargs: "dict(value_hidden=(512, 512, 512), actor_kwargs=dict(n_couplings=4, hidden=(256, 256)))"

pointmaze-medium-navigate-v0: &pointmaze-medium
  <<: *default

pointmaze-large-navigate-v0: &pointmaze-large
  <<: *default

antmaze-medium-navigate-v0:
  <<: *default

antmaze-large-navigate-v0:
  <<: *default

antsoccer-medium-navigate-v0:
  <<: *default

antsoccer-arena-navigate-v0:
  <<: *default

cube-single-play-v0: &cube-single
  <<: *default

scene-play-v0: &scene
  <<: *default

pointmaze-medium-navigate-v0@cpu: &pointmaze-medium-cpu
  <<: *pointmaze-medium
  n_timesteps: 10000
  batch_size: 256
  compile_losses: true
  eval_episodes: 10
  policy_kwargs: "dict(value_hidden=(256, 256, 256), actor_kwargs=dict(n_couplings=4, hidden=(128, 128)))"

pointmaze-medium-navigate-v0@main:
  <<: *pointmaze-medium-cpu
  eval_episodes: 20

pointmaze-large-navigate-v0@cpu:
  <<: *pointmaze-large
  n_timesteps: 10000
  batch_size: 256
  compile_losses: true
  eval_episodes: 10
  policy_kwargs: "dict(value_hidden=(256, 256, 256), actor_kwargs=dict(n_couplings=4, hidden=(128, 128)))"

cube-single-play-v0@cpu:
  <<: *cube-single
  n_timesteps: 50000
  batch_size: 256
  compile_losses: true
  eval_episodes: 10
  eval_freq: 10000
  expectile: 0.9
  policy_kwargs: "dict(value_hidden=(256, 256, 256), actor_kwargs=dict(n_couplings=4, hidden=(128, 128)))"

scene-play-v0@cpu:
  <<: *scene
  n_timesteps: 50000
  batch_size: 256
  compile_losses: true
  eval_episodes: 10
  eval_freq: 10000
  expectile: 0.9
  policy_kwargs: "dict(value_hidden=(256, 256, 256), actor_kwargs=dict(n_couplings=4, hidden=(128, 128)))"
