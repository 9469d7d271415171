# nfgcbc: each env's best tuning trial (benchmarks/studies/manipulation/tuning), with the steps and evaluations of ENV@cpu.
cube-single-play-v0@tuned:
  actor_geom_sample: true
  actor_p_curgoal: 0.0
  actor_p_randomgoal: 0.0
  actor_p_trajgoal: 1.0
  batch_size: 512
  compile_losses: true
  discount: 0.97
  eval_episodes: 10
  eval_freq: 10000
  learning_rate: 0.0005093146037907143
  n_timesteps: 50000
  policy: MultiInputPolicy
  policy_kwargs: dict(actor_kwargs=dict(n_couplings=2, hidden=(256, 256, 256), permutation='lu', layer_norm=True, context_encoder=(512, 512, 512, 512), context_features=64, noise_std=0.0418, denoise=True))
scene-play-v0@tuned:
  actor_geom_sample: true
  actor_p_curgoal: 0.0
  actor_p_randomgoal: 0.0
  actor_p_trajgoal: 1.0
  batch_size: 512
  compile_losses: true
  discount: 0.97
  eval_episodes: 10
  eval_freq: 10000
  learning_rate: 0.0005093146037907143
  n_timesteps: 50000
  policy: MultiInputPolicy
  policy_kwargs: dict(actor_kwargs=dict(n_couplings=2, hidden=(256, 256, 256), permutation='lu', layer_norm=True, context_encoder=(512, 512, 512, 512), context_features=64, noise_std=0.0418, denoise=True))
