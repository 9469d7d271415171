"""What a trained maze agent does, as a picture: each task's episodes over the maze map (walls, start, goal, the
path, success) and the subgoals its high level proposed. Behind ``sb3-nfhiql plot-rollouts``.

The episodes are the ones ``enjoy --n-eval-envs 1`` evaluates with the same ``--seed`` and ``--eval-episodes``:
task ``k``-th in order starts from a reset seeded ``seed + 1000 * k``, its later episodes continue that env's random
stream, and actions come from the same ``predict`` (deterministic unless asked otherwise), so the success drawn is
the success ``enjoy`` reports.

A subgoal is drawn where it points. A ``"state"`` subgoal is a standardised goal and is mapped back exactly; a
``"rep"`` subgoal lives in the value's goal representation ``phi(s, g)``, so it is drawn at the candidate goal
``c`` whose ``phi(s, c)`` is nearest to it (``s`` the state it was proposed in). For a 2-D goal the candidates are
a grid over the maze's free cells (a quarter of a cell apart), else the goals the episodes visited.
"""

from __future__ import annotations

import json
import os
import pathlib
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from sb3_nfhiql.common.export.runtime import acting_policy
from sb3_nfhiql.envs.maze_oracle import MazeOracle


@dataclass
class Rollout:
    """One episode: positions ``[T + 1, 2]`` (reset included), start and goal xy, success, and each subgoal as
    ``(step, xy where it was proposed, xy it points at)``."""

    task: int
    positions: np.ndarray
    goal: np.ndarray
    success: bool
    subgoals: list[tuple[int, np.ndarray, np.ndarray]] = field(default_factory=list)

    @property
    def start(self) -> np.ndarray:
        return self.positions[0]


def maze_of(env: Any, env_id: str) -> MazeOracle:
    """The map and cell geometry of a maze env (OGBench locomaze or gymnasium-robotics); a ValueError otherwise."""
    unwrapped = env.unwrapped
    if hasattr(unwrapped, "maze_map") and hasattr(unwrapped, "_maze_unit"):
        return MazeOracle.from_ogbench_env(env)
    if hasattr(unwrapped, "maze") and hasattr(unwrapped.maze, "maze_map"):
        return MazeOracle.from_robotics_env(env)
    raise ValueError(f"--env: expected a maze env (pointmaze, antmaze, humanoidmaze, PointMaze_*, AntMaze_*) to draw "
                     f"on its map, found {env_id!r}")


def free_cell_grid(maze: MazeOracle, per_cell: int = 4) -> np.ndarray:
    """Points ``[n, 2]`` over every free cell, ``per_cell`` x ``per_cell`` of them."""
    offsets = (np.arange(per_cell) + 0.5) / per_cell - 0.5
    du, dv = np.meshgrid(offsets, offsets)
    local = np.stack([du.ravel(), dv.ravel()], axis=1) * maze.unit
    centres = maze.cell_center(np.asarray(maze.free_cells))
    return (centres[:, None, :] + local[None]).reshape(-1, 2).astype(np.float32)


class SubgoalDecoder:
    """Subgoal -> the xy it points at, for a hierarchical policy (None for a flat one: nothing to draw)."""

    def __init__(self, policy: Any, candidates: np.ndarray | None) -> None:
        self.policy, self.candidates = policy, candidates
        self.space = getattr(policy, "subgoal_space", None) if hasattr(policy, "propose_subgoal") else None

    def __call__(self, obs: np.ndarray, subgoal: np.ndarray, visited: np.ndarray) -> np.ndarray | None:
        import torch as th

        p = self.policy
        if self.space == "state":
            return (subgoal * p.subgoal_std.cpu().numpy() + p.subgoal_mean.cpu().numpy())[:2]
        if self.space != "rep":
            return None
        goals = self.candidates if self.candidates is not None else visited
        with th.no_grad():
            s = p.scale_obs(th.as_tensor(obs[None], dtype=th.float32, device=p.device))
            c = p.scale_goal(th.as_tensor(goals, dtype=th.float32, device=p.device))
            reps = p.goal_rep(s.expand(len(goals), -1), c)
            z = th.as_tensor(subgoal[None], dtype=reps.dtype, device=p.device)
            nearest = int(th.cdist(z, reps).argmin())
        return np.asarray(goals[nearest][:2], np.float64)


