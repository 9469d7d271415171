# Best trial of study 'gciql-cube-single-play-v0': trial 3, success 0.120 (10 episodes per task, 20000 gradient steps, base entry 'cube-single-play-v0@cpu').
# Paste into zoo_configs/gciql.yml and train with `sb3-nfhiql train --algo gciql --env cube-single-play-v0 --preset tuned`.
cube-single-play-v0@tuned:
  actor_loss: ddpgbc
  actor_p_curgoal: 0.0
  actor_p_randomgoal: 0.0
  actor_p_trajgoal: 1.0
  alpha: 1.0
  batch_size: 256
  compile_losses: true
  discount: 0.99
  eval_episodes: 10
  eval_freq: 10000
  expectile: 0.9
  learning_rate: 0.0003
  n_timesteps: 20000
  policy: MultiInputPolicy
  policy_kwargs: dict(value_hidden=(256, 256, 256), actor_kwargs=dict(hidden=(256, 256, 256)))
  tau: 0.005
  value_p_curgoal: 0.2
  value_p_randomgoal: 0.3
  value_p_trajgoal: 0.5
