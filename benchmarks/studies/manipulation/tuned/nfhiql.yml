# nfhiql: each env's best tuning trial (benchmarks/studies/manipulation/tuning), with the steps and evaluations of ENV@cpu.
cube-single-play-v0@tuned:
  actor_p_curgoal: 0.0
  actor_p_randomgoal: 0.0
  actor_p_trajgoal: 1.0
  batch_size: 256
  compile_losses: true
  discount: 0.99
  eval_episodes: 10
  eval_freq: 10000
  expectile: 0.9
  high_alpha: 0.3
  learning_rate: 0.0003
  low_alpha: 0.3
  n_timesteps: 50000
  policy: MultiInputPolicy
  policy_kwargs: dict(value_hidden=(256, 256, 256), high_actor_kwargs=dict(n_couplings=4, hidden=(128, 128)), low_actor_kwargs=dict(n_couplings=4, hidden=(128, 128)))
  rep_dim: 10
  subgoal_space: state
  subgoal_steps: 40
  tau: 0.005
  value_p_curgoal: 0.2
  value_p_randomgoal: 0.3
  value_p_trajgoal: 0.5
scene-play-v0@tuned:
  actor_p_curgoal: 0.0
  actor_p_randomgoal: 0.0
  actor_p_trajgoal: 1.0
  batch_size: 256
  compile_losses: true
  discount: 0.99
  eval_episodes: 10
  eval_freq: 10000
  expectile: 0.85
  high_alpha: 0.11910543247467258
  learning_rate: 0.0011648877125470958
  low_alpha: 0.38731711593555934
  n_timesteps: 50000
  policy: MultiInputPolicy
  policy_kwargs: dict(value_hidden=(128, 128, 128), high_actor_kwargs=dict(n_couplings=6, hidden=(128, 128), noise_std=0.1437), low_actor_kwargs=dict(n_couplings=4, hidden=(64, 64, 64), noise_std=0.0314))
  rep_dim: 10
  subgoal_space: state
  subgoal_steps: 40
  tau: 0.005
  value_p_curgoal: 0.2
  value_p_randomgoal: 0.3
  value_p_trajgoal: 0.5
