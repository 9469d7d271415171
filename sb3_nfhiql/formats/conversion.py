"""The conversion every format reader (``sb3_nfhiql.formats``) shares: raw arrays or episodes in, a validated
:class:`~sb3_nfhiql.common.data.dataset.GoalDataset` out. Observations and actions are cast to float32 (float64 and
integer arrays are accepted), terminals to bool; actions must lie in [-1, 1] (see :func:`build`). Every malformed
input raises :class:`~sb3_nfhiql.common.data.dataset.DatasetError` (a ``ValueError``) naming the file, the field, what
was expected and what was found, so that bad data fails before any training starts.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from sb3_nfhiql.common.data.dataset import DatasetError, GoalDataset, GoalIndices

#: Max ``|difference|`` between an episode's last observation and the next one's first for them to be joined.
CONTIGUITY_ATOL = 1e-6
#: Action excursions beyond [-1, 1] up to this much are float round-off and are clipped silently.
ACTION_ROUNDOFF = 1e-5


def split_file(path: Path, split: str) -> Path:
    """The file holding ``split``: ``path`` itself for ``"train"``, the sibling ``<stem>-val<suffix>`` for ``"val"``.

    :param path: the training file (e.g. ``foo.npz``)
    :param split: ``"train"`` or ``"val"``
    :return: the file to read; ``FileNotFoundError`` when the validation file does not exist
    """
    if split == "train":
        return path
    val = path.with_name(f"{path.stem}-val{path.suffix}")
    if not val.is_file():
        raise FileNotFoundError(f"split='val': the validation file {str(val)!r} does not exist beside {str(path)!r}")
    return val


def require_keys(where: str, found: Sequence[str], required: Sequence[str]) -> None:
    """Raise :class:`DatasetError` naming the first key of ``required`` missing from ``found``.

    :param where: the file (or part of it) the keys belong to, for the message
    :param found: the keys present
    :param required: the keys needed
    """
    for key in required:
        if key not in found:
            raise DatasetError(
                f"{where}: missing key {key!r}: expected keys {', '.join(required)}, found keys {sorted(found)}"
            )


def _as_float32(field: str, arr: Any, where: str) -> np.ndarray:
    arr = np.asarray(arr)
    if arr.dtype.kind not in "fiub":
        raise DatasetError(f"{where}: dataset field {field!r}: expected a real numeric array, found dtype {arr.dtype}")
    return arr.astype(np.float32, copy=False)


def as_bool_flags(field: str, arr: Any, where: str) -> np.ndarray:
    """``arr`` as bool flags; bool arrays pass, integer or float arrays must hold only 0 and 1.

    :param field: the field name, for messages
    :param arr: the flags
    :param where: the file, for messages
    :return: a bool array of the same shape
    """
    arr = np.asarray(arr)
    if arr.dtype == np.bool_:
        return arr
    if arr.dtype.kind not in "fiu":
        raise DatasetError(f"{where}: dataset field {field!r}: expected bool (or 0/1) flags, found dtype {arr.dtype}")
    bad = ~((arr == 0) | (arr == 1))
    if bad.any():
        index = np.unravel_index(int(np.flatnonzero(bad)[0]), arr.shape)
        raise DatasetError(
            f"{where}: dataset field {field!r}: expected 0/1 flags, found {arr[index]!r} "
            f"at index {tuple(map(int, index))}"
        )
    return arr.astype(bool)


def _goal_view(observations: np.ndarray, goal_indices: GoalIndices, where: str) -> np.ndarray:
    obs_dim = observations.shape[1]
    if isinstance(goal_indices, slice):
        columns = np.arange(obs_dim)[goal_indices]
    else:
        columns = np.asarray(goal_indices)
        if columns.ndim != 1 or columns.dtype.kind not in "iu":
            raise ValueError(f"goal_indices: expected a slice or a 1-D sequence of ints, found {goal_indices!r}")
    if len(columns) == 0 or columns.min() < -obs_dim or columns.max() >= obs_dim:
        raise ValueError(
            f"goal_indices: expected at least one index into the {obs_dim} observation dims of {where}, "
            f"found {goal_indices!r}"
        )
    return np.ascontiguousarray(observations[:, columns])


def build(
    where: str,
    name: str,
    observations: Any,
    actions: Any,
    terminals: Any,
    achieved_goals: Any,
    goal_indices: GoalIndices = None,
    clip_actions: bool = False,
) -> GoalDataset:
    """Cast to the canonical dtypes, apply the goal space and action policy, and validate.

    Actions further than ``ACTION_ROUNDOFF`` outside [-1, 1] raise :class:`DatasetError` unless ``clip_actions``,
    which clips them and warns with the number of clipped entries; round-off is always clipped silently.

    :param where: the source, prefixed to every error message
    :param name: the dataset's name
    :param observations: ``[N, obs_dim]``, any real dtype
    :param actions: ``[N, act_dim]``, any real dtype
    :param terminals: ``[N]`` bool or 0/1 flags, True on each episode's last row
    :param achieved_goals: ``[N, goal_dim]``, or None when goals are states
    :param goal_indices: columns of the observation forming the goal space (wins over ``achieved_goals``)
    :param clip_actions: clip out-of-bounds actions instead of raising
    :return: the validated dataset
    """
    observations = _as_float32("observations", observations, where)
    actions = _as_float32("actions", actions, where)
    terminals = as_bool_flags("terminals", terminals, where)
    if goal_indices is not None and observations.ndim == 2 and observations.shape[1] > 0:
        goals = _goal_view(observations, goal_indices, where)
    elif achieved_goals is None:
        goals = observations  # goals are states: the same array, no copy
    else:
        goals = _as_float32("achieved_goals", achieved_goals, where)

    if actions.ndim == 2 and actions.size:  # other ranks: GoalDataset names the rank error
        # Non-finite entries are left for GoalDataset's finiteness error: clipping inf would hide corrupt data.
        outside = np.isfinite(actions) & (np.abs(actions) > 1.0)
        if outside.any():
            excess = float(np.abs(actions[outside]).max())
            if excess > 1.0 + ACTION_ROUNDOFF and not clip_actions:
                row = int(np.flatnonzero(outside.any(axis=1))[0])
                raise DatasetError(
                    f"{where}: dataset field 'actions': expected values in the action bounds [-1, 1], found "
                    f"max |a| = {excess:.4g} ({int(outside.sum())} entries outside, first at row {row}); "
                    "rescale the actions or pass clip_actions=True to clip them"
                )
            if excess > 1.0 + ACTION_ROUNDOFF:
                warnings.warn(
                    f"{where}: clipped {int(outside.sum())} of {actions.size} action entries to [-1, 1] "
                    f"(max |a| was {excess:.4g})",
                    stacklevel=4,
                )
            actions = np.where(outside, np.clip(actions, -1.0, 1.0), actions)

    try:
        return GoalDataset(
            observations=observations, actions=actions, achieved_goals=goals, terminals=terminals, name=name
        )
    except DatasetError as exc:
        raise DatasetError(f"{where}: {exc}") from None


# Episodes: T actions and T + 1 observations each (Minari's layout), Box or goal-env Dict observations.


def _split_observation(where: str, observations: Any) -> tuple[Any, Any]:
    """``(observation, achieved_goal or None)`` from an episode's (Dict or Box) observations."""
    if isinstance(observations, dict):
        if "observation" not in observations:
            raise DatasetError(
                f"{where}: missing observation key 'observation': expected a Dict observation with 'observation' "
                f"(and 'achieved_goal'), found keys {sorted(observations)}"
            )
        return observations["observation"], observations.get("achieved_goal")
    if isinstance(observations, (tuple, list)):
        raise DatasetError(f"{where}: observations: expected a Box or Dict observation space, found a Tuple space")
    return observations, None


