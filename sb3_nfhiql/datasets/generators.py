"""Generators of OGBench-format datasets (OGBench's noisy-oracle recipes), for machines that cannot download
OGBench's files.

The output is what ``ogbench.download_datasets`` would give: an ``np.savez_compressed`` file with ``observations``
float32 ``[N, obs_dim]``, ``actions`` float32 in ``[-1, 1]``, ``terminals`` bool (True on each episode's last row),
``qpos`` / ``qvel`` float32 (the state before the action of the row), and ``button_states`` int64 for scene.
Episodes are ``episode_length`` rows (1001 by default, as OGBench: the observation before each of 1001 actions).

Each episode is seeded from ``(seed, split, episode index)`` alone, so the data do not depend on ``n_workers`` and
the validation split (its own split code) never repeats a training episode.

- point mazes (``pointmaze-*-navigate``): OGBench's ``navigate`` collection: start in a random free cell, go to a
  random "vertex" cell (free cells that are not plain corridor cells), the action is the unit vector toward the next
  cell of the BFS shortest path plus ``N(0, noise^2)``, clipped; on success a new goal is drawn in the same episode.
- manipulation (``cube-*-play``, ``scene-play``, ``puzzle-*-play``): OGBench's scripted plan oracles with
  ``mode="data_collection"``; a new target is set whenever the oracle finishes one.
"""

from __future__ import annotations

import concurrent.futures as cf
import math
import multiprocessing as mp
import pathlib
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from typing import Any

import numpy as np

from sb3_nfhiql.datasets.writing import PathLike, write_in_parts

SPLIT_CODES = {"train": 0, "val": 1}
DEFAULT_EPISODE_LENGTH = 1001
DEFAULT_NUM_EPISODES = {"train": 1000, "val": 100}



def _episode_seeds(seed: int, split: str, episode: int, attempt: int = 0) -> tuple[int, int, np.random.Generator]:
    """(env seed, global numpy seed, generator) of one episode, from its coordinates only."""
    ss = np.random.SeedSequence(entropy=seed, spawn_key=(SPLIT_CODES[split], episode, attempt))
    words = ss.generate_state(3)
    return int(words[0]), int(words[1]), np.random.default_rng(words[2])


@contextmanager
def _preserved_numpy_rng() -> Iterator[None]:
    """OGBench and its oracles draw from the global numpy RNG: seed it per episode, then give the caller's back."""
    state = np.random.get_state()
    try:
        yield
    finally:
        np.random.set_state(state)


def _family(env_id: str) -> str:
    return env_id.split("-")[0]


def _kind(env_id: str) -> str:
    family = _family(env_id)
    if family == "pointmaze":
        return "pointmaze"
    if family in ("cube", "scene", "puzzle"):
        return "manipspace"
    raise ValueError(
        f"no built-in generator for {env_id!r}: antmaze / humanoidmaze / antsoccer data need OGBench's pretrained "
        "experts; download the files with ogbench.download_datasets and load them from disk"
    )


# One env (and oracle) per process and env id: building a manipulation env takes over a second.
_WORKER_CACHE: dict[tuple, Any] = {}


def _pointmaze_setup(env_id: str) -> tuple[Any, Any, list, list]:
    key = ("pointmaze", env_id)
    if key not in _WORKER_CACHE:
        import gymnasium as gym
        import ogbench  # noqa: F401

        from sb3_nfhiql.envs.maze_oracle import MazeOracle

        env = gym.make(env_id, terminate_at_goal=False, disable_env_checker=True)
        oracle = MazeOracle.from_ogbench_env(env)
        maze = env.unwrapped.maze_map
        cells, vertex_cells = [], []
        for i, j in oracle.free_cells:
            cells.append((i, j))
            # OGBench draws goals among "vertex" cells: corridor cells (walls on both sides) are left out.
            vertical = maze[i - 1, j] == 0 and maze[i + 1, j] == 0 and maze[i, j - 1] == 1 and maze[i, j + 1] == 1
            horizontal = maze[i, j - 1] == 0 and maze[i, j + 1] == 0 and maze[i - 1, j] == 1 and maze[i + 1, j] == 1
            if not (vertical or horizontal):
                vertex_cells.append((i, j))
        _WORKER_CACHE[key] = (env, oracle, cells, vertex_cells)
        _WORKER_CACHE[("pointmaze-table", env_id)] = oracle.next_cell.tolist()
    return _WORKER_CACHE[key]


