"""The offline goal dataset: flat arrays of trajectories, validated once, relabelled by index later.

The conversion every format reader shares (raw arrays or episodes in, a :class:`GoalDataset` out) is
:mod:`sb3_nfhiql.formats.conversion`.
"""

from __future__ import annotations

import dataclasses
import numbers
import os
from collections.abc import Sequence
from typing import Union

import numpy as np
from gymnasium import spaces

PathLike = Union[str, os.PathLike[str]]  # noqa: UP007 - a public runtime alias, kept as it was
#: Indices or a slice of the observation that form the goal space; None keeps the stored or default one.
GoalIndices = Union[Sequence[int], slice, np.ndarray, None]  # noqa: UP007 - a public runtime alias, kept as it was

#: The dataset splits a source may provide.
SPLITS = ("train", "val")
#: Keyword arguments every format reader accepts (those of :func:`build`).
READER_KWARGS = ("goal_indices", "clip_actions")


class DatasetError(ValueError):
    """A dataset whose content does not match the documented format."""


def _field_error(field: str, expected: str, found: object) -> DatasetError:
    return DatasetError(f"dataset field {field!r}: expected {expected}, found {found}")


@dataclasses.dataclass(frozen=True)
class GoalDataset:
    """Trajectories ``(s_0, a_0, s_1, ..., s_T)`` stored back to back, with no rewards.

    Row ``i`` holds ``observations[i]``, the action taken there and the goal-space view of the state
    (``achieved_goals[i]``; the observation itself when goals are states). Episode ``e`` occupies rows
    ``episode_starts[e] .. episode_ends[e]`` (both inclusive); ``terminals`` is True on each episode's last row.
    The action stored on an episode's last row is never used as a training target.

    :param observations: float32 ``[N, obs_dim]``
    :param actions: float32 ``[N, act_dim]``
    :param achieved_goals: float32 ``[N, goal_dim]``
    :param terminals: bool ``[N]``
    :param name: where the data came from, for messages
    """

    observations: np.ndarray
    actions: np.ndarray
    achieved_goals: np.ndarray
    terminals: np.ndarray
    name: str = "dataset"

    def __post_init__(self) -> None:
        validate_arrays(self.observations, self.actions, self.achieved_goals, self.terminals)

    # Derived views. Computed on access: they are cheap next to any training step.
    @property
    def episode_ends(self) -> np.ndarray:
        return np.flatnonzero(self.terminals).astype(np.int64)

    @property
    def episode_starts(self) -> np.ndarray:
        ends = self.episode_ends
        return np.concatenate([[0], ends[:-1] + 1]).astype(np.int64)

    @property
    def episode_lengths(self) -> np.ndarray:
        return self.episode_ends - self.episode_starts + 1

    @property
    def num_episodes(self) -> int:
        return int(self.terminals.sum())

    @property
    def num_transitions(self) -> int:
        """Rows that can serve as ``s_t`` (every row but each episode's last)."""
        return len(self.terminals) - self.num_episodes

    @property
    def num_rows(self) -> int:
        return len(self.terminals)

    @property
    def obs_dim(self) -> int:
        return self.observations.shape[1]

    @property
    def action_dim(self) -> int:
        return self.actions.shape[1]

    @property
    def goal_dim(self) -> int:
        return self.achieved_goals.shape[1]

    @property
    def goals_are_states(self) -> bool:
        return self.achieved_goals is self.observations or (
            self.achieved_goals.shape == self.observations.shape
            and np.array_equal(self.achieved_goals, self.observations)
        )

    @property
    def observation_space(self) -> spaces.Dict:
        """The goal-env observation space a model trained on this data expects."""
        obs = spaces.Box(-np.inf, np.inf, (self.obs_dim,), np.float32)
        goal = spaces.Box(-np.inf, np.inf, (self.goal_dim,), np.float32)
        return spaces.Dict({"observation": obs, "achieved_goal": goal, "desired_goal": goal})

    @property
    def action_space(self) -> spaces.Box:
        return spaces.Box(-1.0, 1.0, (self.action_dim,), np.float32)

    def select_episodes(self, episodes: Sequence[int] | np.ndarray) -> GoalDataset:
        """A new dataset holding the given episodes, in the given order."""
        episodes = np.asarray(episodes, dtype=np.int64)
        starts, ends = self.episode_starts[episodes], self.episode_ends[episodes]
        rows = (
            np.concatenate([np.arange(s, e + 1) for s, e in zip(starts, ends)]) if len(episodes) else np.zeros(0, int)
        )
        same_goals = self.achieved_goals is self.observations
        obs = self.observations[rows]
        return GoalDataset(
            observations=obs,
            actions=self.actions[rows],
            achieved_goals=obs if same_goals else self.achieved_goals[rows],
            terminals=self.terminals[rows],
            name=self.name,
        )

    def subsample(self, fraction: float | None = None, num_episodes: int | None = None, seed: int = 0) -> GoalDataset:
        """Keep a uniformly random set of whole episodes, chosen by ``seed`` (the paper's 50% regime).

        :param fraction: share of the episodes to keep, in (0, 1]
        :param num_episodes: number of episodes to keep (the first ones if ``fraction`` is None, else an upper
            bound); more than the dataset holds is a ``ValueError``
        :param seed: seed of the episode choice
        """
        check_fraction(fraction)
        check_num_episodes(num_episodes)
        total = self.num_episodes
        if num_episodes is not None and num_episodes > total:
            # An error, not a silent cap: asking for more episodes than exist means the wrong file or a wrong belief
            # about its size, and a run on fewer episodes than planned would only show in its results.
            raise ValueError(
                f"num_episodes: expected at most {total} (the episodes of {self.name}), found {num_episodes}"
            )
        if fraction is None and num_episodes is None:
            return self
        if fraction is None:
            return self.select_episodes(np.arange(num_episodes))
        keep = max(1, int(round(fraction * total)))
        if num_episodes is not None:
            keep = min(keep, num_episodes)
        chosen = np.sort(np.random.default_rng(seed).choice(total, size=keep, replace=False))
        return self.select_episodes(chosen)

    def __repr__(self) -> str:
        return (
            f"GoalDataset(name={self.name!r}, episodes={self.num_episodes}, transitions={self.num_transitions}, "
            f"obs_dim={self.obs_dim}, action_dim={self.action_dim}, goal_dim={self.goal_dim})"
        )


