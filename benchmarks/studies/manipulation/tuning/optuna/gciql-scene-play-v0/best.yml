# Best trial of study 'gciql-scene-play-v0': trial 3, success 0.180 (10 episodes per task, 20000 gradient steps, base entry 'scene-play-v0@cpu').
# Paste into zoo_configs/gciql.yml and train with `sb3-nfhiql train --algo gciql --env scene-play-v0 --preset tuned`.
scene-play-v0@tuned:
  actor_loss: ddpgbc
  actor_p_curgoal: 0.0
  actor_p_randomgoal: 0.0
  actor_p_trajgoal: 1.0
  alpha: 0.8292920294667586
  batch_size: 512
  compile_losses: true
  discount: 0.99
  eval_episodes: 10
  eval_freq: 10000
  expectile: 0.8
  learning_rate: 0.0003649132559370322
  n_timesteps: 20000
  policy: MultiInputPolicy
  policy_kwargs: dict(value_hidden=(128, 128, 128), actor_kwargs=dict(hidden=(256, 256, 256)))
  tau: 0.005
  value_p_curgoal: 0.2
  value_p_randomgoal: 0.3
  value_p_trajgoal: 0.5