def _pointmaze_episode(
    env_id: str,
    seed: int,
    split: str,
    episode: int,
    episode_length: int,
    noise: float = 0.5,
    direct_in_goal_cell: bool = False,
) -> dict[str, np.ndarray]:
    env, oracle, cells, vertex_cells = _pointmaze_setup(env_id)
    u = env.unwrapped
    env_seed, np_seed, rng = _episode_seeds(seed, split, episode)
    np.random.seed(np_seed)
    u.action_space.seed(env_seed)
    init_ij = cells[rng.integers(len(cells))]
    goal_ij = vertex_cells[rng.integers(len(vertex_cells))]
    ob, _ = u.reset(seed=env_seed, options=dict(task_info=dict(init_ij=init_ij, goal_ij=goal_ij)))

    n = episode_length
    observations = np.empty((n, len(ob)), np.float32)
    actions = np.empty((n, 2), np.float32)
    qpos = np.empty((n, u.model.nq), np.float32)
    qvel = np.empty((n, u.model.nv), np.float32)
    noises = rng.normal(0.0, noise, (n, 2))
    # Scalar lookups beat tiny numpy calls by ~10x at one transition per call.
    next_cell = _WORKER_CACHE[("pointmaze-table", env_id)]
    unit, x0, y0 = oracle.unit, oracle.x0, oracle.y0
    h, w = oracle.grid.shape
    goal_cell = oracle.cell_of(u.cur_goal_xy)
    gi, gj = int(goal_cell[0]), int(goal_cell[1])
    gx, gy = float(u.cur_goal_xy[0]), float(u.cur_goal_xy[1])
    for t in range(n):
        x, y = float(u.data.qpos[0]), float(u.data.qpos[1])
        observations[t] = ob
        qpos[t] = u.data.qpos
        qvel[t] = u.data.qvel
        i = min(max(math.floor((y - y0) / unit + 0.5), 0), h - 1)
        j = min(max(math.floor((x - x0) / unit + 0.5), 0), w - 1)
        if direct_in_goal_cell and (i, j) == (gi, gj):
            tx, ty = gx, gy
        else:
            ni, nj = next_cell[gi][gj][i][j]
            tx, ty = x0 + unit * nj, y0 + unit * ni
        dx, dy = tx - x, ty - y
        norm = (dx * dx + dy * dy) ** 0.5 + 1e-6
        action = np.clip(np.array([dx / norm, dy / norm]) + noises[t], -1.0, 1.0)
        actions[t] = action
        ob, _, _, _, info = u.step(action)
        if info["success"]:
            goal_ij = vertex_cells[rng.integers(len(vertex_cells))]
            goal_xy = u.ij_to_xy(goal_ij)
            if u._add_noise_to_goal:
                goal_xy = u.add_noise(goal_xy)
            goal_xy = np.array(goal_xy, dtype=np.float64)
            u.set_goal(goal_xy=goal_xy)
            gi, gj = goal_ij
            gx, gy = float(goal_xy[0]), float(goal_xy[1])
    terminals = np.zeros(n, bool)
    terminals[-1] = True
    return dict(observations=observations, actions=actions, terminals=terminals, qpos=qpos, qvel=qvel)


def _manipspace_setup(env_id: str, noise: float, noise_smoothing: float) -> tuple[Any, dict[str, Any]]:
    key = ("manipspace", env_id, noise, noise_smoothing)
    if key not in _WORKER_CACHE:
        import gymnasium as gym
        import ogbench  # noqa: F401
        from ogbench.manipspace.oracles.plan.button_plan import ButtonPlanOracle
        from ogbench.manipspace.oracles.plan.cube_plan import CubePlanOracle
        from ogbench.manipspace.oracles.plan.drawer_plan import DrawerPlanOracle
        from ogbench.manipspace.oracles.plan.window_plan import WindowPlanOracle

        env = gym.make(env_id, terminate_at_goal=False, mode="data_collection", disable_env_checker=True)
        kw = dict(env=env, noise=noise, noise_smoothing=noise_smoothing)
        family = _family(env_id)
        if family == "cube":
            agents = {"cube": CubePlanOracle(**kw)}
        elif family == "scene":
            agents = {
                "cube": CubePlanOracle(**kw),
                "button": ButtonPlanOracle(**kw),
                "drawer": DrawerPlanOracle(**kw),
                "window": WindowPlanOracle(**kw),
            }
        else:
            agents = {"button": ButtonPlanOracle(gripper_always_closed=True, **kw)}
        _WORKER_CACHE[key] = (env, agents)
    return _WORKER_CACHE[key]


