# Best trial of study 'gcivl-scene-play-v0': trial 3, success 0.140 (10 episodes per task, 20000 gradient steps, base entry 'scene-play-v0@cpu').
# Paste into zoo_configs/gcivl.yml and train with `sb3-nfhiql train --algo gcivl --env scene-play-v0 --preset tuned`.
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
  n_timesteps: 20000
  policy: MultiInputPolicy
  policy_kwargs: dict(value_hidden=(256, 256, 256), actor_kwargs=dict(hidden=(256, 256, 256)))
  tau: 0.005
  value_p_curgoal: 0.2
  value_p_randomgoal: 0.3
  value_p_trajgoal: 0.5
