"""What a valid :class:`GoalDataset` may still get wrong for the training asked of it, and the options that apply
to a dataset already in memory.

A dataset that passed validation can still be degenerate for one model: fewer transitions than one batch, or
episodes too short for the subgoal horizon. Training on it works, and gives something other than what the user
meant, so :func:`training_warnings` says so with the numbers before the first gradient step. Where a request
cannot be met at all (more episodes than the data holds, a format option on arrays already read),
:func:`subsample_loaded` and :meth:`GoalDataset.subsample` raise instead.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from sb3_nfhiql.common.data.dataset import GoalDataset

#: The options of ``load_dataset`` that apply to a dataset already in memory: they choose whole episodes
#: (:meth:`GoalDataset.subsample`). The others (``goal_indices``, ``clip_actions``, ...) say how to read a file.
SUBSAMPLE_KWARGS = ("fraction", "num_episodes", "seed")

__all__ = ["SUBSAMPLE_KWARGS", "DatasetWarning", "subsample_loaded", "training_warnings"]


class DatasetWarning(UserWarning):
    """A valid dataset that is degenerate for the training asked of it (the message gives the numbers)."""


def subsample_loaded(dataset: GoalDataset, options: Mapping[str, Any], where: str = "dataset_kwargs") -> GoalDataset:
    """``dataset`` with the options of ``load_dataset`` that apply to data in memory; a ``TypeError`` naming the rest.

    ``split="train"`` is accepted (a dataset in memory is one training split); any other split is refused.

    :param dataset: the dataset
    :param options: ``fraction``, ``num_episodes``, ``seed`` (and ``split="train"``)
    :param where: the argument the options came from, for messages
    :return: the subsampled dataset (``dataset`` itself when no option chooses episodes)
    """
    unknown = sorted(set(options) - {*SUBSAMPLE_KWARGS, "split"})
    if unknown:
        raise TypeError(
            f"{where}: {', '.join(map(repr, unknown))} cannot be applied to an already loaded GoalDataset (they say "
            f"how to read a file); a loaded dataset accepts only {', '.join(SUBSAMPLE_KWARGS)}. Pass the file's path "
            "or the dataset's name instead, or build the GoalDataset with what you need"
        )
    split = options.get("split", "train")
    if split != "train":
        raise ValueError(
            f"{where}: split={split!r} needs a file or a dataset name: an already loaded GoalDataset is one split"
        )
    return dataset.subsample(
        fraction=options.get("fraction"), num_episodes=options.get("num_episodes"), seed=options.get("seed", 0)
    )


def training_warnings(dataset: GoalDataset, batch_size: int, subgoal_steps: int | None = None) -> list[str]:
    """What about ``dataset`` makes training run but probably not as meant, one sentence with the numbers each.

    :param dataset: the training data
    :param batch_size: transitions per gradient step
    :param subgoal_steps: the subgoal horizon ``k`` of a hierarchical algorithm (None: a flat one)
    :return: the messages (empty when nothing is degenerate)
    """
    messages = []
    transitions = dataset.num_transitions
    if batch_size > transitions:
        # Not an error: batches are drawn with replacement, so training runs; but every batch repeats rows, which
        # usually means a batch size meant for another dataset (or a subsample smaller than intended).
        messages.append(
            f"batch_size={batch_size} is larger than the {transitions} transitions of {dataset.name!r} "
            f"({dataset.num_episodes} episodes): every batch repeats rows (sampling is with replacement); lower "
            "batch_size or use more data"
        )
    if subgoal_steps is not None:
        # The subgoal of row t is row min(t + k, episode end); it is the end for every t of an episode of L rows
        # exactly when L - 1 <= k (t = 0 is the farthest from the end). Then the high level only learns to propose
        # the episode's last state: the hierarchy degenerates.
        longest = int(dataset.episode_lengths.max())
        if longest - 1 <= subgoal_steps:
            messages.append(
                f"subgoal_steps={subgoal_steps} reaches the end of every episode of {dataset.name!r} (the "
                f"longest has {longest} rows, {longest - 1} step{'s' if longest > 2 else ''}): every subgoal is its "
                "episode's last state; "
                + (f"use subgoal_steps < {longest - 1} or longer episodes" if longest > 2 else "use longer episodes")
            )
    return messages
