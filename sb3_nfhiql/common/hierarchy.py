"""The hierarchical control loop of ``predict``, in NumPy alone: shared by the PyTorch policy and the NumPy
runtime (:mod:`sb3_nfhiql.common.runtime`), so both re-plan subgoals by the same rule. No torch import: the
runtime runs on boards without it."""

from __future__ import annotations

from typing import Any, Callable, Optional

import numpy as np

# Per env: the subgoal, the steps it has been held, the desired goal it was planned for.
PolicyState = tuple[np.ndarray, np.ndarray, np.ndarray]


def as_goal_batch(observation: Any, obs_dim: int, goal_dim: int) -> tuple[np.ndarray, np.ndarray, bool]:
    """``(obs [n, obs_dim], goal [n, goal_dim], unbatched)`` as float32, or a ValueError naming the key."""
    if not isinstance(observation, dict):
        raise ValueError(
            "observation: expected a dict with 'observation' and 'desired_goal' (a goal env), "
            f"found {type(observation).__name__}"
        )
    arrays = []
    for key, dim in (("observation", obs_dim), ("desired_goal", goal_dim)):
        if key not in observation:
            raise ValueError(f"observation: expected key {key!r}, found keys {sorted(observation)}")
        x = np.asarray(observation[key], dtype=np.float32)
        if x.ndim not in (1, 2) or x.shape[-1] != dim:
            raise ValueError(f"observation[{key!r}]: expected shape ({dim},) or (n_envs, {dim}), found {x.shape}")
        arrays.append(x)
    obs, goal = arrays
    unbatched = obs.ndim == 1
    obs, goal = np.atleast_2d(obs), np.atleast_2d(goal)
    if len(obs) != len(goal):
        raise ValueError(f"observation['desired_goal']: expected {len(obs)} rows, found {len(goal)}")
    return obs, goal, unbatched


def initial_state(n_envs: int, subgoal_dim: int, goal_dim: int) -> PolicyState:
    """No subgoal yet: NaN goals force a plan at the first step."""
    return (
        np.zeros((n_envs, subgoal_dim), np.float32),
        np.zeros(n_envs, np.int64),
        np.full((n_envs, goal_dim), np.nan, np.float32),
    )


def hierarchical_step(
    obs: np.ndarray,
    goal: np.ndarray,
    state: Optional[PolicyState],
    episode_start: Optional[np.ndarray],
    subgoal_update_interval: int,
    propose: Callable[[np.ndarray, np.ndarray], np.ndarray],
    act: Callable[[np.ndarray, np.ndarray], np.ndarray],
) -> tuple[np.ndarray, PolicyState]:
    """Re-plan the subgoal of each env whose episode starts, whose desired goal changed or whose subgoal has been
    held for ``subgoal_update_interval`` steps; then act toward the subgoals.

    :param obs: ``[n, obs_dim]``
    :param goal: ``[n, goal_dim]``
    :param state: the previous state (None: plan for every env)
    :param episode_start: ``[n]`` bools (None: no episode starts)
    :param propose: ``(obs rows, goal rows) -> subgoals``
    :param act: ``(obs, subgoals) -> actions``
    :return: actions ``[n, act_dim]`` and the next state
    """
    n = len(obs)
    if state is None:
        replan_all = True
    else:
        subgoal, held, planned_for = state
        if len(subgoal) != n:
            raise ValueError(f"state: expected {n} rows (one per env), found {len(subgoal)}")
        replan = (held >= subgoal_update_interval) | (planned_for != goal).any(axis=1)
        if episode_start is not None:
            replan |= np.asarray(episode_start, dtype=bool).reshape(n)
        replan_all = bool(replan.all())
    # The caller's state is never written to: new arrays where anything changes.
    if replan_all:  # every step at subgoal_update_interval=1: no row selection
        subgoal, held, planned_for = propose(obs, goal), np.ones(n, np.int64), goal.copy()
    elif replan.any():
        rows = np.flatnonzero(replan)
        subgoal, planned_for = subgoal.copy(), planned_for.copy()
        subgoal[rows] = propose(obs[rows], goal[rows])
        planned_for[rows] = goal[rows]
        held = held + 1
        held[rows] = 1
    else:
        held = held + 1
    return act(obs, subgoal), (subgoal, held, planned_for)