def record_rollouts(
    model: Any,
    env_id: str,
    task_ids: Sequence[int] = (1, 2, 3, 4, 5),
    episodes_per_task: int = 1,
    deterministic: bool = True,
    seed: int = 0,
    env_kwargs: dict[str, Any] | None = None,
    subgoal_every: int = 1,
) -> tuple[list[Rollout], MazeOracle]:
    """Run ``episodes_per_task`` episodes of each task on one env and record them (see the module docstring).

    :param model: a trained algorithm, or anything with SB3's ``predict`` (subgoals are drawn for a ``policy``
        attribute that plans them)
    :param env_id: a maze goal env id
    :param task_ids: the tasks, in order
    :param episodes_per_task: episodes per task
    :param deterministic: passed to ``predict``
    :param seed: the seed of each task's first reset is ``seed + 1000 * k``
    :param env_kwargs: passed to :func:`~sb3_nfhiql.envs.make_goal_env`
    :param subgoal_every: keep a planned subgoal only when at least this many steps passed since the last kept one
        (a policy that re-plans every step would otherwise draw one per step)
    :return: the rollouts, task by task, and the maze they ran in
    """
    from sb3_nfhiql.envs import make_goal_env

    if episodes_per_task < 1:
        raise ValueError(f"--eval-episodes: expected an integer >= 1, found {episodes_per_task}")
    task_ids = [int(t) for t in task_ids]
    env = make_goal_env(env_id, task_id=task_ids[0], **(env_kwargs or {}))
    try:
        maze = maze_of(env, env_id)
        goal_dim = env.observation_space["desired_goal"].shape[0]
        policy = acting_policy(model) if hasattr(model, "policy") else None
        decode = SubgoalDecoder(policy, free_cell_grid(maze) if goal_dim == 2 else None)
        rollouts = []
        for k, task in enumerate(task_ids):
            env.set_task(task)
            for episode in range(episodes_per_task):
                reset_seed = seed + 1000 * k if episode == 0 else None
                rollouts.append(_episode(model, env, task, reset_seed, deterministic, decode, subgoal_every))
    finally:
        env.close()
    return rollouts, maze


def _episode(model: Any, env: Any, task: int, seed: int | None, deterministic: bool, decode: SubgoalDecoder,
             subgoal_every: int) -> Rollout:
    obs, _ = env.reset(seed=seed)
    positions, visited, proposals = [obs["observation"][:2].copy()], [obs["achieved_goal"].copy()], []
    state, start, done, success = None, np.array([True]), False, False
    while not done:
        batch = {key: value[None] for key, value in obs.items()}
        action, state = model.predict(batch, state=state, episode_start=start, deterministic=deterministic)
        step = len(positions) - 1
        planned = isinstance(state, tuple) and len(state) == 3 and int(state[1][0]) == 1  # planned this step
        if planned and (not proposals or step - proposals[-1][0] >= subgoal_every):
            proposals.append((step, obs["observation"].copy(), np.asarray(state[0][0])))
        start = np.array([False])
        obs, _, terminated, truncated, info = env.step(action[0])
        positions.append(obs["observation"][:2].copy())
        visited.append(obs["achieved_goal"].copy())
        done, success = bool(terminated or truncated), bool(info.get("is_success", False))
    subgoals = []
    for step, at, z in proposals:
        xy = decode(at, z, np.asarray(visited, np.float32))
        if xy is not None:
            subgoals.append((step, at[:2].astype(np.float64), xy))
    return Rollout(task, np.asarray(positions, np.float64), np.asarray(obs["desired_goal"][:2], np.float64), success,
                   subgoals)


