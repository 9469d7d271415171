# hiql: each env's best tuning trial (benchmarks/studies/manipulation/tuning), with the steps and evaluations of ENV@cpu.
cube-single-play-v0@tuned:
  actor_p_curgoal: 0.0
  actor_p_randomgoal: 0.0
  actor_p_trajgoal: 1.0
  batch_size: 512
  compile_losses: true
  discount: 0.99
  eval_episodes: 10
  eval_freq: 10000
  expectile: 0.6
  high_alpha: 0.17504037761799038
  learning_rate: 0.0005093146037907143
  low_alpha: 2.195321695863657
  n_timesteps: 50000
  policy: MultiInputPolicy
  policy_kwargs: dict(value_hidden=(384, 384), high_actor_kwargs=dict(hidden=(384, 384)), low_actor_kwargs=dict(hidden=(384, 384)))
  rep_dim: 10
  subgoal_space: rep
  subgoal_steps: 35
  tau: 0.005
  value_p_curgoal: 0.2
  value_p_randomgoal: 0.3
  value_p_trajgoal: 0.5
scene-play-v0@tuned:
  actor_p_curgoal: 0.0
  actor_p_randomgoal: 0.0
  actor_p_trajgoal: 1.0
  batch_size: 512
  compile_losses: true
  discount: 0.99
  eval_episodes: 10
  eval_freq: 10000
  expectile: 0.9
  high_alpha: 0.47013642466932126
  learning_rate: 0.0011532750093988702
  low_alpha: 0.22429567920420024
  n_timesteps: 50000
  policy: MultiInputPolicy
  policy_kwargs: dict(value_hidden=(384, 384, 384), high_actor_kwargs=dict(hidden=(128, 128, 128)), low_actor_kwargs=dict(hidden=(128, 128, 128)))
  rep_dim: 10
  subgoal_space: rep
  subgoal_steps: 20
  tau: 0.005
  value_p_curgoal: 0.2
  value_p_randomgoal: 0.3
  value_p_trajgoal: 0.5
