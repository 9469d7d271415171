"""The goal-relabelling samplers: batches drawn by index from a :class:`GoalDataset` on the model's device.

Two families, as OGBench's ``GCDataset`` / ``HGCDataset``: :class:`GoalRelabelSampler` draws :class:`FlatBatch`
(value goals and actor goals), :class:`HierarchicalRelabelSampler` extends it with the subgoal fields of
:class:`HierarchicalBatch` from the same random draws.
"""

from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple

import numpy as np
import torch as th

from sb3_nfhiql.common.data.dataset import GoalDataset
from sb3_nfhiql.common.utils import check_open_unit, is_integer, is_real

#: no episode of a supported dataset is longer: a subgoal further ahead is a typo (or a hostile file)
MAX_SUBGOAL_STEPS = 100_000


@dataclasses.dataclass(frozen=True)
class GoalSampling:
    """Where goals come from (OGBench's defaults; docs/DESIGN.md, "Goal relabelling").

    :param discount: the geometric offset of trajectory goals has success probability ``1 - discount``
    :param value_p_curgoal: value goals: share of goals equal to the current state
    :param value_p_trajgoal: value goals: share drawn from the rest of the trajectory
    :param value_p_randomgoal: value goals: share drawn uniformly from the whole dataset
    :param value_geom_sample: trajectory value goals at a geometric offset (else uniform over the rest)
    :param actor_p_curgoal: actor goals: share equal to the current state
    :param actor_p_trajgoal: actor goals: share drawn from the rest of the trajectory
    :param actor_p_randomgoal: actor goals: share drawn from the whole dataset
    :param actor_geom_sample: trajectory actor goals at a geometric offset (else uniform)
    """

    discount: float = 0.99
    value_p_curgoal: float = 0.2
    value_p_trajgoal: float = 0.5
    value_p_randomgoal: float = 0.3
    value_geom_sample: bool = True
    actor_p_curgoal: float = 0.0
    actor_p_trajgoal: float = 1.0
    actor_p_randomgoal: float = 0.0
    actor_geom_sample: bool = False

    def __post_init__(self) -> None:
        check_open_unit(discount=self.discount)
        for prefix in ("value", "actor"):
            probs = [getattr(self, f"{prefix}_p_{kind}goal") for kind in ("cur", "traj", "random")]
            reals = all(is_real(p) and p >= 0 for p in probs)
            if not reals or not math.isclose(sum(probs), 1.0, abs_tol=1e-6):
                total = f" (sum {sum(probs):.6g})" if reals else ""
                raise ValueError(
                    f"{prefix}_p_curgoal + {prefix}_p_trajgoal + {prefix}_p_randomgoal: expected non-negative "
                    f"values summing to 1, found {probs}{total}"
                )


@dataclasses.dataclass(frozen=True)
class HierarchicalGoalSampling(GoalSampling):
    """:class:`GoalSampling` plus HIQL's subgoal horizon.

    :param subgoal_steps: ``k``, how far ahead the subgoal lies
    """

    subgoal_steps: int = 25

    def __post_init__(self) -> None:
        super().__post_init__()
        if not (
            is_integer(self.subgoal_steps) and 1 <= self.subgoal_steps <= MAX_SUBGOAL_STEPS
        ):
            raise ValueError(
                f"subgoal_steps: expected an integer in [1, {MAX_SUBGOAL_STEPS}], found {self.subgoal_steps!r}"
            )


class FlatBatch(NamedTuple):
    """One relabelled batch of a flat algorithm; every goal is in the dataset's goal space (``achieved_goal``)."""

    observations: th.Tensor  # s_t
    next_observations: th.Tensor  # s_{t+1}
    actions: th.Tensor  # a_t
    value_goals: th.Tensor  # g for V(s, g)
    rewards: th.Tensor  # 0 where the value goal is s_t itself, else -1; shape (B,)
    masks: th.Tensor  # 0 at the goal, else 1; shape (B,)
    actor_goals: th.Tensor  # g for the actor


class HierarchicalBatch(NamedTuple):
    """:class:`FlatBatch`'s fields (``actor_goals`` are the high-level policy's goals), then HIQL's subgoal fields."""

    observations: th.Tensor
    next_observations: th.Tensor
    actions: th.Tensor
    value_goals: th.Tensor
    rewards: th.Tensor
    masks: th.Tensor
    actor_goals: th.Tensor  # g for the high-level policy
    low_actor_goals: th.Tensor  # goal view of s_{min(t + k, episode end)}
    high_actor_targets: th.Tensor  # goal view of s_{min(t + k, goal index)}
    high_actor_target_observations: th.Tensor  # the full state at that index, for V(s_{t+k}, g)

    @property
    def high_actor_goals(self) -> th.Tensor:
        return self.actor_goals


