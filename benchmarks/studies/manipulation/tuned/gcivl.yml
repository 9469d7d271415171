# gcivl: each env's best tuning trial (benchmarks/studies/manipulation/tuning), with the steps and evaluations of ENV@cpu.
cube-single-play-v0@tuned:
  actor_p_curgoal: 0.0
  actor_p_randomgoal: 0.0
  actor_p_trajgoal: 1.0
  alpha: 8.292920294667585
  batch_size: 512
  compile_losses: true
  discount: 0.99
  eval_episodes: 10
  eval_freq: 10000
  expectile: 0.8
  learning_rate: 0.0003649132559370322
  n_timesteps: 50000
  policy: MultiInputPolicy
  policy_kwargs: dict(value_hidden=(128, 128, 128), actor_kwargs=dict(hidden=(256, 256, 256)))
  tau: 0.005
  value_p_curgoal: 0.2
  value_p_randomgoal: 0.3
  value_p_trajgoal: 0.5
scene-play-v0@tuned:
  actor_p_curgoal: 0.0
  actor_p_randomgoal: 0.0
  actor_p_trajgoal: 1.0
  alpha: 42.01131718008283
  batch_size: 512
  compile_losses: true
  discount: 0.99
  eval_episodes: 10
  eval_freq: 10000
  expectile: 0.95
  learning_rate: 0.00018714500326652835
  n_timesteps: 50000
  policy: MultiInputPolicy
  policy_kwargs: dict(value_hidden=(256, 256, 256), actor_kwargs=dict(hidden=(256, 256, 256)))
  tau: 0.005
  value_p_curgoal: 0.2
  value_p_randomgoal: 0.3
  value_p_trajgoal: 0.5
