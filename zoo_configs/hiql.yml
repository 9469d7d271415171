# HIQL hyperparameters, in rl-zoo's format: one complete entry per env id, as rl-zoo's yaml.safe_load reads it.
# Shared settings are written once with YAML anchors and merge keys: `default: &default` holds the reference
# settings, each env entry starts from them (`<<: *default`) and adds its own, and each ENV@PRESET entry starts
# from its env's entry (`<<: *pointmaze-medium`) and overrides what the preset changes.
# Reference entries: OGBench's impls/agents/hiql.py: Gaussian actors, 3x512 MLPs, fixed std 1.
# ENV@cpu: tuned for a 2-core CPU with the same search and budget as nfhiql.yml's (the best trial of an Optuna
#   study on pointmaze-medium, benchmarks/studies/tuning/).
# An earlier version of an entry is reproduced from its release tag (`git checkout v0.4.9`): this file holds the
#   entries to run today.
# ENV@main: what `sb3-nfhiql train --algo hiql` runs without --env: the @cpu entry, 20 episodes per task.
# cube-single-play-v0@cpu and scene-play-v0@cpu: 50k steps at batch 256, evaluated every 10k on 10 episodes per
# task, with 3x256 networks.

default: &default
  n_timesteps: 1000000
  policy: MultiInputPolicy
  learning_rate: 0.0003
  batch_size: 1024
  discount: 0.99
  tau: 0.005
  expectile: 0.7
  high_alpha: 3.0
  low_alpha: 3.0
  rep_dim: 10
  subgoal_space: rep
  value_p_curgoal: 0.2
  value_p_trajgoal: 0.5
  value_p_randomgoal: 0.3
  actor_p_curgoal: 0.0
  actor_p_trajgoal: 1.0
  actor_p_randomgoal: 0.0
  eval_episodes: 50
  policy_kwargs: "dict(value_hidden=(512, 512, 512), high_actor_kwargs=dict(hidden=(512, 512, 512)), low_actor_kwargs=dict(hidden=(512, 512, 512)))"

pointmaze-medium-navigate-v0: &pointmaze-medium
  <<: *default
  subgoal_steps: 25

pointmaze-large-navigate-v0: &pointmaze-large
  <<: *default
  subgoal_steps: 25

antmaze-medium-navigate-v0:
  <<: *default
  subgoal_steps: 25

antmaze-large-navigate-v0:
  <<: *default
  subgoal_steps: 25

antsoccer-medium-navigate-v0:
  <<: *default
  subgoal_steps: 25

antsoccer-arena-navigate-v0:
  <<: *default
  subgoal_steps: 25

cube-single-play-v0: &cube-single
  <<: *default
  subgoal_steps: 10

scene-play-v0: &scene
  <<: *default
  subgoal_steps: 10

pointmaze-medium-navigate-v0@cpu: &pointmaze-medium-cpu
  <<: *pointmaze-medium
  n_timesteps: 20000
  batch_size: 128
  compile_losses: true
  eval_episodes: 10
  learning_rate: 0.000518
  expectile: 0.75
  high_alpha: 1.96
  low_alpha: 0.75
  subgoal_steps: 40
  policy_kwargs: "dict(value_hidden=(128, 128, 128), high_actor_kwargs=dict(hidden=(128, 128, 128)), low_actor_kwargs=dict(hidden=(128, 128, 128)))"

pointmaze-medium-navigate-v0@main:
  <<: *pointmaze-medium-cpu
  eval_episodes: 20

pointmaze-large-navigate-v0@cpu:
  <<: *pointmaze-large
  n_timesteps: 20000
  batch_size: 128
  compile_losses: true
  eval_episodes: 10
  learning_rate: 0.000518
  expectile: 0.75
  high_alpha: 1.96
  low_alpha: 0.75
  subgoal_steps: 40
  policy_kwargs: "dict(value_hidden=(128, 128, 128), high_actor_kwargs=dict(hidden=(128, 128, 128)), low_actor_kwargs=dict(hidden=(128, 128, 128)))"

cube-single-play-v0@cpu:
  <<: *cube-single
  n_timesteps: 50000
  batch_size: 256
  compile_losses: true
  eval_episodes: 10
  eval_freq: 10000
  policy_kwargs: "dict(value_hidden=(256, 256, 256), high_actor_kwargs=dict(hidden=(256, 256, 256)), low_actor_kwargs=dict(hidden=(256, 256, 256)))"

scene-play-v0@cpu:
  <<: *scene
  n_timesteps: 50000
  batch_size: 256
  compile_losses: true
  eval_episodes: 10
  eval_freq: 10000
  policy_kwargs: "dict(value_hidden=(256, 256, 256), high_actor_kwargs=dict(hidden=(256, 256, 256)), low_actor_kwargs=dict(hidden=(256, 256, 256)))"