def _p_stack(env_id: str) -> float:
    """OGBench's per-episode probability of stacking a cube on another (drawn with the global numpy RNG)."""
    ranges = {"double": (0.0, 0.25), "triple": (0.05, 0.35), "quadruple": (0.1, 0.5), "octuple": (0.0, 0.35)}
    if "single" in env_id:
        return 0.0
    for key, (lo, hi) in ranges.items():
        if key in env_id:
            return float(np.random.uniform(lo, hi))
    return 0.5


def _scene_healthy(qpos: np.ndarray) -> bool:
    """OGBench's scene check: the cube stays in view unless it is inside the drawer."""
    block = qpos[:, 14:17]
    if (block[:, 1] >= 0.29).any():
        return False
    return not ((block[:, 1] <= -0.3) & ((block[:, 2] < 0.06) | (block[:, 2] > 0.08))).any()


def _manipspace_episode(
    env_id: str,
    seed: int,
    split: str,
    episode: int,
    episode_length: int,
    noise: float = 0.1,
    noise_smoothing: float = 0.5,
    max_attempts: int = 100,
) -> dict[str, np.ndarray]:
    env, agents = _manipspace_setup(env_id, noise, noise_smoothing)
    u = env.unwrapped
    has_buttons = hasattr(u, "_cur_button_states")
    for attempt in range(max_attempts):
        env_seed, np_seed, _ = _episode_seeds(seed, split, episode, attempt)
        np.random.seed(np_seed)
        ob, info = u.reset(seed=env_seed)
        p_stack = _p_stack(env_id)
        agent = agents[info["privileged/target_task"]]
        agent.reset(ob, info)
        rows: dict[str, list] = {"observations": [], "actions": [], "qpos": [], "qvel": [], "button_states": []}
        for _ in range(episode_length):
            action = np.clip(np.asarray(agent.select_action(ob, info), dtype=np.float64), -1.0, 1.0)
            next_ob, _, _, _, info = u.step(action)
            if agent.done:
                agent_ob, agent_info = u.set_new_target(p_stack=p_stack)
                agent = agents[agent_info["privileged/target_task"]]
                agent.reset(agent_ob, agent_info)
            rows["observations"].append(ob)
            rows["actions"].append(action)
            rows["qpos"].append(info["prev_qpos"])
            rows["qvel"].append(info["prev_qvel"])
            if has_buttons:
                rows["button_states"].append(info["prev_button_states"])
            ob = next_ob
        qpos = np.asarray(rows["qpos"], dtype=np.float32)
        if _family(env_id) != "scene" or _scene_healthy(qpos):
            break
    else:
        raise RuntimeError(f"{env_id}: no healthy episode in {max_attempts} attempts (episode {episode})")
    terminals = np.zeros(episode_length, bool)
    terminals[-1] = True
    out = dict(
        observations=np.asarray(rows["observations"], dtype=np.float32),
        actions=np.asarray(rows["actions"], dtype=np.float32),
        terminals=terminals,
        qpos=qpos,
        qvel=np.asarray(rows["qvel"], dtype=np.float32),
    )
    if has_buttons:
        out["button_states"] = np.asarray(rows["button_states"], dtype=np.int64)
    return out


def _collect_chunk(
    kind: str, env_id: str, seed: int, split: str, episodes: Sequence[int], episode_length: int, kwargs: dict
) -> list[dict[str, np.ndarray]]:
    fn = _pointmaze_episode if kind == "pointmaze" else _manipspace_episode
    with _preserved_numpy_rng():
        return [fn(env_id, seed, split, ep, episode_length, **kwargs) for ep in episodes]


