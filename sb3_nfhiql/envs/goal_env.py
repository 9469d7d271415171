"""Goal-conditioned environments with one interface: OGBench tasks and gymnasium-robotics mazes.

Every env made here has a ``Dict`` observation space ``{"observation", "achieved_goal", "desired_goal"}`` (float32),
reports ``info["is_success"]`` on each step, ends the episode on success and truncates at the evaluation protocol's
time limit. A fixed evaluation task can be pinned with ``task_id``: it is injected into EVERY reset, because SB3's
VecEnvs auto-reset without ``options`` (SPEC 7).

Ids accepted by :func:`make_goal_env`:

- OGBench dataset names (``pointmaze-medium-navigate-v0``, ``cube-single-play-v0``, ``scene-play-v0``, ...), mapped
  to OGBench's registered env id the way ``ogbench.make_env_and_datasets`` does (``pointmaze-medium-v0``);
- plain OGBench env ids (``antmaze-large-v0``);
- gymnasium-robotics mazes (``PointMaze_Medium-v3``, ``AntMaze_UMaze-v4``), made with ``continuing_task=False``;
- any of the above prefixed with this package's gymnasium namespace, ``sb3_nfhiql/`` (see below).

Importing :mod:`sb3_nfhiql.envs` registers ``sb3_nfhiql/<id>`` for these ids in gymnasium's registry, so that
``gym.make("sb3_nfhiql/pointmaze-medium-navigate-v0", task_id=1)`` and rl-zoo3
(``--gym-packages sb3_nfhiql.envs --env sb3_nfhiql/pointmaze-medium-navigate-v0``) build the same env. Through
``gym.make``, pass ``time_limit=...`` (not ``max_episode_steps``, which gymnasium consumes itself and can only shorten
episodes) to change the time limit.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from typing import Any, Optional, SupportsFloat, Union

import gymnasium as gym
import numpy as np
from gymnasium import spaces

NAMESPACE = "sb3_nfhiql"

# Evaluation time limits of OGBench's state-based envs (SPEC 3; equal to OGBench's own registrations).
GOAL_ENV_TIME_LIMITS: dict[str, int] = {
    **{f"pointmaze-{m}-v0": 1000 for m in ("medium", "large", "giant", "teleport")},
    **{f"antmaze-{m}-v0": 1000 for m in ("medium", "large", "giant", "teleport")},
    "humanoidmaze-medium-v0": 2000,
    "humanoidmaze-large-v0": 2000,
    "humanoidmaze-teleport-v0": 2000,
    "humanoidmaze-giant-v0": 4000,
    "antsoccer-arena-v0": 1000,
    "antsoccer-medium-v0": 1000,
    "cube-single-v0": 200,
    "cube-double-v0": 500,
    "cube-triple-v0": 1000,
    "cube-quadruple-v0": 1000,
    "cube-octuple-v0": 1500,
    "scene-v0": 750,
    "puzzle-3x3-v0": 500,
    "puzzle-4x4-v0": 500,
    "puzzle-4x5-v0": 1000,
    "puzzle-4x6-v0": 1000,
}

# Dataset types OGBench publishes per env family (used to register the dataset-style names).
OGBENCH_DATASET_TYPES: dict[str, tuple[str, ...]] = {
    "pointmaze": ("navigate", "stitch"),
    "antmaze": ("navigate", "stitch", "explore"),
    "humanoidmaze": ("navigate", "stitch"),
    "antsoccer": ("navigate", "stitch"),
    "cube": ("play", "noisy"),
    "scene": ("play", "noisy"),
    "puzzle": ("play", "noisy"),
}

_ROBOTICS_MAZES = (
    "UMaze",
    "Open",
    "Open_Diverse_G",
    "Open_Diverse_GR",
    "Medium",
    "Medium_Diverse_G",
    "Medium_Diverse_GR",
    "Large",
    "Large_Diverse_G",
    "Large_Diverse_GR",
)
ROBOTICS_MAZE_IDS: tuple[str, ...] = tuple(
    [f"PointMaze_{m}{d}-v3" for m in _ROBOTICS_MAZES for d in ("", "Dense")]
    + [f"AntMaze_{m}{d}-v{v}" for v in (4, 5) for m in _ROBOTICS_MAZES for d in ("", "Dense")]
)

TaskSpec = Union[None, int, Sequence[int]]


def _strip_namespace(env_id: str) -> str:
    prefix = NAMESPACE + "/"
    return env_id[len(prefix) :] if env_id.startswith(prefix) else env_id


def _import_ogbench() -> None:
    import ogbench  # noqa: F401  (registers OGBench's ids)


def _import_robotics() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        import gymnasium_robotics

    gym.register_envs(gymnasium_robotics)


def _entry_point(env_id: str) -> str:
    try:
        return str(gym.spec(env_id).entry_point)
    except gym.error.Error:
        return ""


def dataset_name_to_env_id(name: str) -> str:
    """OGBench's registered env id for a dataset name (``pointmaze-medium-navigate-v0`` -> ``pointmaze-medium-v0``).

    Plain env ids are returned unchanged. Follows ``ogbench.make_env_and_datasets``: the dataset type (the token
    before the version) is removed; ``singletask`` names keep their task suffix, ``oraclerep`` names drop the word.

    :param name: dataset name or env id, optionally prefixed with ``sb3_nfhiql/``
    :return: a gymnasium id registered by OGBench
    """
    _import_ogbench()
    name = _strip_namespace(name)
    # Our own registrations (rl-zoo aliases of dataset names) point back here, not to OGBench.
    if name in gym.registry and "sb3_nfhiql" not in _entry_point(name):
        return name
    splits = name.split("-")
    if "singletask" in splits:
        pos = splits.index("singletask")
        env_id = "-".join(splits[: pos - 1] + splits[pos:])
    elif "oraclerep" in splits:
        env_id = "-".join(splits[:-3] + splits[-1:])
    else:
        env_id = "-".join(splits[:-2] + splits[-1:])
    if len(splits) < 3 or env_id not in gym.registry:
        raise ValueError(f"{name!r} is neither an OGBench env id nor an OGBench dataset name (tried {env_id!r})")
    return env_id


def is_ogbench_id(env_id: str) -> bool:
    """Whether ``env_id`` names an OGBench env or dataset."""
    try:
        return "ogbench" in _entry_point(dataset_name_to_env_id(env_id))
    except ValueError:
        return False


def is_robotics_maze_id(env_id: str) -> bool:
    """Whether ``env_id`` names a gymnasium-robotics maze (PointMaze / AntMaze)."""
    env_id = _strip_namespace(env_id)
    if not (env_id.startswith("PointMaze_") or env_id.startswith("AntMaze_")):
        return False
    _import_robotics()
    return "gymnasium_robotics" in _entry_point(env_id)


def goal_env_time_limit(env_id: str) -> Optional[int]:
    """The default time limit :func:`make_goal_env` applies to ``env_id`` (None: the env's registered one)."""
    env_id = _strip_namespace(env_id)
    if is_ogbench_id(env_id):
        og_id = dataset_name_to_env_id(env_id)
        return GOAL_ENV_TIME_LIMITS.get(og_id) or gym.spec(og_id).max_episode_steps
    if is_robotics_maze_id(env_id):
        return gym.spec(env_id).max_episode_steps
    return None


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

    def next(self) -> Optional[int]:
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
        self.cur_task_id: Optional[int] = None

    def set_task(self, task_id: TaskSpec) -> None:
        """Change the task(s) injected on the following resets (usable through ``VecEnv.env_method``).

        :param task_id: ``None``, an int or a sequence of ints to cycle through
        """
        schedule = TaskSchedule(task_id)
        self._check_tasks(schedule.task_ids)
        self._schedule = schedule

    @property
    def num_tasks(self) -> Optional[int]:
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

    def _task_options(self, options: Optional[dict[str, Any]]) -> tuple[dict[str, Any], Optional[int]]:
        raise NotImplementedError

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict[str, Any]] = None) -> tuple[dict, dict]:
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


