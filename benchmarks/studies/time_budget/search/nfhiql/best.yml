# Best trial of study 'nfhiql-budget15': trial 0, success 0.840 (10 episodes per task, 1000000000 gradient steps, base entry 'pointmaze-medium-navigate-v0@cpu').
# Paste into zoo_configs/nfhiql.yml and train with `sb3-nfhiql train --algo nfhiql --env pointmaze-medium-navigate-v0 --preset tuned`.
pointmaze-medium-navigate-v0@tuned:
  actor_p_curgoal: 0.0
  actor_p_randomgoal: 0.0
  actor_p_trajgoal: 1.0
  batch_size: 128
  compile_losses: true
  discount: 0.99
  eval_episodes: 10
  expectile: 0.75
  high_alpha: 1.9578897201213006
  learning_rate: 0.0005176340429875835
  low_alpha: 0.7501954443620124
  n_timesteps: 1000000000
  policy: MultiInputPolicy
  policy_kwargs: dict(value_hidden=(128, 128, 128), high_actor_kwargs=dict(n_couplings=6, hidden=(128, 128, 128), noise_std=0.1957, context_encoder=(256, 256, 256)), low_actor_kwargs=dict(n_couplings=6, hidden=(128, 128, 128), noise_std=0.1044))
  rep_dim: 10
  subgoal_space: rep
  subgoal_steps: 40
  tau: 0.005
  value_p_curgoal: 0.2
  value_p_randomgoal: 0.3
  value_p_trajgoal: 0.5
