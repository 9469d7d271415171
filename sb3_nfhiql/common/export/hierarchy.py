"""The hierarchical control loop of ``predict``, in NumPy alone: shared by the PyTorch policy and the NumPy
runtime (:mod:`sb3_nfhiql.common.export.runtime`), so both re-plan subgoals by the same rule and refuse the same inputs.
No torch import: the runtime runs on boards without it.

Every check here runs at every step, so each is a handful of attribute reads or one reduction per array; finding
the offending row, column or part happens only once a check has failed."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

# Per env: the subgoal, the steps it has been held, the desired goal it was planned for.
PolicyState = tuple[np.ndarray, np.ndarray, np.ndarray]

#: The parts of :data:`PolicyState`, with the dtype kinds each may have ("f" float, "i"/"u" integer).
STATE_PARTS = (("subgoal", "f"), ("steps held", "iu"), ("goal planned for", "f"))


def as_goal_batch(observation: Any, obs_dim: int, goal_dim: int) -> tuple[np.ndarray, np.ndarray, bool]:
    """``(obs [n, obs_dim], goal [n, goal_dim], unbatched)`` as float32, or a ValueError naming the key.

    :param observation: a goal env's Dict observation, unbatched or ``(n_envs, dim)``
    :param obs_dim: width of ``observation["observation"]``
    :param goal_dim: width of ``observation["desired_goal"]``
    """
    if not isinstance(observation, dict):
        if isinstance(observation, tuple) and len(observation) == 2 and isinstance(observation[1], dict):
            # SB3's predict names this mistake too: gymnasium's reset() returns (obs, info)
            raise ValueError(
                "observation: expected a dict with 'observation' and 'desired_goal', found a tuple (obs, info), "
                "as a gymnasium env's reset() returns: pass obs, _ = env.reset()"
            )
        raise ValueError(
            "observation: expected a dict with 'observation' and 'desired_goal' (a goal env), "
            f"found {type(observation).__name__}"
        )
    arrays = []
    for key, dim in (("observation", obs_dim), ("desired_goal", goal_dim)):
        if key not in observation:
            raise ValueError(f"observation: expected key {key!r}, found keys {sorted(observation)}")
        try:
            x = np.asarray(observation[key], dtype=np.float32)
        except (TypeError, ValueError) as error:  # strings, ragged lists, None
            raise ValueError(
                f"observation[{key!r}]: expected an array of real numbers, found {type(observation[key]).__name__} "
                f"({error})"
            ) from None
        if x.ndim not in (1, 2) or x.shape[-1] != dim:
            raise ValueError(f"observation[{key!r}]: expected shape ({dim},) or (n_envs, {dim}), found {x.shape}")
        # A NaN or inf would pass through every layer and come out as a NaN action, with no error anywhere. The sum
        # is non-finite when any entry is (or on float32 overflow, which the exact test then clears): one reduction
        # and no temporary bool array, 1.7 against 3.4 us for np.isfinite(x).all() on a (1, 29) float32 array
        # (timeit on the loaded 2-core development machine).
        if not math.isfinite(np.add.reduce(x, axis=None)) and not np.isfinite(x).all():
            raise ValueError(_non_finite(key, x))
        arrays.append(x)
    obs, goal = arrays
    unbatched = obs.ndim == 1
    obs, goal = np.atleast_2d(obs), np.atleast_2d(goal)
    if len(obs) != len(goal):
        raise ValueError(f"observation['desired_goal']: expected {len(obs)} rows, found {len(goal)}")
    return obs, goal, unbatched


def _non_finite(key: str, x: np.ndarray) -> str:
    """The message naming the first NaN or inf of ``x`` (``[dim]`` or ``[n, dim]``) by row (env) and column."""
    row, column = (int(i[0]) for i in np.nonzero(~np.isfinite(np.atleast_2d(x))))
    value = np.atleast_2d(x)[row, column]
    where = f"at index {column}" if x.ndim == 1 else f"in row {row} (env {row}), column {column}"
    return f"observation[{key!r}]: expected finite values, found {value} {where}"


def episode_starts(episode_start: Any, n: int) -> np.ndarray | None:
    """``episode_start`` as ``[n]`` bools (None stays None), or a ValueError unless it has one entry per env.

    :param episode_start: the caller's flags (SB3's ``episode_start``)
    :param n: the number of envs of the call
    """
    if episode_start is None:
        return None
    if type(episode_start) is np.ndarray and episode_start.dtype == np.bool_ and episode_start.shape == (n,):
        return episode_start  # what SB3's evaluate_policy passes: nothing to convert
    starts = np.asarray(episode_start, dtype=bool)
    if starts.size != n:
        raise ValueError(
            f"episode_start: expected one entry per env ({n}, the observation's rows), found {starts.size} "
            f"(shape {starts.shape})"
        )
    return starts.reshape(n)


def check_state(state: Any, n: int, goal_dim: int, subgoal_dim: int | None = None) -> PolicyState:
    """``state`` if it is a state ``predict`` returned for ``n`` envs; a TypeError or ValueError naming the part.

    :param state: ``(subgoal [n, subgoal_dim], steps held [n], goal planned for [n, goal_dim])``
    :param n: the number of envs of the call
    :param goal_dim: the goal width
    :param subgoal_dim: the subgoal width (None: not checked)
    """
    # Fast path, a few attribute reads (under 1 us): the state of the previous call, as predict returned it.
    if type(state) is tuple and len(state) == 3:
        subgoal, held, planned_for = state
        if (
            type(subgoal) is np.ndarray and type(held) is np.ndarray and type(planned_for) is np.ndarray
            and subgoal.ndim == 2 and len(subgoal) == n and subgoal_dim in (None, subgoal.shape[1])
            and held.shape == (n,) and planned_for.shape == (n, goal_dim)
            and subgoal.dtype.kind == "f" and held.dtype.kind in "iu" and planned_for.dtype.kind == "f"
        ):
            return state
    _refuse_state(state, n, goal_dim, subgoal_dim)
    return state[0], state[1], state[2]  # a list of three good arrays


def _refuse_state(state: Any, n: int, goal_dim: int, subgoal_dim: int | None) -> None:
    """Raise the error naming what is wrong with ``state`` (returns for a list of three good parts)."""
    if not isinstance(state, (tuple, list)) or len(state) != 3:
        found = f"a {type(state).__name__} of {len(state)} items" if isinstance(state, (tuple, list)) else (
            type(state).__name__
        )
        raise TypeError(
            "state: expected None or the (subgoal, steps held, goal planned for) tuple that predict returned, "
            f"found {found}"
        )
    shapes = ((n, subgoal_dim), (n,), (n, goal_dim))
    for i, (part, (name, kinds), shape) in enumerate(zip(state, STATE_PARTS, shapes)):
        if not isinstance(part, np.ndarray):
            raise TypeError(f"state[{i}] ({name}): expected a NumPy array from predict, found {type(part).__name__}")
        if part.dtype.kind not in kinds:
            expected = "a float" if kinds == "f" else "an integer"
            raise TypeError(f"state[{i}] ({name}): expected {expected} dtype, found {part.dtype}")
        if part.ndim != len(shape) or any(want not in (None, got) for got, want in zip(part.shape, shape)):
            wanted = str(shape).replace("None", "d")  # width unknown here: the subgoal's
            raise ValueError(
                f"state[{i}] ({name}): expected shape {wanted} (one row per env of this call), found {part.shape}"
            )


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
    state: PolicyState | None,
    episode_start: np.ndarray | None,
    subgoal_update_interval: int,
    propose: Callable[[np.ndarray, np.ndarray], np.ndarray],
    act: Callable[[np.ndarray, np.ndarray], np.ndarray],
    subgoal_dim: int | None = None,
) -> tuple[np.ndarray, PolicyState]:
    """Re-plan the subgoal of each env whose episode starts, whose desired goal changed or whose subgoal has been
    held for ``subgoal_update_interval`` steps; then act toward the subgoals.

    :param obs: ``[n, obs_dim]``
    :param goal: ``[n, goal_dim]``
    :param state: the previous state (None: plan for every env); checked by :func:`check_state`
    :param episode_start: ``[n]`` bools (None: no episode starts); one entry per env
    :param subgoal_update_interval: steps a subgoal is held
    :param propose: ``(obs rows, goal rows) -> subgoals``
    :param act: ``(obs, subgoals) -> actions``
    :param subgoal_dim: the subgoal width, to check ``state`` against (None: not checked)
    :return: actions ``[n, act_dim]`` and the next state
    """
    n = len(obs)
    # Checked even when state is None: a wrong-length episode_start is a caller's bug whatever the state.
    starts = episode_starts(episode_start, n)
    if state is None:
        replan_all = True
    else:
        subgoal, held, planned_for = check_state(state, n, goal.shape[1], subgoal_dim)
        replan = (held >= subgoal_update_interval) | (planned_for != goal).any(axis=1)
        if starts is not None:
            replan |= starts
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
