"""Goal-conditioned environments with one interface: OGBench tasks and gymnasium-robotics mazes.

Every env made here has a ``Dict`` observation space ``{"observation", "achieved_goal", "desired_goal"}`` (float32),
reports ``info["is_success"]`` on each step, ends the episode on success and truncates at the evaluation protocol's
time limit. A fixed evaluation task can be pinned with ``task_id``: it is injected into EVERY reset, because SB3's
VecEnvs auto-reset without ``options``.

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
from typing import Any

import gymnasium as gym

from sb3_nfhiql.envs.wrappers import OGBenchGoalEnv, RoboticsMazeGoalEnv, TaskSpec

NAMESPACE = "sb3_nfhiql"

# Evaluation time limits of OGBench's state-based envs (equal to OGBench's own registrations).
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


def goal_env_time_limit(env_id: str) -> int | None:
    """The default time limit :func:`make_goal_env` applies to ``env_id`` (None: the env's registered one)."""
    env_id = _strip_namespace(env_id)
    if is_ogbench_id(env_id):
        og_id = dataset_name_to_env_id(env_id)
        return GOAL_ENV_TIME_LIMITS.get(og_id) or gym.spec(og_id).max_episode_steps
    if is_robotics_maze_id(env_id):
        return gym.spec(env_id).max_episode_steps
    return None


def make_goal_env(
    env_id: str,
    task_id: TaskSpec = None,
    max_episode_steps: int | None = None,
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
        max_episode_steps: int | None = None,
        wrapper: Any | None = None,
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
    seed: int | None = None,
    vec_env_cls: type | None = None,
    vec_env_kwargs: dict[str, Any] | None = None,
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


def _registered_goal_env(goal_env_id: str, time_limit: int | None = None, **kwargs: Any) -> gym.Env:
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
    "dataset_name_to_env_id",
    "goal_env_time_limit",
    "is_ogbench_id",
    "is_robotics_maze_id",
    "make_goal_env",
    "make_goal_vec_env",
    "register_goal_envs",
    "registered_goal_env_ids",
]
