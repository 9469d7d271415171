# Best trial of study 'nfhiql-scene-play-v0': trial 5, success 0.040 (10 episodes per task, 20000 gradient steps, base entry 'scene-play-v0@cpu').
# Paste into zoo_configs/nfhiql.yml and train with `sb3-nfhiql train --algo nfhiql --env scene-play-v0 --preset tuned`.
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
  n_timesteps: 20000
  policy: MultiInputPolicy
  policy_kwargs: dict(value_hidden=(128, 128, 128), high_actor_kwargs=dict(n_couplings=6, hidden=(128, 128), noise_std=0.1437), low_actor_kwargs=dict(n_couplings=4, hidden=(64, 64, 64), noise_std=0.0314))
  rep_dim: 10
  subgoal_space: state
  subgoal_steps: 40
  tau: 0.005
  value_p_curgoal: 0.2
  value_p_randomgoal: 0.3
  value_p_trajgoal: 0.5
