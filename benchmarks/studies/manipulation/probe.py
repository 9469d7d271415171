"""What a trained NF-HIQL does on cube-single: how well each level fits the data, and what it does in the env.

    python benchmarks/studies/manipulation/probe.py MODEL.zip [--task 1] [--seed 5] [--rows 4096] [--episodes 4]

Offline (a relabelled batch of the training sampler's kind, seed 1): the high level's deterministic subgoal
against the true target ``s_{t+k}`` (mean squared error in the subgoal space, beside "propose the current state"
and the target's variance), and the low level's deterministic action, given the true subgoal, the proposed one
or the current state, against the dataset's action. In the env (one episode of one evaluation task, deterministic
actions as in the evaluations): every 20 steps, the action's size, how far the proposed subgoal is from the
current state and whether the state moved since the last line, so that an agent that stalls shows. Then the
success on the 5 tasks (``--episodes`` each, env seeds 0, 1, ...) with each of the high level's ways to choose a
subgoal (the low level's deterministic action kept): its ``u = 0`` push ("zero"), the densest of fixed base points
("mode"), the densest of 16 samples ("best_of_n"), one sample at temperature 1 ("sample") and the mean of 16
samples ("mean", what a Gaussian head's mean estimates).
"""

from __future__ import annotations

import argparse
import functools

import numpy as np
import torch as th

from sb3_nfhiql import NFHIQL
from sb3_nfhiql.common.data.buffers import HierarchicalRelabelSampler
from sb3_nfhiql.common.nn.networks import length_normalize
from sb3_nfhiql.datasets import load_dataset
from sb3_nfhiql.envs.goal_env import make_goal_env

ENV = "cube-single-play-v0"


def subgoal_of(p, obs: th.Tensor, goal: th.Tensor) -> th.Tensor:
    """``goal`` as the subgoal the low level sees from ``obs``: phi(s, g), or the standardised goal view."""
    if p.subgoal_space == "state":
        return p.state_subgoal(goal)
    return p.goal_rep(p.scale_obs(obs), p.scale_goal(goal))


@functools.cache
def task_env(task: int):
    """One env per evaluation task, shared by the trace and the success table: building one takes seconds."""
    return make_goal_env(ENV, task_id=task)


@th.no_grad()
def offline_fit(model: NFHIQL, rows: int) -> list[str]:
    p = model.policy
    b = HierarchicalRelabelSampler(load_dataset(ENV), model.sampling, seed=1).sample(rows)
    target = subgoal_of(p, b.observations, b.high_actor_targets)
    here = subgoal_of(p, b.observations, b.observations)
    proposed = p.propose_subgoal(b.observations, b.actor_goals, True)
    mse = lambda x, y: (x - y).square().mean().item()  # noqa: E731
    lines = [f"high level ({p.subgoal_space} subgoals, k = {model.sampling.subgoal_steps}): "
             f"mse {mse(proposed, target):.3f}, proposing the current state {mse(here, target):.3f}, "
             f"target variance {target.var(0).mean().item():.3f}"]
    low_true = subgoal_of(p, b.observations, b.low_actor_goals)
    acts = {name: p.act(b.observations, z, True) for name, z in
            [("the true subgoal", low_true), ("the proposed one", proposed), ("the current state", here)]}
    lines.append("low level: action mse " + ", ".join(f"given {n} {mse(a, b.actions):.3f}" for n, a in acts.items())
                 + f"; action variance {b.actions.var(0).mean().item():.3f}")
    return lines