class GoalRelabelSampler:
    """Draws flat batches by index, never crossing an episode boundary.

    Everything lives on ``device`` as tensors, and indices are drawn there with a seeded generator,
    so a batch costs a handful of gathers and no host round-trip.

    :param dataset: the trajectories
    :param sampling: the goal mixture
    :param device: where the arrays and batches live
    :param seed: seed of the index generator
    """

    def __init__(
        self, dataset: GoalDataset, sampling: GoalSampling, device: th.device | str = "cpu", seed: int = 0
    ) -> None:
        self.dataset, self.sampling = dataset, sampling
        self.device = th.device(device)
        self.observations = th.as_tensor(dataset.observations, device=self.device)
        self.actions = th.as_tensor(dataset.actions, device=self.device)
        self.goals = (
            self.observations
            if dataset.achieved_goals is dataset.observations
            else th.as_tensor(dataset.achieved_goals, device=self.device)
        )
        ends = dataset.episode_ends
        lengths = dataset.episode_lengths
        # final[i] = last row of the episode holding row i
        self.final = th.as_tensor(np.repeat(ends, lengths), device=self.device)
        self.valid = th.as_tensor(np.flatnonzero(~dataset.terminals), device=self.device)
        self.num_rows = dataset.num_rows
        self.generator = th.Generator(device=self.device)
        self.seed(seed)

    def seed(self, seed: int) -> None:
        self.generator.manual_seed(int(seed))

    @staticmethod
    def _take(x: th.Tensor, idx: th.Tensor) -> th.Tensor:
        # index_select is several times faster than advanced indexing (x[idx]) for row gathers on CPU.
        return th.index_select(x, 0, idx)

    def _rand(self, n: int) -> th.Tensor:
        return th.rand(n, generator=self.generator, device=self.device)

    def _randint(self, high: int, n: int) -> th.Tensor:
        return th.randint(high, (n,), generator=self.generator, device=self.device)

    def _trajectory_goals(self, idx: th.Tensor, geometric: bool) -> th.Tensor:
        """A later row of the same episode: ``idx + Geom(1 - discount)`` clipped at the end, or uniform over the
        rest."""
        final = self._take(self.final, idx)
        if geometric:
            # Inverse CDF of the geometric law on {1, 2, ...}.
            u = self._rand(len(idx)).clamp_min_(1e-12)
            offset = th.floor(th.log(u) / math.log(self.sampling.discount)).long() + 1
            return th.minimum(idx + offset, final)
        start = th.minimum(idx + 1, final)
        span = (final - start + 1).to(th.float32)
        return start + (self._rand(len(idx)) * span).long().clamp_max_(final - start)

    def _goal_indices(self, idx: th.Tensor, p_cur: float, p_traj: float, geometric: bool) -> th.Tensor:
        n = len(idx)
        traj = self._trajectory_goals(idx, geometric)
        random = self._randint(self.num_rows, n)
        # Chain of two draws gives the three-way mixture (cur, traj, random).
        p_traj_given_not_cur = p_traj / (1.0 - p_cur) if p_cur < 1.0 else 0.0
        goal = th.where(self._rand(n) < p_traj_given_not_cur, traj, random)
        return th.where(self._rand(n) < p_cur, idx, goal)

    def sample_indices(self, batch_size: int) -> dict[str, th.Tensor]:
        """The row indices behind one batch (exposed for tests and for other algorithms' batches)."""
        s = self.sampling
        idx = self._take(self.valid, self._randint(len(self.valid), batch_size))
        value_goal = self._goal_indices(idx, s.value_p_curgoal, s.value_p_trajgoal, s.value_geom_sample)
        actor_goal = self._goal_indices(idx, s.actor_p_curgoal, s.actor_p_trajgoal, s.actor_geom_sample)
        return dict(idx=idx, value_goal=value_goal, actor_goal=actor_goal)

    def _flat_fields(self, i: dict[str, th.Tensor]) -> tuple[th.Tensor, ...]:
        idx, take = i["idx"], self._take
        success = (idx == i["value_goal"]).to(th.float32)
        return (
            take(self.observations, idx),
            take(self.observations, idx + 1),
            take(self.actions, idx),
            take(self.goals, i["value_goal"]),
            success - 1.0,
            1.0 - success,
            take(self.goals, i["actor_goal"]),
        )

    def sample(self, batch_size: int) -> FlatBatch:
        """One batch of ``batch_size`` relabelled transitions."""
        return FlatBatch(*self._flat_fields(self.sample_indices(batch_size)))


class HierarchicalRelabelSampler(GoalRelabelSampler):
    """Draws HIQL batches: the flat fields, plus the low-level goal ``s_{t+k}`` and the high-level target.

    :param sampling: the goal mixture and ``subgoal_steps``
    """

    sampling: HierarchicalGoalSampling

    def sample_indices(self, batch_size: int) -> dict[str, th.Tensor]:
        i = super().sample_indices(batch_size)
        idx, actor_goal = i["idx"], i["actor_goal"]
        final = self._take(self.final, idx)
        ahead = idx + self.sampling.subgoal_steps
        # A random actor goal may lie in another episode: then the subgoal target stays in this one.
        same_episode = (actor_goal >= idx) & (actor_goal <= final)
        i["low_goal"] = th.minimum(ahead, final)
        i["high_target"] = th.where(same_episode, th.minimum(ahead, actor_goal), th.minimum(ahead, final))
        return i

    def sample(self, batch_size: int) -> HierarchicalBatch:
        i = self.sample_indices(batch_size)
        take = self._take
        targets = take(self.goals, i["high_target"])
        target_observations = targets if self.goals is self.observations else take(self.observations, i["high_target"])
        return HierarchicalBatch(
            *self._flat_fields(i), take(self.goals, i["low_goal"]), targets, target_observations
        )
