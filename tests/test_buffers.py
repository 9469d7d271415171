"""The goal-relabelling samplers (flat and hierarchical): index validity, mixture proportions, geometric offsets,
rewards and masks."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th

from sb3_nfhiql.common.data.buffers import (
    FlatBatch,
    GoalRelabelSampler,
    GoalSampling,
    HierarchicalGoalSampling,
    HierarchicalRelabelSampler,
)
from sb3_nfhiql.common.data.dataset import GoalDataset


def tiny_dataset(lengths: tuple[int, ...] = (3, 5, 2, 40)) -> GoalDataset:
    """Row i holds observation [i, episode]: every sampled index can be read back from the batch."""
    rows, eps = [], []
    for e, n in enumerate(lengths):
        rows += list(range(sum(lengths[:e]), sum(lengths[:e]) + n))
        eps += [e] * n
    obs = np.stack([np.asarray(rows, np.float32), np.asarray(eps, np.float32)], axis=1)
    terminals = np.zeros(len(rows), bool)
    terminals[np.cumsum(lengths) - 1] = True
    actions = np.zeros((len(rows), 1), np.float32)
    return GoalDataset(obs, actions, obs, terminals)


def episode_of(ds: GoalDataset) -> np.ndarray:
    return np.repeat(np.arange(ds.num_episodes), ds.episode_lengths)


@pytest.mark.parametrize("p", [(0.2, 0.5, 0.3), (0.0, 1.0, 0.0), (1.0, 0.0, 0.0), (0.0, 0.0, 1.0)])
def test_indices_never_cross_episodes(p: tuple[float, float, float]) -> None:
    ds = tiny_dataset()
    sampling = HierarchicalGoalSampling(
        discount=0.9, subgoal_steps=3, value_p_curgoal=p[0], value_p_trajgoal=p[1], value_p_randomgoal=p[2]
    )
    sampler = HierarchicalRelabelSampler(ds, sampling, seed=1)
    i = {k: v.numpy() for k, v in sampler.sample_indices(20000).items()}
    ep, ends = episode_of(ds), ds.episode_ends
    idx = i["idx"]
    assert not ds.terminals[idx].any(), "an episode's last row was used as s_t"
    final = ends[ep[idx]]
    # Exhaustive: every row but the last of each episode is drawn.
    assert set(idx) == set(np.flatnonzero(~ds.terminals))
    np.testing.assert_array_equal(i["low_goal"], np.minimum(idx + 3, final))
    for key in ("actor_goal", "high_target"):
        assert (ep[i[key]] == ep[idx]).all() and (i[key] > idx).all() and (i[key] <= final).all()
    np.testing.assert_array_equal(i["high_target"], np.minimum(idx + 3, i["actor_goal"]))
    if p[2] == 0.0:  # without random goals, value goals are the current row or a later row of the same episode
        assert (ep[i["value_goal"]] == ep[idx]).all() and (i["value_goal"] >= idx).all()


def test_batch_contents_match_indices() -> None:
    ds = tiny_dataset()
    sampler = HierarchicalRelabelSampler(ds, HierarchicalGoalSampling(subgoal_steps=2), seed=0)
    batch = sampler.sample(4096)
    idx = batch.observations[:, 0].long()
    np.testing.assert_array_equal(batch.next_observations[:, 0].numpy(), (idx + 1).numpy())
    assert (batch.next_observations[:, 1] == batch.observations[:, 1]).all()
    goal_idx = batch.value_goals[:, 0].long()
    at_goal = goal_idx == idx
    assert th.equal(batch.rewards, at_goal.float() - 1.0)
    assert th.equal(batch.masks, 1.0 - at_goal.float())
    assert batch.rewards.shape == (4096,) and batch.masks.shape == (4096,)
    assert th.equal(batch.high_actor_target_observations, batch.high_actor_targets)
    assert batch.high_actor_goals is batch.actor_goals


def test_flat_and_hierarchical_batches_share_their_draws() -> None:
    """The hierarchical sampler adds fields to the flat batch and consumes no extra random numbers."""
    ds = tiny_dataset()
    flat = GoalRelabelSampler(ds, GoalSampling(), seed=5).sample(512)
    hier = HierarchicalRelabelSampler(ds, HierarchicalGoalSampling(subgoal_steps=4), seed=5).sample(512)
    assert isinstance(flat, FlatBatch) and flat._fields == hier._fields[: len(flat._fields)]
    assert all(th.equal(a, b) for a, b in zip(flat, hier))
    idx = hier.observations[:, 0].long()
    assert (hier.low_actor_goals[:, 0].long() - idx).max() <= 4


def test_value_goal_mixture_proportions() -> None:
    ds = tiny_dataset((200,) * 50)
    sampling = GoalSampling(discount=0.99, value_p_curgoal=0.2, value_p_trajgoal=0.5, value_p_randomgoal=0.3)
    n = 200_000
    i = GoalRelabelSampler(ds, sampling, seed=3).sample_indices(n)
    idx, goal = i["idx"].numpy(), i["value_goal"].numpy()
    ep = episode_of(ds)
    # Random goals are uniform over all rows: they hit another episode with probability 49/50 and, inside the
    # episode, a later row with probability about 1/100 (half of 1/50).
    sd = np.sqrt(0.25 / n)
    assert abs((goal == idx).mean() - 0.2) < 5 * sd + 0.3 / ds.num_rows
    assert abs(((ep[goal] == ep[idx]) & (goal > idx)).mean() - (0.5 + 0.3 / 100)) < 5 * sd + 0.002
    assert abs((ep[goal] != ep[idx]).mean() - 0.3 * 49 / 50) < 5 * sd


def test_geometric_offset_mean_and_clip() -> None:
    discount = 0.9
    ds = tiny_dataset((1001,) * 4)
    sampling = GoalSampling(discount=discount, value_p_curgoal=0.0, value_p_trajgoal=1.0, value_p_randomgoal=0.0)
    sampler = GoalRelabelSampler(ds, sampling, seed=0)
    i = sampler.sample_indices(200_000)
    idx, goal = i["idx"].numpy(), i["value_goal"].numpy()
    final = ds.episode_ends[episode_of(ds)[idx]]
    far = final - idx > 200  # rows where the clip at the episode end has negligible mass
    offsets = goal[far] - idx[far]
    assert offsets.min() >= 1
    expected_mean = 1.0 / (1.0 - discount)
    assert abs(offsets.mean() - expected_mean) < 0.05 * expected_mean
    assert abs((offsets == 1).mean() - (1 - discount)) < 0.01
    # Near the end the offset is clipped exactly at the final row.
    near = final - idx <= 3
    assert (goal[near] <= final[near]).all() and (goal[near] == final[near]).mean() > 0.5


def test_uniform_actor_goals() -> None:
    ds = tiny_dataset((101,) * 10)
    i = GoalRelabelSampler(ds, GoalSampling(), seed=0).sample_indices(100_000)
    idx, goal = i["idx"].numpy(), i["actor_goal"].numpy()
    first_row = idx % 101 == 0
    # From an episode's first row the goal is uniform over rows 1..100: mean 50.5.
    rel = goal[first_row] - idx[first_row]
    assert rel.min() == 1 and rel.max() == 100
    assert abs(rel.mean() - 50.5) < 2.0


def test_seeded_and_reproducible() -> None:
    ds = tiny_dataset()
    a = GoalRelabelSampler(ds, GoalSampling(), seed=7).sample(256)
    b = GoalRelabelSampler(ds, GoalSampling(), seed=7).sample(256)
    c = GoalRelabelSampler(ds, GoalSampling(), seed=8).sample(256)
    assert all(th.equal(x, y) for x, y in zip(a, b))
    assert not th.equal(a.observations, c.observations)


@pytest.mark.parametrize(
    "kwargs, field",
    [
        (dict(discount=1.0), "discount"),
        (dict(subgoal_steps=0), "subgoal_steps"),
        (dict(value_p_curgoal=0.5), "value_p_curgoal"),
        (dict(actor_p_randomgoal=-0.1, actor_p_trajgoal=1.1), "actor_p_curgoal"),
    ],
)
def test_bad_settings_are_named(kwargs: dict, field: str) -> None:
    with pytest.raises(ValueError, match=field):
        HierarchicalGoalSampling(**kwargs)
    if field != "subgoal_steps":
        with pytest.raises(ValueError, match=field):
            GoalSampling(**kwargs)
