# GCBC hyperparameters (rl-zoo format; ENV@PRESET entries list what differs from ENV).
# Reference entries: OGBench's impls/agents/gcbc.py (3x512 Gaussian actor, batch 1024, uniform trajectory goals).

default:
  n_timesteps: 1000000
  policy: MultiInputPolicy
  learning_rate: 0.0003
  batch_size: 1024
  discount: 0.99
  actor_p_curgoal: 0.0
  actor_p_trajgoal: 1.0
  actor_p_randomgoal: 0.0
  eval_episodes: 50
  policy_kwargs: "dict(actor_kwargs=dict(hidden=(512, 512, 512)))"

pointmaze-medium-navigate-v0: {}

pointmaze-large-navigate-v0: {}

antmaze-medium-navigate-v0: {}

antmaze-large-navigate-v0: {}

antsoccer-medium-navigate-v0: {}

antsoccer-arena-navigate-v0: {}

cube-single-play-v0: {}

scene-play-v0: {}

pointmaze-medium-navigate-v0@cpu:
  n_timesteps: 10000
  batch_size: 256
  compile_losses: true
  eval_episodes: 10
  policy_kwargs: "dict(actor_kwargs=dict(hidden=(256, 256, 256)))"

pointmaze-large-navigate-v0@cpu:
  n_timesteps: 10000
  batch_size: 256
  compile_losses: true
  eval_episodes: 10
  policy_kwargs: "dict(actor_kwargs=dict(hidden=(256, 256, 256)))"

