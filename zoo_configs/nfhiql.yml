# NF-HIQL hyperparameters, in rl-zoo's format: one complete entry per env id, as rl-zoo's yaml.safe_load reads it.
# Shared settings are written once with YAML anchors and merge keys: `default: &default` holds the reference
# settings, each env entry starts from them (`<<: *default`) and adds its own, and each ENV@PRESET entry starts
# from its env's entry (`<<: *pointmaze-medium`) and overrides what the preset changes. A key written in an
# entry wins over the merged ones.
# Reference entries: OGBench's HIQL settings (impls/agents/hiql.py) with both actors replaced by
# conditional RealNVP flows (our defaults: 4 affine couplings of 2x256, chosen in benchmarks/studies/ablations/).
# ENV@cpu: tuned for a 2-core CPU: the best trial of an Optuna study on pointmaze-medium (20k steps;
#   benchmarks/studies/tuning/), used untouched on pointmaze-large. On pointmaze-medium its high-level flow
#   also has a 3x256 context encoder (since 0.4.9: it solves the far task 3 more often).
# An earlier version of an entry is reproduced from its release tag (`git checkout v0.4.9`): this file holds the
#   entries to run today.
# ENV@main: the main job (`sb3-nfhiql train` without --env): 20k steps, evaluated at 10k and 20k, at the sizes
#   of the time-budget search's best entry (batch 128, 3x128 value, low-level flow of 6 couplings of 3x128;
#   benchmarks/studies/time_budget/search/) with the @cpu entry's high level, averaged weights acting. Data
#   generation, training and the evaluations take 14.6-14.8 minutes on a 2-core CPU: 66-74% on 3 seeds, against
#   59-70% for the 3k-step @main it replaced (benchmarks/studies/main_job/steps20k/).
# ENV@authors: the paper authors' own JAX settings (docs/DESIGN.md), offered for comparison.
# Presets are read by `sb3-nfhiql train --preset cpu` and `python -m sb3_nfhiql.zoo --preset cpu`.
# cube-single-play-v0@cpu and scene-play-v0@cpu: 50k steps at batch 256, evaluated every 10k on 10 episodes per
# task, with a 3x256 value and flows of 4 couplings of 2x128, and the paper authors' settings (as HIQL's take
# OGBench's): state subgoals 40 steps ahead, expectile 0.9, temperatures 0.3. With HIQL's instead (phi subgoals
# 10 steps ahead, expectile 0.7, temperatures 3), NF-HIQL was at 0-12% on cube-single at 20k steps where these
# reach 24% (benchmarks/studies/manipulation/, "Why NF-HIQL was behind HIQL on cube-single").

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
  policy_kwargs: "dict(value_hidden=(512, 512, 512), high_actor_kwargs=dict(n_couplings=4, hidden=(256, 256)), low_actor_kwargs=dict(n_couplings=4, hidden=(256, 256)))"

pointmaze-medium-navigate-v0: &pointmaze-medium
  <<: *default
  subgoal_steps: 25

pointmaze-large-navigate-v0: &pointmaze-large
  <<: *default
  subgoal_steps: 25

antmaze-medium-navigate-v0: &antmaze-medium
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
  batch_size: 256
  compile_losses: true
  eval_episodes: 10
  learning_rate: 0.000346
  expectile: 0.8
  high_alpha: 0.109
  low_alpha: 1.72
  subgoal_steps: 30
  policy_kwargs: "dict(value_hidden=(256, 256, 256), high_actor_kwargs=dict(n_couplings=6, hidden=(256, 256, 256), noise_std=0.0727, context_encoder=(256, 256, 256)), low_actor_kwargs=dict(n_couplings=4, hidden=(128, 128, 128), noise_std=0.0507))"

pointmaze-medium-navigate-v0@main:
  <<: *pointmaze-medium-cpu
  n_timesteps: 20000
  eval_freq: 10000
  eval_episodes: 20
  batch_size: 128
  learning_rate: 0.0005176
  expectile: 0.75
  low_alpha: 0.7502
  subgoal_steps: 40
  ema_decay: 0.999
  policy_kwargs: "dict(value_hidden=(128, 128, 128), high_actor_kwargs=dict(n_couplings=6, hidden=(256, 256, 256), noise_std=0.0727, context_encoder=(256, 256, 256)), low_actor_kwargs=dict(n_couplings=6, hidden=(128, 128, 128), noise_std=0.1044))"

pointmaze-large-navigate-v0@cpu:
  <<: *pointmaze-large
  n_timesteps: 20000
  batch_size: 256
  compile_losses: true
  eval_episodes: 10
  learning_rate: 0.000346
  expectile: 0.8
  high_alpha: 0.109
  low_alpha: 1.72
  subgoal_steps: 30
  policy_kwargs: "dict(value_hidden=(256, 256, 256), high_actor_kwargs=dict(n_couplings=6, hidden=(256, 256, 256), noise_std=0.0727), low_actor_kwargs=dict(n_couplings=4, hidden=(128, 128, 128), noise_std=0.0507))"

antmaze-medium-navigate-v0@authors:
  <<: *antmaze-medium
  batch_size: 256
  expectile: 0.9
  high_alpha: 0.3
  low_alpha: 0.3
  subgoal_steps: 40
  subgoal_space: state
  policy_kwargs: "dict(value_hidden=(512, 512, 512), optimizer_class=th.optim.AdamW, high_actor_kwargs=dict(n_couplings=6, hidden=(320, 256), permutation='lu', layer_norm=True, context_encoder=(512, 512, 512, 512), context_features=64), low_actor_kwargs=dict(n_couplings=6, hidden=(320, 256), permutation='lu', layer_norm=True, context_encoder=(512, 512, 512, 512), context_features=64))"

cube-single-play-v0@authors:
  <<: *cube-single
  batch_size: 256
  expectile: 0.9
  high_alpha: 0.3
  low_alpha: 0.3
  subgoal_steps: 40
  subgoal_space: state
  policy_kwargs: "dict(value_hidden=(512, 512, 512), optimizer_class=th.optim.AdamW, high_actor_kwargs=dict(n_couplings=6, hidden=(320, 256), permutation='lu', layer_norm=True, context_encoder=(512, 512, 512, 512), context_features=64), low_actor_kwargs=dict(n_couplings=6, hidden=(320, 256), permutation='lu', layer_norm=True, context_encoder=(512, 512, 512, 512), context_features=64))"

cube-single-play-v0@cpu:
  <<: *cube-single
  n_timesteps: 50000
  batch_size: 256
  expectile: 0.9
  high_alpha: 0.3
  low_alpha: 0.3
  subgoal_steps: 40
  subgoal_space: state
  compile_losses: true
  eval_episodes: 10
  eval_freq: 10000
  policy_kwargs: "dict(value_hidden=(256, 256, 256), high_actor_kwargs=dict(n_couplings=4, hidden=(128, 128)), low_actor_kwargs=dict(n_couplings=4, hidden=(128, 128)))"

scene-play-v0@cpu:
  <<: *scene
  n_timesteps: 50000
  batch_size: 256
  expectile: 0.9
  high_alpha: 0.3
  low_alpha: 0.3
  subgoal_steps: 40
  subgoal_space: state
  compile_losses: true
  eval_episodes: 10
  eval_freq: 10000
  policy_kwargs: "dict(value_hidden=(256, 256, 256), high_actor_kwargs=dict(n_couplings=4, hidden=(128, 128)), low_actor_kwargs=dict(n_couplings=4, hidden=(128, 128)))"