def _checked_episode(
    where: str, observations: Any, actions: Any
) -> tuple[np.ndarray, np.ndarray | None, np.ndarray]:
    """One episode's ``(observations [T+1, d], achieved goals [T+1, g] or None, actions [T, a])``, checked."""
    obs, goals = _split_observation(where, observations)
    obs = _as_float32("observations", obs, where)
    goals = None if goals is None else _as_float32("achieved_goal", goals, where)
    if isinstance(actions, (dict, tuple, list)):
        raise DatasetError(f"{where}: field 'actions': expected a Box action space, found {type(actions).__name__}")
    actions = _as_float32("actions", actions, where)
    for field, arr in (("observations", obs), ("achieved_goal", goals), ("actions", actions)):
        if arr is not None and arr.ndim != 2:
            raise DatasetError(f"{where}: field {field!r}: expected a 2-D array [steps, dim], found shape {arr.shape}")
    if len(actions) < 1:
        raise DatasetError(f"{where}: field 'actions': expected episodes of at least 1 step (2 rows), found 0 steps")
    if len(obs) != len(actions) + 1:
        raise DatasetError(
            f"{where}: field 'observations': expected {len(actions) + 1} rows (one more than the "
            f"{len(actions)} actions), found {len(obs)}"
        )
    if goals is not None and len(goals) != len(obs):
        raise DatasetError(
            f"{where}: field 'achieved_goal': expected {len(obs)} rows (as observations), found {len(goals)}"
        )
    return obs, goals, actions