def draw_rollouts(
    rollouts: Sequence[Rollout], maze: MazeOracle, output: str | os.PathLike, title: str | None = None
) -> pathlib.Path:
    """One panel per task: walls, each episode's path (green: success, red: failure) from its start (circle) to
    its goal (star), and the subgoals (dots, a thin line from where each was proposed). Written as a PNG whose
    ``Description`` text chunk holds what was drawn, per task, as JSON (episodes, reached, steps, subgoals).

    :return: the file written
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    tasks = list(dict.fromkeys(r.task for r in rollouts))
    fig, axes = plt.subplots(1, len(tasks), figsize=(3.2 * len(tasks), 3.6), squeeze=False)
    h, w = maze.grid.shape
    corners = maze.cell_center(np.array([[0, 0], [h - 1, w - 1]]))
    lo, hi = corners.min(0) - maze.unit / 2, corners.max(0) + maze.unit / 2
    for ax, task in zip(axes[0], tasks):
        for i, j in np.argwhere(maze.grid == 1):
            x, y = maze.cell_center(np.array([i, j]))
            ax.add_patch(Rectangle((x - maze.unit / 2, y - maze.unit / 2), maze.unit, maze.unit, color="0.35", lw=0))
        episodes = [r for r in rollouts if r.task == task]
        for r in episodes:
            colour = "tab:green" if r.success else "tab:red"
            ax.plot(r.positions[:, 0], r.positions[:, 1], color=colour, lw=1.5, alpha=0.9, zorder=3)
            for _, at, xy in r.subgoals:
                ax.plot([at[0], xy[0]], [at[1], xy[1]], color="tab:blue", lw=0.6, alpha=0.4, zorder=2)
                ax.plot(*xy, "o", color="tab:blue", ms=3, alpha=0.8, zorder=2)
            ax.plot(*r.start, "o", color="black", ms=6, mfc="white", zorder=4)
            ax.plot(*r.goal, "*", color="gold", ms=13, mec="black", zorder=4)
        wins = sum(r.success for r in episodes)
        ax.set_title(f"task {task}: {wins}/{len(episodes)} reached")
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_aspect("equal")
        ax.set_xticks([])
        ax.set_yticks([])
    if title:
        fig.suptitle(title)
    drawn = {str(task): {"episodes": sum(r.task == task for r in rollouts),
                         "reached": sum(r.success for r in rollouts if r.task == task),
                         "steps": [len(r.positions) - 1 for r in rollouts if r.task == task],
                         "subgoals": [len(r.subgoals) for r in rollouts if r.task == task]} for task in tasks}
    fig.tight_layout()
    output = pathlib.Path(output)
    output.parent.mkdir(parents=True, exist_ok=True)
    tmp = output.with_name(output.name + ".tmp.png")
    try:
        fig.savefig(tmp, dpi=110, metadata={"Title": title or "rollouts", "Description": json.dumps(drawn)})
        os.replace(tmp, output)
    finally:
        plt.close(fig)
        tmp.unlink(missing_ok=True)
    return output


def plot_rollouts(args: Any) -> pathlib.Path:
    """``sb3-nfhiql plot-rollouts``: load the model as ``enjoy`` does, record its episodes, draw them.

    :param args: the parsed ``plot-rollouts`` arguments
    :return: the PNG written
    """
    from sb3_nfhiql.cli_checks import DEFAULT_ENV, _check_int
    from sb3_nfhiql.runs import check_model_source, load_run_model

    check_model_source(args)
    _check_int("--subgoal-every", args.subgoal_every, 1)
    if args.n_eval_envs not in (None, 1):
        raise ValueError(f"--n-eval-envs: plot-rollouts runs one env per task, expected 1 or nothing, found "
                         f"{args.n_eval_envs}")
    if not str(args.output).lower().endswith(".png"):
        raise ValueError(f"--output: expected a .png file name, found {args.output!r}")
    env_id = args.env or DEFAULT_ENV
    model, path, env_kwargs = load_run_model(args, env_id)
    episodes = args.eval_episodes if args.eval_episodes is not None else 3
    rollouts, maze = record_rollouts(model, env_id, args.tasks, episodes, not args.stochastic, args.seed, env_kwargs,
                                     subgoal_every=args.subgoal_every)
    reached = sum(r.success for r in rollouts)
    print(f"{path}: {reached}/{len(rollouts)} episodes reached their goal")
    return draw_rollouts(rollouts, maze, args.output, args.title or f"{args.algo} on {env_id}: {path}")
