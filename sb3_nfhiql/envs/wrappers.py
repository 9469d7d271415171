"""The goal-env wrappers: one Dict interface (``observation`` / ``achieved_goal`` / ``desired_goal``, float32) over
OGBench tasks and gymnasium-robotics mazes, with ``is_success``, termination on success and pinned evaluation tasks.

A pinned task is injected into EVERY reset, because SB3's VecEnvs auto-reset without ``options``.

Each wrapper has gymnasium-robotics' ``compute_reward(achieved_goal, desired_goal, info)``, vectorised over batches
of goals: SB3's ``check_env`` calls it on any env whose observation holds ``achieved_goal`` and ``desired_goal``, and
``HerReplayBuffer`` relabels rewards with it.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, SupportsFloat, Union

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from sb3_nfhiql.envs.goal_rewards import GoalSuccessRule, ogbench_success_rule

TaskSpec = Union[None, int, Sequence[int]]  # noqa: UP007 - a public runtime alias, kept as it was
# gymnasium-robotics mazes report success (and pay the sparse reward) within this distance of the goal.
_MAZE_SUCCESS_RADIUS = 0.45


class TaskSchedule:
    """The task ids to inject on successive resets: none, always the same one, or a cycle through a list.

    :param task_id: ``None`` (the env picks), an int, or a sequence of ints cycled through in order
    """

    def __init__(self, task_id: TaskSpec = None) -> None:
        if task_id is None:
            self.task_ids: tuple[int, ...] = ()
        elif isinstance(task_id, (int, np.integer)):
            self.task_ids = (int(task_id),)
        else:
            self.task_ids = tuple(int(t) for t in task_id)
            if not self.task_ids:
                raise ValueError("task_id: expected None, an int or a non-empty sequence of ints")
        self._next = 0

    def next(self) -> int | None:
        if not self.task_ids:
            return None
        task = self.task_ids[self._next % len(self.task_ids)]
        self._next += 1
        return task


class _GoalWrapperBase(gym.Wrapper):
    """Shared logic: float32 Dict observations, ``is_success``, termination on success, task injection."""

    def __init__(self, env: gym.Env, task_id: TaskSpec = None, terminate_on_success: bool = True) -> None:
        super().__init__(env)
        self.terminate_on_success = terminate_on_success
        self._schedule = TaskSchedule(task_id)
        self.cur_task_id: int | None = None

    def set_task(self, task_id: TaskSpec) -> None:
        """Change the task(s) injected on the following resets (usable through ``VecEnv.env_method``).

        :param task_id: ``None``, an int or a sequence of ints to cycle through
        """
        schedule = TaskSchedule(task_id)
        self._check_tasks(schedule.task_ids)
        self._schedule = schedule

    @property
    def num_tasks(self) -> int | None:
        """Number of fixed tasks (ids ``1..num_tasks``), None if unknown."""
        return None

    def _check_tasks(self, task_ids: Sequence[int]) -> None:
        n = self.num_tasks
        for t in task_ids:
            if n is not None and not 1 <= t <= n:
                raise ValueError(f"task_id {t}: expected a value in 1..{n}")

    @property
    def task_ids(self) -> tuple[int, ...]:
        return self._schedule.task_ids

    def _task_options(self, options: dict[str, Any] | None) -> tuple[dict[str, Any], int | None]:
        raise NotImplementedError

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[dict, dict]:
        if seed is not None:
            # OGBench draws its start / goal noise from the global numpy RNG, not from env.np_random:
            # without this an explicit seed would not make resets reproducible.
            np.random.seed(seed % 2**32)
        options, task = self._task_options(options)
        obs, info = self.env.reset(seed=seed, options=options or None)
        self.cur_task_id = task
        info["task_id"] = task
        return self._convert(obs, info, reset=True), info

    def step(self, action: Any) -> tuple[dict, SupportsFloat, bool, bool, dict]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        success = bool(info.get("success", False))
        info["is_success"] = success
        if success and self.terminate_on_success:
            terminated = True
        return self._convert(obs, info, reset=False), reward, bool(terminated), bool(truncated), info

    def _convert(self, obs: Any, info: dict, reset: bool) -> dict[str, np.ndarray]:
        raise NotImplementedError

    def compute_reward(self, achieved_goal: Any, desired_goal: Any, info: Any) -> float | np.ndarray:
        """The step reward for given goals, as gymnasium-robotics' GoalEnv defines it (HER relabels with it).

        :param achieved_goal: ``[goal_dim]`` or a batch ``[B, goal_dim]``
        :param desired_goal: same shape as ``achieved_goal``
        :param info: the step's info dict, or one per row (unused by the rules here)
        :return: a float for one pair of goals, ``float64 [B]`` for a batch
        """
        raise NotImplementedError


class OGBenchGoalEnv(_GoalWrapperBase):
    """OGBench env as a goal env: goals are full observations, the goal comes from ``info["goal"]`` at reset.

    A reset with an explicit ``seed`` also seeds numpy's global RNG, which OGBench uses for start and goal noise.
    The step reward and ``is_success`` are OGBench's own (from the simulator); :meth:`compute_reward` gives the same
    reward from goal vectors (:mod:`sb3_nfhiql.envs.goal_rewards`), with OGBench's default ``success_timing="post"``.

    :param env: an OGBench env (state-based), already time-limited
    :param task_id: evaluation task(s) 1..5 to inject on every reset; ``None`` lets OGBench pick at random
    :param terminate_on_success: end the episode when ``info["success"]`` is set
    """

    def __init__(self, env: gym.Env, task_id: TaskSpec = None, terminate_on_success: bool = True) -> None:
        super().__init__(env, task_id, terminate_on_success)
        base = env.observation_space
        if not isinstance(base, spaces.Box) or len(base.shape) != 1:
            raise ValueError(f"only state-based OGBench envs are supported, found observation space {base}")
        box = spaces.Box(-np.inf, np.inf, base.shape, np.float32)
        self.observation_space = spaces.Dict({"observation": box, "achieved_goal": box, "desired_goal": box})
        self._goal = np.zeros(base.shape, np.float32)
        self._check_tasks(self.task_ids)
        self._success_rule: GoalSuccessRule | None = None

    @property
    def num_tasks(self) -> int | None:
        return getattr(self.env.unwrapped, "num_tasks", None)

    @property
    def success_rule(self) -> GoalSuccessRule:
        """OGBench's success rule on goal vectors, built on first use: it reads the simulator's settings, and an
        OGBench env without a known rule should still step and reset."""
        if self._success_rule is None:
            goal_dim = int(self.observation_space["desired_goal"].shape[0])
            self._success_rule = ogbench_success_rule(self.env.unwrapped, goal_dim)
        return self._success_rule

    def compute_reward(self, achieved_goal: Any, desired_goal: Any, info: Any) -> float | np.ndarray:
        """OGBench's step reward for given goals: ``float(success)`` (``success - 1``, or the manipulation tasks'
        per-object count, in OGBench's single-task mode).

        :param achieved_goal: ``[goal_dim]`` or a batch ``[B, goal_dim]``
        :param desired_goal: same shape as ``achieved_goal``
        :param info: the step's info dict, or one per row (unused: success depends on the goals alone)
        :return: a float for one pair of goals, ``float64 [B]`` for a batch
        """
        reward = self.success_rule.reward(achieved_goal, desired_goal)
        return float(reward) if reward.ndim == 0 else reward

    def _task_options(self, options: dict[str, Any] | None) -> tuple[dict[str, Any], int | None]:
        options = dict(options or {})
        if "task_id" in options or "task_info" in options:
            return options, options.get("task_id")
        task = self._schedule.next()
        if task is not None:
            options["task_id"] = task
        return options, task

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[dict, dict]:
        obs, info = super().reset(seed=seed, options=options)
        # OGBench picks the task itself when none is given: report the one it chose.
        if info["task_id"] is None:
            info["task_id"] = self.cur_task_id = getattr(self.env.unwrapped, "cur_task_id", None)
        return obs, info

    def _convert(self, obs: Any, info: dict, reset: bool) -> dict[str, np.ndarray]:
        if reset:
            self._goal = np.asarray(info["goal"], dtype=np.float32).copy()
        ob = np.asarray(obs, dtype=np.float32)
        return {"observation": ob, "achieved_goal": ob.copy(), "desired_goal": self._goal.copy()}


def robotics_maze_tasks(maze_map: Sequence[Sequence[Any]], n_tasks: int = 5, seed: int = 0) -> list[tuple]:
    """Fixed evaluation tasks ``(reset_cell, goal_cell)`` for a gymnasium-robotics maze, which has none of its own.

    Pairs of free cells at least half the maze's largest shortest-path distance apart, drawn with ``seed``: long
    enough to be a real navigation task, and the same for every run on the same map.

    :param maze_map: the maze's map (1 = wall; anything else is free)
    :param n_tasks: number of tasks
    :param seed: seed of the draw
    """
    from sb3_nfhiql.envs.maze_oracle import bfs_distances

    grid = np.array([[1 if c == 1 else 0 for c in row] for row in maze_map], dtype=np.int64)
    free = [tuple(int(v) for v in c) for c in np.argwhere(grid == 0)]
    pairs, dists = [], []
    for g in free:
        dist = bfs_distances(grid, g)
        for s in free:
            if dist[s] > 0:
                pairs.append((s, g))
                dists.append(dist[s])
    dists_arr = np.array(dists)
    candidates = [p for p, d in zip(pairs, dists_arr) if d >= max(1, int(np.ceil(0.5 * dists_arr.max())))]
    rng = np.random.default_rng(seed)
    idx = rng.choice(len(candidates), size=n_tasks, replace=len(candidates) < n_tasks)
    return [candidates[i] for i in idx]


class RoboticsMazeGoalEnv(_GoalWrapperBase):
    """gymnasium-robotics maze as a goal env: float32 observations, ``is_success``, fixed tasks by id.

    Task ``i`` (1-based) is the ``i``-th pair of :func:`robotics_maze_tasks`, passed as the env's own
    ``options=dict(reset_cell=..., goal_cell=...)``; the reset and goal positions keep the env's position noise.
    The step reward is the maze's own ``compute_reward`` on the float32 goals this wrapper returns, so that
    :meth:`compute_reward` on those goals gives it exactly (the maze computes it on float64 goals, which a dense
    reward ``exp(-distance)`` would keep apart in its last bits).

    :param env: a gymnasium-robotics maze env
    :param task_id: task(s) to inject on every reset; ``None`` keeps the env's random start and goal
    :param terminate_on_success: end the episode when ``info["success"]`` is set
    :param num_tasks: number of fixed tasks available
    """

    def __init__(
        self, env: gym.Env, task_id: TaskSpec = None, terminate_on_success: bool = True, num_tasks: int = 5
    ) -> None:
        super().__init__(env, task_id, terminate_on_success)
        self.observation_space = spaces.Dict(
            {k: spaces.Box(-np.inf, np.inf, s.shape, np.float32) for k, s in env.observation_space.spaces.items()}
        )
        self.tasks = robotics_maze_tasks(env.unwrapped.maze.maze_map, n_tasks=num_tasks)
        self._num_tasks = num_tasks
        self._check_tasks(self.task_ids)

    @property
    def num_tasks(self) -> int | None:
        return self._num_tasks

    def _task_options(self, options: dict[str, Any] | None) -> tuple[dict[str, Any], int | None]:
        options = dict(options or {})
        if "goal_cell" in options or "reset_cell" in options:
            return options, None
        task = self._schedule.next()
        if task is not None:
            reset_cell, goal_cell = self.tasks[task - 1]
            options.update(reset_cell=np.array(reset_cell), goal_cell=np.array(goal_cell))
        return options, task

    def _convert(self, obs: Any, info: dict, reset: bool) -> dict[str, np.ndarray]:
        return {k: np.asarray(v, dtype=np.float32) for k, v in obs.items()}

    def step(self, action: Any) -> tuple[dict, SupportsFloat, bool, bool, dict]:
        obs, _, terminated, truncated, info = super().step(action)
        reward = self.compute_reward(obs["achieved_goal"], obs["desired_goal"], info)
        return obs, reward, terminated, truncated, info

    def compute_reward(self, achieved_goal: Any, desired_goal: Any, info: Any) -> float | np.ndarray:
        """The maze's own reward for given goals (sparse: 1 within 0.45 of the goal, else 0; dense:
        ``exp(-distance)``); a maze without ``compute_reward`` gets the sparse rule, the one it reports as success.

        :param achieved_goal: ``[2]`` or a batch ``[B, 2]``
        :param desired_goal: same shape as ``achieved_goal``
        :param info: the step's info dict, or one per row
        :return: a float for one pair of goals, ``float64 [B]`` for a batch
        """
        achieved, desired = np.asarray(achieved_goal), np.asarray(desired_goal)
        maze_reward = getattr(self.env.unwrapped, "compute_reward", None)
        if maze_reward is not None:
            reward = np.asarray(maze_reward(achieved, desired, info), dtype=np.float64)
        else:
            distance = np.linalg.norm(achieved.astype(np.float64) - desired.astype(np.float64), axis=-1)
            reward = (distance <= _MAZE_SUCCESS_RADIUS).astype(np.float64)
        return float(reward) if reward.ndim == 0 else reward
