# The candidates screened for the 20k-step main job (screen.sh), each a complete entry. `fast` is the time-budget
# search's best NF-HIQL entry (benchmarks/studies/time_budget/search/nfhiql/best.yml) cut to 20k steps; A gives it
# the high level of pointmaze-medium's @cpu entry (temperature 0.109, 6 couplings of 3x256, noise 0.0727, the
# 3x256 context encoder); B only the temperature and the noise; E a temperature of 0.5. A became @main.
fast: &fast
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
  n_timesteps: 20000
  policy: MultiInputPolicy
  policy_kwargs: dict(value_hidden=(128, 128, 128), high_actor_kwargs=dict(n_couplings=6, hidden=(128, 128, 128), noise_std=0.1957, context_encoder=(256, 256, 256)), low_actor_kwargs=dict(n_couplings=6, hidden=(128, 128, 128), noise_std=0.1044))
  rep_dim: 10
  subgoal_space: rep
  subgoal_steps: 40
  tau: 0.005
  value_p_curgoal: 0.2
  value_p_randomgoal: 0.3
  value_p_trajgoal: 0.5
pointmaze-medium-navigate-v0@fast:
  <<: *fast
pointmaze-medium-navigate-v0@A:
  <<: *fast
  high_alpha: 0.109
  policy_kwargs: dict(value_hidden=(128, 128, 128), high_actor_kwargs=dict(n_couplings=6, hidden=(256, 256, 256), noise_std=0.0727, context_encoder=(256, 256, 256)), low_actor_kwargs=dict(n_couplings=6, hidden=(128, 128, 128), noise_std=0.1044))
pointmaze-medium-navigate-v0@B:
  <<: *fast
  high_alpha: 0.109
  policy_kwargs: dict(value_hidden=(128, 128, 128), high_actor_kwargs=dict(n_couplings=6, hidden=(128, 128, 128), noise_std=0.0727, context_encoder=(256, 256, 256)), low_actor_kwargs=dict(n_couplings=6, hidden=(128, 128, 128), noise_std=0.1044))
pointmaze-medium-navigate-v0@E:
  <<: *fast
  high_alpha: 0.5
  policy_kwargs: dict(value_hidden=(128, 128, 128), high_actor_kwargs=dict(n_couplings=6, hidden=(128, 128, 128), noise_std=0.0727, context_encoder=(256, 256, 256)), low_actor_kwargs=dict(n_couplings=6, hidden=(128, 128, 128), noise_std=0.1044))