class OGBenchGoalEnv(_GoalWrapperBase):
    """OGBench env as a goal env: goals are full observations, the goal comes from ``info["goal"]`` at reset.

    A reset with an explicit ``seed`` also seeds numpy's global RNG, which OGBench uses for start and goal noise.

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

    @property
    def num_tasks(self) -> Optional[int]:
        return getattr(self.env.unwrapped, "num_tasks", None)

    def _task_options(self, options: Optional[dict[str, Any]]) -> tuple[dict[str, Any], Optional[int]]:
        options = dict(options or {})
        if "task_id" in options or "task_info" in options:
            return options, options.get("task_id")
        task = self._schedule.next()
        if task is not None:
            options["task_id"] = task
        return options, task

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict[str, Any]] = None) -> tuple[dict, dict]:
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
    def num_tasks(self) -> Optional[int]:
        return self._num_tasks

    def _task_options(self, options: Optional[dict[str, Any]]) -> tuple[dict[str, Any], Optional[int]]:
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


def make_goal_env(
    env_id: str,
    task_id: TaskSpec = None,
    max_episode_steps: Optional[int] = None,
    terminate_on_success: bool = True,
    **kwargs: Any,
) -> gym.Env:
    """Make a goal env with a Dict observation space (see the module docstring for the accepted ids).

    :param env_id: OGBench dataset name or env id, or gymnasium-robotics maze id (optionally ``sb3_nfhiql/``-prefixed)
    :param task_id: evaluation task id(s) injected on every reset: ``None`` (env's choice), an int or a sequence
        cycled through
    :param max_episode_steps: time limit; default :data:`GOAL_ENV_TIME_LIMITS` for OGBench, the registered one for
        gymnasium-robotics
    :param terminate_on_success: end episodes on success (OGBench already does by default)
    :param kwargs: passed to the underlying env's constructor (``terminate_at_goal``, ``render_mode``, ...).
        gymnasium-robotics mazes default to ``continuing_task=False``.
    :return: the wrapped env
    """
    env_id = _strip_namespace(env_id)
    if is_ogbench_id(env_id):
        og_id = dataset_name_to_env_id(env_id)
        if "visual" in og_id or "powderworld" in og_id or "oraclerep" in env_id:
            raise ValueError(f"{env_id!r}: only state-based OGBench envs with state goals are supported")
        limit = max_episode_steps or goal_env_time_limit(og_id)
        env = gym.make(og_id, max_episode_steps=limit, disable_env_checker=True, **kwargs)
        return OGBenchGoalEnv(env, task_id=task_id, terminate_on_success=terminate_on_success)
    if is_robotics_maze_id(env_id):
        kwargs.setdefault("continuing_task", False)
        limit_kwargs = {"max_episode_steps": max_episode_steps} if max_episode_steps else {}
        env = gym.make(env_id, disable_env_checker=True, **limit_kwargs, **kwargs)
        return RoboticsMazeGoalEnv(env, task_id=task_id, terminate_on_success=terminate_on_success)
    raise ValueError(
        f"Unknown goal env {env_id!r}: expected an OGBench dataset name / env id (e.g. 'pointmaze-medium-navigate-v0') "
        "or a gymnasium-robotics maze id (e.g. 'PointMaze_Medium-v3')"
    )


class GoalEnvFactory:
    """Picklable zero-argument constructor of a goal env, for ``DummyVecEnv`` / ``SubprocVecEnv``.

    :param env_id: see :func:`make_goal_env`
    :param task_id: see :func:`make_goal_env`
    :param max_episode_steps: see :func:`make_goal_env`
    :param wrapper: optional callable applied to the made env (e.g. SB3's ``Monitor``)
    :param kwargs: passed to :func:`make_goal_env`
    """

    def __init__(
        self,
        env_id: str,
        task_id: TaskSpec = None,
        max_episode_steps: Optional[int] = None,
        wrapper: Optional[Any] = None,
        **kwargs: Any,
    ) -> None:
        self.env_id = env_id
        self.task_id = task_id
        self.max_episode_steps = max_episode_steps
        self.wrapper = wrapper
        self.kwargs = kwargs

    def __call__(self) -> gym.Env:
        env = make_goal_env(self.env_id, task_id=self.task_id, max_episode_steps=self.max_episode_steps, **self.kwargs)
        return self.wrapper(env) if self.wrapper is not None else env

    def __repr__(self) -> str:
        return f"GoalEnvFactory({self.env_id!r}, task_id={self.task_id!r}, max_episode_steps={self.max_episode_steps})"


def make_goal_vec_env(
    env_id: str,
    n_envs: int = 1,
    task_id: TaskSpec = None,
    seed: Optional[int] = None,
    vec_env_cls: Optional[type] = None,
    vec_env_kwargs: Optional[dict[str, Any]] = None,
    monitor: bool = False,
    **env_kwargs: Any,
):
    """An SB3 VecEnv of ``n_envs`` goal envs (``DummyVecEnv`` unless ``vec_env_cls`` says otherwise).

    :param env_id: see :func:`make_goal_env`
    :param n_envs: number of envs
    :param task_id: task id(s) for every env (see :func:`make_goal_env`)
    :param seed: seed of the first reset (env ``i`` gets ``seed + i``)
    :param vec_env_cls: ``DummyVecEnv`` (default) or ``SubprocVecEnv``
    :param vec_env_kwargs: passed to the VecEnv constructor
    :param monitor: wrap each env in SB3's ``Monitor``
    :param env_kwargs: passed to :func:`make_goal_env`
    """
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv

    vec_env_cls = vec_env_cls or DummyVecEnv
    factory = GoalEnvFactory(env_id, task_id=task_id, wrapper=Monitor if monitor else None, **env_kwargs)
    vec_env = vec_env_cls([factory for _ in range(n_envs)], **(vec_env_kwargs or {}))
    if seed is not None:
        vec_env.seed(seed)
    return vec_env


def _registered_goal_env(goal_env_id: str, time_limit: Optional[int] = None, **kwargs: Any) -> gym.Env:
    """Entry point of the ``sb3_nfhiql/...`` ids registered in gymnasium."""
    kwargs.pop("max_episode_steps", None)
    return make_goal_env(goal_env_id, max_episode_steps=time_limit, **kwargs)


def registered_goal_env_ids() -> list[str]:
    """The ids (without namespace) that :func:`register_goal_envs` registers."""
    _import_ogbench()
    ids: list[str] = []
    for og_id in GOAL_ENV_TIME_LIMITS:
        if og_id not in gym.registry:
            continue
        ids.append(og_id)
        family = og_id.split("-")[0]
        prefix = og_id[: -len("-v0")]
        ids.extend(f"{prefix}-{kind}-v0" for kind in OGBENCH_DATASET_TYPES.get(family, ()))
    ids.extend(ROBOTICS_MAZE_IDS)
    return ids


def register_goal_envs() -> None:
    """Register ``sb3_nfhiql/<id>`` in gymnasium for every supported id (idempotent)."""
    for env_id in registered_goal_env_ids():
        full = f"{NAMESPACE}/{env_id}"
        if full in gym.registry:
            continue
        gym.register(
            id=full,
            entry_point="sb3_nfhiql.envs.goal_env:_registered_goal_env",
            kwargs={"goal_env_id": env_id},
            disable_env_checker=True,
        )


__all__ = [
    "GOAL_ENV_TIME_LIMITS",
    "GoalEnvFactory",
    "OGBenchGoalEnv",
    "RoboticsMazeGoalEnv",
    "TaskSchedule",
    "dataset_name_to_env_id",
    "goal_env_time_limit",
    "is_ogbench_id",
    "is_robotics_maze_id",
    "make_goal_env",
    "make_goal_vec_env",
    "register_goal_envs",
    "registered_goal_env_ids",
    "robotics_maze_tasks",
]