@th.no_grad()
def rollout(model: NFHIQL, task: int, seed: int) -> list[str]:
    p = model.policy
    obs, _ = task_env(task).reset(seed=seed)
    goal = th.as_tensor(obs["desired_goal"][None], dtype=th.float32)
    lines, last, success = [], None, False
    for t in range(1000):
        o = th.as_tensor(obs["observation"][None], dtype=th.float32)
        z = p.propose_subgoal(o, goal, True)
        action = p.act(o, z, True)[0].numpy()
        if t % 20 == 0:
            here = subgoal_of(p, o, o)
            moved = "-" if last is None else f"{np.abs(obs['observation'] - last).max():.3f}"
            lines.append(f"step {t:3d}: |a| {np.linalg.norm(action):.2f}, |subgoal - here| "
                         f"{(z - here).norm().item():.2f}, state moved (max over dims, 20 steps) {moved}")
            last = obs["observation"].copy()
        obs, _, terminated, truncated, info = task_env(task).step(action)
        success = bool(info.get("is_success", False))
        if terminated or truncated:
            break
    lines.append(f"task {task}, seed {seed}: {'success' if success else 'no success'} after {t + 1} steps")
    return lines


@th.no_grad()
def success_by_strategy(model: NFHIQL, episodes: int) -> list[str]:
    head = model.policy.high_actor
    saved = head.deterministic_strategy, head.deterministic_temperature
    lines = []
    for name, strategy in [("zero", "zero"), ("mode", "mode"), ("best_of_n", "best_of_n"), ("sample", "temperature"),
                           ("mean", None)]:
        head.deterministic_strategy, head.deterministic_temperature = strategy or "zero", 1.0
        propose = mean_subgoal if strategy is None else lambda p, o, g: p.propose_subgoal(o, g, True)
        per_task = [np.mean([episode(model, task, seed, propose) for seed in range(episodes)])
                    for task in range(1, 6)]
        lines.append(f"high level {name:9s}: success {100 * np.mean(per_task):3.0f}% "
                     f"(per task {' / '.join(f'{100 * s:.0f}' for s in per_task)}, {episodes} episodes each)")
    head.deterministic_strategy, head.deterministic_temperature = saved
    return lines


def mean_subgoal(p, obs: th.Tensor, goal: th.Tensor, n: int = 16) -> th.Tensor:
    """The mean of ``n`` samples of the high level (what a Gaussian head's mean estimates), on the sphere for phi."""
    context = p.high_context(p.scale_obs(obs), p.scale_goal(goal))
    z = p.high_actor.sample(context.repeat(n, 1)).view(n, len(obs), -1).mean(0)
    return z if p.subgoal_space == "state" else length_normalize(z)


def episode(model: NFHIQL, task: int, seed: int, propose) -> bool:
    p = model.policy
    env = task_env(task)
    obs, _ = env.reset(seed=seed)
    goal = th.as_tensor(obs["desired_goal"][None], dtype=th.float32)
    while True:
        o = th.as_tensor(obs["observation"][None], dtype=th.float32)
        obs, _, terminated, truncated, info = env.step(p.act(o, propose(p, o, goal), True)[0].numpy())
        if terminated or truncated:
            return bool(info.get("is_success", False))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("model", help="an NF-HIQL zip trained on cube-single-play-v0 (heads.py run writes them)")
    parser.add_argument("--task", type=int, default=1, help="evaluation task, 1-5 (default: 1)")
    parser.add_argument("--seed", type=int, default=5, help="env seed of the episode (default: 5)")
    parser.add_argument("--rows", type=int, default=4096, help="rows of the offline batch (default: 4096)")
    parser.add_argument("--episodes", type=int, default=4,
                        help="episodes per task and strategy of the success table; 0 skips it (default: 4)")
    args = parser.parse_args()
    if not 1 <= args.task <= 5:
        parser.error(f"--task: expected 1-5, found {args.task}")
    if args.episodes < 0:
        parser.error(f"--episodes: expected >= 0, found {args.episodes}")
    th.set_num_threads(1)
    model = NFHIQL.load(args.model, device="cpu")
    model.policy.set_training_mode(False)
    print("\n".join(offline_fit(model, args.rows) + rollout(model, args.task, args.seed)), flush=True)
    if args.episodes:
        print("\n".join(success_by_strategy(model, args.episodes)))


if __name__ == "__main__":
    main()