def collect_episodes(
    env_id: str,
    num_episodes: int,
    episode_length: int = DEFAULT_EPISODE_LENGTH,
    seed: int = 0,
    split: str = "train",
    n_workers: int = 1,
    progress_bar: bool = True,
    chunk_size: int | None = None,
    mp_context: str | None = None,
    first_episode: int = 0,
    **kwargs: Any,
) -> dict[str, np.ndarray]:
    """Collect episodes with OGBench's scripted oracles and return the concatenated arrays.

    :param env_id: OGBench env id or dataset name (``pointmaze-*``, ``cube-*``, ``scene``, ``puzzle-*``)
    :param num_episodes: number of episodes
    :param episode_length: rows per episode (the last one has ``terminals = True``)
    :param seed: base seed; together with ``split`` and the episode index it fixes each episode
    :param split: ``"train"`` or ``"val"``
    :param n_workers: number of processes (1: in this process)
    :param progress_bar: show a tqdm bar (episodes)
    :param chunk_size: episodes per task sent to a worker (default: a few tasks per worker)
    :param mp_context: multiprocessing start method for the workers (default: the platform's)
    :param first_episode: index of the first episode (a later part of a dataset: episodes are seeded by index)
    :param kwargs: generator options: ``noise`` (and ``direct_in_goal_cell`` for point mazes; ``noise_smoothing``
        for manipulation)
    """
    from tqdm.auto import tqdm

    from sb3_nfhiql.envs.goal_env import dataset_name_to_env_id

    if split not in SPLIT_CODES:
        raise ValueError(f"split: expected one of {sorted(SPLIT_CODES)}, found {split!r}")
    if num_episodes < 1 or episode_length < 2:
        raise ValueError(f"expected num_episodes >= 1 and episode_length >= 2, found {num_episodes}, {episode_length}")
    if first_episode < 0:
        raise ValueError(f"first_episode: expected >= 0, found {first_episode}")
    env_id = dataset_name_to_env_id(env_id)
    kind = _kind(env_id)
    n_workers = max(1, int(n_workers))
    if chunk_size is None:
        chunk_size = max(1, min(50 if kind == "pointmaze" else 10, -(-num_episodes // (4 * n_workers))))
    end = first_episode + num_episodes
    chunks = [list(range(s, min(s + chunk_size, end))) for s in range(first_episode, end, chunk_size)]
    results: list[list[dict[str, np.ndarray]] | None] = [None] * len(chunks)
    bar = tqdm(total=num_episodes, desc=f"{env_id} ({split})", unit="ep", disable=not progress_bar)
    try:
        if n_workers == 1:
            for c, episodes in enumerate(chunks):
                out = []
                for ep in episodes:
                    out.extend(_collect_chunk(kind, env_id, seed, split, [ep], episode_length, kwargs))
                    bar.update(1)
                results[c] = out
        else:
            ctx = mp.get_context(mp_context) if mp_context else None
            with cf.ProcessPoolExecutor(max_workers=n_workers, mp_context=ctx) as pool:
                futures = {
                    pool.submit(_collect_chunk, kind, env_id, seed, split, episodes, episode_length, kwargs): c
                    for c, episodes in enumerate(chunks)
                }
                for fut in cf.as_completed(futures):
                    results[futures[fut]] = fut.result()
                    bar.update(len(chunks[futures[fut]]))
    finally:
        bar.close()
    episodes_data = [ep for chunk in results for ep in chunk]  # type: ignore[union-attr]
    return {k: np.concatenate([ep[k] for ep in episodes_data]) for k in episodes_data[0]}


def generate_dataset(
    name: str,
    path: PathLike,
    num_episodes: int | None = None,
    episode_length: int = DEFAULT_EPISODE_LENGTH,
    seed: int = 0,
    split: str = "train",
    n_workers: int = 1,
    progress_bar: bool = True,
    part_size: int | None = None,
    **kwargs: Any,
) -> pathlib.Path:
    """Generate an OGBench-format ``.npz`` dataset file (see the module docstring).

    With ``part_size``, episodes are generated ``part_size`` at a time into a ``.<name>.parts`` folder beside
    ``path``, each part written atomically; a run that stops (a crash, a killed session) resumes from the parts
    already there. The result is the same file as one run (each episode is seeded by its index alone).

    :param name: OGBench dataset name or env id (``pointmaze-medium-navigate-v0``, ``cube-single-play-v0``, ...)
    :param path: output file
    :param num_episodes: number of episodes (default 1000 for ``"train"``, 100 for ``"val"``)
    :param episode_length: rows per episode
    :param seed: base seed
    :param split: ``"train"`` or ``"val"`` (different episode seeds)
    :param n_workers: number of processes
    :param progress_bar: show a tqdm bar
    :param part_size: episodes per resumable part (default: one part, nothing kept on a stop)
    :param kwargs: generator options, see :func:`collect_episodes`
    :return: the written path
    """
    if num_episodes is None:
        num_episodes = DEFAULT_NUM_EPISODES[split]

    def collect(first: int, count: int) -> dict[str, np.ndarray]:
        return collect_episodes(name, count, episode_length, seed=seed, split=split, n_workers=n_workers,
                                progress_bar=progress_bar, first_episode=first, **kwargs)

    # The part names carry every setting, so a folder left by another size or seed is never mixed in.
    tag = f"{episode_length}-s{seed}-{split}-" + "-".join(f"{k}{v}" for k, v in sorted(kwargs.items()))
    return write_in_parts(path, num_episodes, part_size, tag, collect, progress=progress_bar)


def generate_pointmaze_dataset(
    path: PathLike,
    maze: str = "medium",
    num_episodes: int | None = None,
    episode_length: int = DEFAULT_EPISODE_LENGTH,
    seed: int = 0,
    split: str = "train",
    noise: float = 0.5,
    direct_in_goal_cell: bool = False,
    n_workers: int = 1,
    progress_bar: bool = True,
) -> pathlib.Path:
    """Generate ``pointmaze-{maze}-navigate`` data with OGBench's BFS oracle (see the module docstring).

    :param path: output file
    :param maze: ``"medium"``, ``"large"``, ``"giant"`` or ``"teleport"``
    :param num_episodes: number of episodes (default 1000 / 100 for train / val)
    :param episode_length: rows per episode
    :param seed: base seed
    :param split: ``"train"`` or ``"val"``
    :param noise: std of the Gaussian action noise (OGBench: 0.5)
    :param direct_in_goal_cell: head for the goal itself once in its cell. OGBench heads for the cell centre, and
        goals jittered more than the success radius away from it are then reached only by the noise (the agent
        hovers for a while); False reproduces OGBench.
    :param n_workers: number of processes
    :param progress_bar: show a tqdm bar
    """
    return generate_dataset(
        f"pointmaze-{maze}-v0",
        path,
        num_episodes,
        episode_length,
        seed,
        split,
        n_workers,
        progress_bar,
        noise=noise,
        direct_in_goal_cell=direct_in_goal_cell,
    )


def generate_manipspace_dataset(
    path: PathLike,
    env_id: str = "cube-single-v0",
    num_episodes: int | None = None,
    episode_length: int = DEFAULT_EPISODE_LENGTH,
    seed: int = 0,
    split: str = "train",
    noise: float = 0.1,
    noise_smoothing: float = 0.5,
    n_workers: int = 1,
    progress_bar: bool = True,
) -> pathlib.Path:
    """Generate ``*-play`` manipulation data with OGBench's plan oracles (see the module docstring).

    :param path: output file
    :param env_id: ``cube-single-v0``, ``scene-v0``, ... (or the dataset name)
    :param num_episodes: number of episodes (default 1000 / 100 for train / val)
    :param episode_length: rows per episode
    :param seed: base seed
    :param split: ``"train"`` or ``"val"``
    :param noise: plan noise level (OGBench: 0.1)
    :param noise_smoothing: plan noise smoothing (OGBench: 0.5)
    :param n_workers: number of processes
    :param progress_bar: show a tqdm bar
    """
    return generate_dataset(
        env_id,
        path,
        num_episodes,
        episode_length,
        seed,
        split,
        n_workers,
        progress_bar,
        noise=noise,
        noise_smoothing=noise_smoothing,
    )