def check_fraction(fraction: float | None) -> None:
    """Raise ``ValueError`` unless ``fraction`` is None or a number in (0, 1]."""
    # numbers.Real admits numpy scalars (np.float32 is no float subclass); bool is excluded on purpose.
    if fraction is not None and not (
        isinstance(fraction, numbers.Real) and not isinstance(fraction, bool) and 0.0 < fraction <= 1.0
    ):
        raise ValueError(f"fraction: expected a number in (0, 1], found {fraction!r}")


def check_num_episodes(num_episodes: int | None) -> None:
    """Raise ``ValueError`` unless ``num_episodes`` is None or an integer >= 1."""
    if num_episodes is not None and not (
        isinstance(num_episodes, numbers.Integral) and not isinstance(num_episodes, bool) and num_episodes >= 1
    ):
        raise ValueError(f"num_episodes: expected an integer >= 1, found {num_episodes!r}")


def validate_arrays(observations: object, actions: object, achieved_goals: object, terminals: object) -> None:
    """Raise :class:`DatasetError` naming the field, the expectation and what was found."""
    arrays = {"observations": observations, "actions": actions, "achieved_goals": achieved_goals}
    for field, arr in arrays.items():
        if not isinstance(arr, np.ndarray):
            raise _field_error(field, "a numpy array", type(arr).__name__)
        if arr.ndim != 2:
            raise _field_error(field, "a 2-D array [rows, dim]", f"shape {arr.shape}")
        if arr.dtype != np.float32:
            raise _field_error(field, "dtype float32", arr.dtype)
        if arr.shape[0] == 0:
            raise _field_error(field, "at least one row", "an empty array")
        if arr.shape[1] == 0:
            raise _field_error(field, "at least one column", f"shape {arr.shape}")
    if not isinstance(terminals, np.ndarray) or terminals.ndim != 1 or terminals.dtype != np.bool_:
        found = (
            f"shape {terminals.shape}, dtype {terminals.dtype}"
            if isinstance(terminals, np.ndarray)
            else type(terminals).__name__
        )
        raise _field_error("terminals", "a 1-D bool array", found)
    n = len(terminals)
    for field, arr in arrays.items():
        if arr.shape[0] != n:
            raise _field_error(field, f"{n} rows (as many as 'terminals')", f"{arr.shape[0]} rows")
    for field, arr in arrays.items():
        if not np.isfinite(arr).all():
            bad = int(np.flatnonzero(~np.isfinite(arr).all(axis=1))[0])
            raise _field_error(field, "finite values", f"NaN or inf at row {bad}")
    if not terminals.any():
        # Never one long episode: relabelling would take goals and subgoals across what are really separate runs.
        raise _field_error(
            "terminals", "True on the last row of each episode",
            f"no episode end in its {n} rows; set it True on each episode's last row (only the last row for a "
            "single trajectory)",
        )
    if not terminals[-1]:
        raise _field_error("terminals", "True on the last row (every episode must end)", "False")
    ends = np.flatnonzero(terminals)
    lengths = np.diff(np.concatenate([[-1], ends]))
    if (lengths < 2).any():
        e = int(np.flatnonzero(lengths < 2)[0])
        raise _field_error("terminals", "episodes of at least 2 rows", f"episode {e} with {int(lengths[e])} row")
    amax = float(np.abs(actions).max())  # type: ignore[arg-type]
    if amax > 1.0 + 1e-5:
        raise _field_error("actions", "values in the action bounds [-1, 1]", f"max |a| = {amax:.4g}")
