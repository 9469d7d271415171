"""Where a trained model's episodes of one task end, and which subgoals the high level proposes at the start.

    python benchmarks/experiments/trace_task.py ALGO MODEL.zip [TASK=3] [EPISODES=10]

Prints, per episode, success and the final xy (pointmaze-medium, env seed 1000 + 1000 * TASK as the evaluation
uses), then the start cell's subgoal proposals: the ``deterministic`` one and 8 samples, each as the observation
in the dataset whose ``phi(s, .)`` is nearest (the subgoal lives in the goal representation).
"""
import sys

import numpy as np
import torch as th

from sb3_nfhiql.algos import get_algo
from sb3_nfhiql.datasets import builtin_dataset_path, load_dataset
from sb3_nfhiql.envs import make_goal_env

th.set_num_threads(1)
algo, path = sys.argv[1], sys.argv[2]
task = int(sys.argv[3]) if len(sys.argv) > 3 else 3
episodes = int(sys.argv[4]) if len(sys.argv) > 4 else 10
model = get_algo(algo).load(path, device="cpu")
env = make_goal_env("pointmaze-medium-navigate-v0", task_id=task)
start = None
for ep in range(episodes):
    obs, _ = env.reset(seed=1000 + 1000 * task + ep)
    start = obs if start is None else start
    state, first, done, success = None, np.array([True]), False, False
    while not done:
        action, state = model.predict({k: v[None] for k, v in obs.items()}, state=state, episode_start=first,
                                      deterministic=True)
        first = np.array([False])
        obs, _, terminated, truncated, info = env.step(action[0])
        done, success = terminated or truncated, bool(info.get("is_success", False))
    print(f"episode {ep}: success {success}, final xy {np.round(obs['observation'][:2], 2)}, "
          f"goal {np.round(obs['desired_goal'][:2], 2)}")

policy = model.policy
if hasattr(policy, "high_actor") and policy.subgoal_space == "rep":
    data = load_dataset(builtin_dataset_path("pointmaze-medium-navigate-v0"), seed=0)
    rows = np.unique(np.round(data.achieved_goals[::20], 1), axis=0)
    s = th.as_tensor(start["observation"][None], dtype=th.float32)
    g = th.as_tensor(start["desired_goal"][None], dtype=th.float32)
    with th.no_grad():
        targets = policy.goal_rep(policy.scale_obs(s).expand(len(rows), -1),
                                  policy.scale_goal(th.as_tensor(rows, dtype=th.float32)))
        proposals = {"deterministic": policy.propose_subgoal(s, g, True)}
        proposals.update({f"sample {i}": policy.propose_subgoal(s, g, False) for i in range(8)})
    print("start", np.round(start["observation"][:2], 2), "goal", np.round(start["desired_goal"][:2], 2))
    for name, z in proposals.items():
        print(f"{name}: subgoal ~ {rows[th.cdist(z, targets).argmin().item()]}")
