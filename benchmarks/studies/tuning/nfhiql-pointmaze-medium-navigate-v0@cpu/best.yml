# Best trial of study 'nfhiql-pointmaze-medium-navigate-v0@cpu': trial 1, success 0.720 (10 episodes per task, 20000 gradient steps, base entry 'pointmaze-medium-navigate-v0@cpu').
# Paste into zoo_configs/nfhiql.yml and train with `sb3-nfhiql train --algo nfhiql --env pointmaze-medium-navigate-v0 --preset tuned`.
pointmaze-medium-navigate-v0@tuned:
  actor_p_curgoal: 0.0
  actor_p_randomgoal: 0.0
  actor_p_trajgoal: 1.0
  batch_size: 256
  compile_losses: true
  discount: 0.99
  eval_episodes: 10
  expectile: 0.8
  high_alpha: 0.10903843281968525
  learning_rate: 0.0003463280136253017
  low_alpha: 1.7189806743319385
  n_timesteps: 20000
  policy: MultiInputPolicy
  policy_kwargs: dict(value_hidden=(256, 256, 256), high_actor_kwargs=dict(n_couplings=6, hidden=(256, 256, 256), noise_std=0.0727), low_actor_kwargs=dict(n_couplings=4, hidden=(128, 128, 128), noise_std=0.0507))
  rep_dim: 10
  subgoal_space: rep
  subgoal_steps: 30
  tau: 0.005
  value_p_curgoal: 0.2
  value_p_randomgoal: 0.3
  value_p_trajgoal: 0.5