def episodes_to_dataset(
    episodes: list[tuple[str, Any, Any]],
    *,
    name: str,
    source: str,
    goal_indices: GoalIndices = None,
    clip_actions: bool = False,
    join_contiguous_episodes: bool = False,
) -> GoalDataset:
    """Stack episodes (T actions, T + 1 observations each) into rows, one per observation.

    An episode becomes T + 1 rows; the last row gets a zero action (never a training target). A Dict observation
    gives the state (``observation``) and the goal space (``achieved_goal``); a Box observation means goals are
    states; ``desired_goal`` is not used (goals are relabelled in hindsight).

    :param episodes: ``(where, observations, actions)`` per episode, ``where`` naming it in messages
    :param name: the dataset's name
    :param source: the source, prefixed to dataset-wide error messages
    :param goal_indices: see :func:`build`
    :param clip_actions: see :func:`build`
    :param join_contiguous_episodes: rejoin episodes recorded without resets: an episode is joined with the next
        when the next one's first observation (and achieved goal) equals this one's last within
        ``CONTIGUITY_ATOL``; the duplicated row (this episode's last, whose action is a dummy) is dropped
    :return: the validated dataset
    """
    if not episodes:
        raise DatasetError(f"{source}: expected at least one episode, found an empty dataset")
    pieces: list[tuple[np.ndarray, np.ndarray | None, np.ndarray]] = []
    continues: list[bool] = []  # piece k extends piece k - 1 into one trajectory
    for where, observations, actions in episodes:
        obs, goals, actions = _checked_episode(where, observations, actions)
        if pieces:
            fields = ("observations", "achieved_goal", "actions")
            for field, arr, first in zip(fields, (obs, goals, actions), pieces[0]):
                dim, expected = (None if a is None else a.shape[1] for a in (arr, first))
                if dim != expected:
                    raise DatasetError(
                        f"{where}: field {field!r}: expected dim {expected} as in the first episode, found {dim}"
                    )
        # The last observation has no action; a zero action fills its row and is never a training target.
        actions = np.concatenate([actions, np.zeros((1, actions.shape[1]), np.float32)])
        joined = join_contiguous_episodes and bool(pieces) and _contiguous(pieces[-1], obs, goals)
        if joined:
            # Drop the previous piece's last row (a duplicate with a dummy action); this piece's first row has the
            # real action. Slicing is a view: one concatenation at the end keeps long joins linear.
            prev_obs, prev_goals, prev_actions = pieces[-1]
            pieces[-1] = (prev_obs[:-1], None if prev_goals is None else prev_goals[:-1], prev_actions[:-1])
        pieces.append((obs, goals, actions))
        continues.append(joined)

    lengths = np.array([len(obs) for obs, _, _ in pieces])
    terminals = np.zeros(int(lengths.sum()), bool)
    ends_trajectory = np.append(~np.array(continues[1:], bool), True)
    terminals[(np.cumsum(lengths) - 1)[ends_trajectory]] = True
    goals_all = None if pieces[0][1] is None else np.concatenate([g for _, g, _ in pieces])  # type: ignore[misc]
    return build(
        source,
        name,
        np.concatenate([obs for obs, _, _ in pieces]),
        np.concatenate([actions for _, _, actions in pieces]),
        terminals,
        goals_all,
        goal_indices,
        clip_actions,
    )


def _contiguous(
    previous: tuple[np.ndarray, np.ndarray | None, np.ndarray], obs: np.ndarray, goals: np.ndarray | None
) -> bool:
    prev_obs, prev_goals, _ = previous
    if not np.all(np.abs(prev_obs[-1] - obs[0]) <= CONTIGUITY_ATOL):
        return False
    return goals is None or prev_goals is None or bool(np.all(np.abs(prev_goals[-1] - goals[0]) <= CONTIGUITY_ATOL))
