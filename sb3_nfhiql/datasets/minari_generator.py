"""A gymnasium-robotics PointMaze dataset in Minari's format, written to a local folder (never downloaded).

The data mimic D4RL / Minari's ``pointmaze`` datasets: ``continuing_task=True`` with ``reset_target=True`` (a new
goal is drawn each time the current one is reached), a waypoint PD controller following the BFS shortest path
between cells (:class:`~sb3_nfhiql.envs.maze_oracle.MazeOraclePolicy` with ``controller="pd"``) plus Gaussian noise,
Dict observations ``observation`` / ``achieved_goal`` / ``desired_goal``. Unlike D4RL's, each episode starts from its
own reset (seeded by ``(seed, episode)``), so consecutive episodes are not time-contiguous.

Minari's ``DataCollector`` needs jax; the episodes are built in memory and written with
``minari.create_dataset_from_buffers``, with ``MINARI_DATASETS_PATH`` pointed at the target folder meanwhile.
"""

from __future__ import annotations

import os
import pathlib
import shutil
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any, Union

import numpy as np

PathLike = Union[str, os.PathLike]  # noqa: UP007 - a runtime alias, kept as it was


@contextmanager
def _minari_root(path: pathlib.Path) -> Iterator[None]:
    """Point Minari at ``path`` for the duration (it reads the variable at each call)."""
    old = os.environ.get("MINARI_DATASETS_PATH")
    os.environ["MINARI_DATASETS_PATH"] = str(path)
    try:
        yield
    finally:
        if old is None:
            os.environ.pop("MINARI_DATASETS_PATH", None)
        else:
            os.environ["MINARI_DATASETS_PATH"] = old


def default_minari_dataset_id(env_id: str) -> str:
    """``sb3_nfhiql/pointmaze-medium-v0`` for ``PointMaze_Medium-v3`` (Dense / Diverse variants kept in the name)."""
    base = env_id.split("-v")[0].replace("PointMaze_", "")
    return f"sb3_nfhiql/pointmaze-{base.lower().replace('_', '-')}-v0"


def collect_robotics_pointmaze_episode(
    env: Any, policy: Any, episode_length: int, seed: int, noise: float, rng: np.random.Generator
) -> dict[str, Any]:
    """One episode of ``episode_length`` steps as Minari episode-buffer fields (observations have one more row)."""
    obs, _ = env.reset(seed=seed)
    keys = list(obs)
    observations = {k: [np.asarray(obs[k], np.float64)] for k in keys}
    actions, rewards, terminations, truncations = [], [], [], []
    for t in range(episode_length):
        batch = {k: np.asarray(obs[k])[None] for k in keys}
        action, _ = policy.predict(batch, deterministic=True)
        action = np.clip(action[0] + rng.normal(0.0, noise, action.shape[1]), -1.0, 1.0).astype(np.float32)
        obs, reward, terminated, truncated, _ = env.step(action)
        for k in keys:
            observations[k].append(np.asarray(obs[k], np.float64))
        actions.append(action)
        rewards.append(float(reward))
        terminations.append(bool(terminated))
        truncations.append(bool(truncated) or t == episode_length - 1)
        if terminated:
            break
    return dict(
        observations={k: np.stack(v) for k, v in observations.items()},
        actions=np.stack(actions),
        rewards=np.asarray(rewards, np.float64),
        terminations=np.asarray(terminations, bool),
        truncations=np.asarray(truncations, bool),
    )


def generate_minari_pointmaze(
    data_dir: PathLike,
    env_id: str = "PointMaze_Medium-v3",
    dataset_id: str | None = None,
    num_episodes: int = 100,
    episode_length: int = 1000,
    seed: int = 0,
    noise: float = 0.2,
    overwrite: bool = False,
    progress_bar: bool = True,
) -> pathlib.Path:
    """Write a Minari dataset of gymnasium-robotics PointMaze navigation into ``data_dir``.

    Load it back with ``minari.load_dataset(dataset_id)`` after setting ``MINARI_DATASETS_PATH=data_dir``, or with
    ``minari.MinariDataset(returned_path / "data")``.

    :param data_dir: Minari root folder to write into (``MINARI_DATASETS_PATH``-style)
    :param env_id: gymnasium-robotics PointMaze id
    :param dataset_id: Minari id (default :func:`default_minari_dataset_id`)
    :param num_episodes: number of episodes
    :param episode_length: steps per episode (the time limit of the collection env)
    :param seed: base seed
    :param noise: std of the Gaussian action noise
    :param overwrite: replace an existing dataset with the same id (otherwise it is an error, as in Minari)
    :param progress_bar: show a tqdm bar
    :return: the dataset folder (``data_dir / dataset_id``)
    """
    import gymnasium as gym
    import minari
    from minari.data_collector import EpisodeBuffer
    from tqdm.auto import tqdm

    from sb3_nfhiql.envs.goal_env import _import_robotics
    from sb3_nfhiql.envs.maze_oracle import MazeOracle, MazeOraclePolicy

    _import_robotics()
    if not env_id.startswith("PointMaze_"):
        raise ValueError(f"env_id: expected a gymnasium-robotics PointMaze id, found {env_id!r}")
    data_dir = pathlib.Path(data_dir).expanduser()
    dataset_id = dataset_id or default_minari_dataset_id(env_id)
    target = data_dir / dataset_id
    if target.exists():
        if not overwrite:
            raise FileExistsError(f"Minari dataset {dataset_id!r} already exists in {data_dir}")
        shutil.rmtree(target)
    data_dir.mkdir(parents=True, exist_ok=True)

    env = gym.make(
        env_id, continuing_task=True, reset_target=True, max_episode_steps=episode_length, disable_env_checker=True
    )
    policy = MazeOraclePolicy(MazeOracle.from_robotics_env(env), controller="pd")
    env.action_space.seed(seed)
    buffers = []
    for ep in tqdm(range(num_episodes), desc=dataset_id, unit="ep", disable=not progress_bar):
        ss = np.random.SeedSequence(entropy=seed, spawn_key=(ep,))
        env_seed, noise_seed = (int(w) for w in ss.generate_state(2))
        fields = collect_robotics_pointmaze_episode(
            env, policy, episode_length, env_seed, noise, np.random.default_rng(noise_seed)
        )
        buffers.append(EpisodeBuffer(id=ep, seed=env_seed, **fields))
    with _minari_root(data_dir), warnings.catch_warnings():
        # Minari warns about every optional metadata field left out.
        warnings.simplefilter("ignore")
        minari.create_dataset_from_buffers(
            dataset_id=dataset_id,
            buffer=buffers,
            env=env,
            algorithm_name="sb3_nfhiql BFS waypoint PD controller + Gaussian noise",
            author="sb3_nfhiql",
            description=(
                f"{env_id} navigation: BFS waypoint PD controller, action noise std {noise}, "
                f"{num_episodes} episodes x {episode_length} steps, seed {seed}"
            ),
            data_format="hdf5",
        )
    env.close()
    return target
