# NF-GCBC hyperparameters, in rl-zoo's format: one complete entry per env id, as rl-zoo's yaml.safe_load reads it.
# Shared settings are written once with YAML anchors and merge keys: `default: &default` holds the reference
# settings, each env entry starts from them (`<<: *default`), and each ENV@PRESET entry starts from its env's
# entry (`<<: *pointmaze-medium`) and overrides what the preset changes.
# Reference entries: the code of Ghugare & Eysenbach 2025 ("Normalizing Flows are Capable Models for RL"): batch
# 256, goals at geometric offsets, 6 couplings of 2x256 with LayerNorm and LU mixing, a 4x512 context encoder to
# 64 features, target noise 0.1 removed by a Tweedie step; their commands use discount 0.97 on every OGBench task.
# ENV@cpu: sized for a 2-core CPU. ENV@main: what `sb3-nfhiql train --algo nfgcbc` runs without --env.
# cube-single-play-v0@cpu and scene-play-v0@cpu: 50k steps at batch 256, evaluated every 10k on 10 episodes per
# task, with the reference flow.

default: &default
  n_timesteps: 1000000
  policy: MultiInputPolicy
  learning_rate: 0.0003
  batch_size: 256
  discount: 0.99
  actor_p_curgoal: 0.0
  actor_p_trajgoal: 1.0
  actor_p_randomgoal: 0.0
  actor_geom_sample: true
  eval_episodes: 50
  policy_kwargs: "dict(actor_kwargs=dict(n_couplings=6, hidden=(256, 256), permutation='lu', layer_norm=True, context_encoder=(512, 512, 512, 512), context_features=64, noise_std=0.1, denoise=True))"

pointmaze-medium-navigate-v0: &pointmaze-medium
  <<: *default

pointmaze-large-navigate-v0: &pointmaze-large
  <<: *default

antmaze-medium-navigate-v0:
  <<: *default
  discount: 0.97

antmaze-large-navigate-v0:
  <<: *default
  discount: 0.97

antsoccer-medium-navigate-v0:
  <<: *default
  discount: 0.97

antsoccer-arena-navigate-v0:
  <<: *default
  discount: 0.97

cube-single-play-v0: &cube-single
  <<: *default
  discount: 0.97

scene-play-v0: &scene
  <<: *default
  discount: 0.97

pointmaze-medium-navigate-v0@cpu: &pointmaze-medium-cpu
  <<: *pointmaze-medium
  n_timesteps: 10000
  compile_losses: true
  eval_episodes: 10
  policy_kwargs: "dict(actor_kwargs=dict(n_couplings=4, hidden=(128, 128), permutation='lu', layer_norm=True, context_encoder=(256, 256), context_features=64, noise_std=0.1, denoise=True))"

pointmaze-medium-navigate-v0@main:
  <<: *pointmaze-medium-cpu
  eval_episodes: 20

pointmaze-large-navigate-v0@cpu:
  <<: *pointmaze-large
  n_timesteps: 10000
  compile_losses: true
  eval_episodes: 10
  policy_kwargs: "dict(actor_kwargs=dict(n_couplings=4, hidden=(128, 128), permutation='lu', layer_norm=True, context_encoder=(256, 256), context_features=64, noise_std=0.1, denoise=True))"

cube-single-play-v0@cpu:
  <<: *cube-single
  n_timesteps: 50000
  batch_size: 256
  compile_losses: true
  eval_episodes: 10
  eval_freq: 10000

scene-play-v0@cpu:
  <<: *scene
  n_timesteps: 50000
  batch_size: 256
  compile_losses: true
  eval_episodes: 10
  eval_freq: 10000
