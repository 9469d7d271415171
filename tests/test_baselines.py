"""The flat baselines GCIQL, NF-GCIQL and GCBC beyond the algorithm contract (tests/test_contract.py: training,
save/load, stateless predict, export, resume, bad input, SB3 compatibility): GCIQL's critic and target, that they
learn what they should (V ranks goals by distance, GCBC heads for the goal), and their own arguments."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th
from scipy.stats import spearmanr

from sb3_nfhiql import GCBC, GCIQL, GCIVL, NFGCIQL, ConditionalRealNVP, DiagGaussianHead
from sb3_nfhiql.gciql.gciql import ddpgbc_loss

from conftest import point_dataset

GAUSSIAN = dict(hidden=(32, 32))


@pytest.fixture(scope="module")
def maze_like_dataset():
    return point_dataset(num_episodes=40, length=101, seed=1)


def same_episode_pairs(ds, n, max_ahead, min_ahead=0, seed=0):
    """``n`` (state, goal) pairs with the goal ``min_ahead .. max_ahead - 1`` steps later in the same episode."""
    rng = np.random.default_rng(seed)
    e = rng.integers(ds.num_episodes, size=n)
    t = rng.integers(0, ds.episode_lengths[e] - 1)
    k = np.minimum(t + rng.integers(min_ahead, max_ahead, size=n), ds.episode_lengths[e] - 1)
    return ds.observations[ds.episode_starts[e] + t], ds.observations[ds.episode_starts[e] + k]


@pytest.mark.parametrize(
    "cls, head", [(GCIQL, DiagGaussianHead), (NFGCIQL, ConditionalRealNVP), (GCBC, DiagGaussianHead)]
)
def test_default_actor_heads(cls, head, small_point_dataset) -> None:
    """NF-GCIQL is GCIQL with a flow actor; GCIQL and GCBC default to OGBench's Gaussian one."""
    model = cls(dataset=small_point_dataset, batch_size=32, seed=0, policy_kwargs=dict(actor_kwargs=GAUSSIAN))
    assert isinstance(model.policy.actor, head)


def test_gciql_losses_logged_and_target_critic_only_polyak(small_point_dataset) -> None:
    model = GCIQL(dataset=small_point_dataset, batch_size=32, seed=0, tau=0.1,
                  policy_kwargs=dict(value_hidden=(32, 32), actor_kwargs=GAUSSIAN))
    p = model.policy
    optimised = {id(q) for group in p.optimizer.param_groups for q in group["params"]}
    assert not any(id(q) in optimised for q in p.target_critic.parameters())
    assert all(id(q) in optimised for q in [*p.critic.parameters(), *p.value.parameters(), *p.actor.parameters()])
    start = [q.clone() for q in p.target_critic.parameters()]
    info = model.train_step()
    expected = {
        "value/value_loss", "value/v_mean", "critic/critic_loss", "critic/q_mean",
        "actor/actor_loss", "actor/adv_mean", "actor/adv_std", "actor/weight_mean",
    }
    assert expected <= set(info) and all(bool(th.isfinite(v)) for v in info.values())
    # target <- 0.9 target + 0.1 online, after the optimiser step
    for q0, qt, q in zip(start, p.target_critic.parameters(), p.critic.parameters()):
        th.testing.assert_close(qt, 0.9 * q0 + 0.1 * q)
    assert not all(th.equal(q0, qt) for q0, qt in zip(start, p.target_critic.parameters()))


def test_ddpgbc_terms_and_where_their_gradients_go(small_point_dataset) -> None:
    """The Q term is ``-mean(q) / mean(|q|)`` at the clipped mean action and moves the actor only; the BC term is
    ``-alpha * mean(log pi(a))``; the logged loss is their sum."""
    model = GCIQL(dataset=small_point_dataset, batch_size=32, seed=0, alpha=2.5, actor_loss="ddpgbc",
                  policy_kwargs=dict(value_hidden=(32, 32), actor_kwargs=GAUSSIAN))
    model.learn(1)  # builds the sampler
    p = model.policy
    batch = model.sampler.sample(32)
    s, g = p.scale_obs(batch.observations), p.scale_goal(batch.actor_goals)
    context = p.actor_context(s, g)
    q_loss, bc_loss = ddpgbc_loss(p, s, g, context, batch.actions, 2.5)
    with th.no_grad():
        mu = p.actor.deterministic(context, strategy="zero").clamp(-1, 1)
        q = p.q_values(s, mu, g).min(dim=0).values
        th.testing.assert_close(q_loss, -q.mean() / (q.abs().mean() + 1e-6))
    p.actor.eval()  # no target noise: the log-density of the dataset actions exactly
    th.testing.assert_close(bc_loss, -2.5 * p.actor.log_prob(batch.actions, context).mean().detach(), rtol=1e-5,
                            atol=1e-5)
    p.zero_grad(set_to_none=True)
    q_loss.backward()
    assert all(q.grad is None for q in p.critic.parameters()), "the Q term must not move the critic"
    assert any(q.grad is not None and q.grad.abs().sum() > 0 for q in p.actor.parameters())
    info = model.train_step()
    th.testing.assert_close(info["actor/actor_loss"], info["actor/q_loss"] + info["actor/bc_loss"])


def test_gciql_value_ranks_goals_by_distance(maze_like_dataset) -> None:
    """V(s, g) must really learn (through Q's backup of V(s', g) and the expectile of min Q_target)."""
    ds = maze_like_dataset
    model = GCIQL(
        dataset=ds,
        batch_size=256,
        learning_rate=1e-3,
        discount=0.9,
        tau=0.05,
        seed=0,
        policy_kwargs=dict(value_hidden=(128, 128), actor_kwargs=GAUSSIAN),
    )
    model.learn(300)
    s, g = (th.as_tensor(x) for x in same_episode_pairs(ds, 2000, max_ahead=20))
    with th.no_grad():
        v = model.policy.values(s, g).numpy()
    rho = spearmanr(v, -np.linalg.norm((s - g).numpy(), axis=1)).statistic
    assert rho > 0.7, f"Spearman of V with minus the distance is {rho:.3f}"
    # A smooth V fit to the one-step reward alone (no backup of V(s', g)) also ranks well but stays in [-1, 0]:
    # goals 8-20 steps away must be worth several rewards less than goals 1 step away (true gap: about 4.5-7).
    near, far = (
        np.median(model.policy.values(*(th.as_tensor(x) for x in same_episode_pairs(ds, 500, hi, lo))).detach().numpy())
        for lo, hi in ((1, 2), (8, 21))
    )
    assert near - far > 2.0, f"V(1 step) - V(8-20 steps) is {near - far:.2f}: the TD backup did not propagate"
    _, info = model.compute_losses(model.sampler.sample(1024))
    assert float(info["actor/adv_std"]) > 1e-2 and float(info["actor/ess"]) < 0.99, (
        "the AWR weights must not be uniform"
    )


def test_gcbc_action_points_toward_the_goal(maze_like_dataset) -> None:
    """Goals in every direction around states in the middle of the square: an actor that ignores the goal (or an
    untrained one) averages a cosine near 0 here, while dataset futures alone would favour the usual heading."""
    ds = maze_like_dataset
    policy_kwargs = dict(actor_kwargs=dict(hidden=(64, 64)))
    model = GCBC(dataset=ds, batch_size=256, learning_rate=1e-3, seed=0, policy_kwargs=policy_kwargs)
    rng = np.random.default_rng(0)
    s = rng.uniform(0.3, 0.7, (1000, 2)).astype(np.float32)
    angle = rng.uniform(0, 2 * np.pi, 1000)
    d = (0.25 * np.stack([np.cos(angle), np.sin(angle)], axis=1)).astype(np.float32)
    g = s + d

    def mean_cosine() -> float:
        a, _ = model.predict({"observation": s, "desired_goal": g}, deterministic=True)
        return float(((a * d).sum(1) / (np.linalg.norm(a, axis=1) * np.linalg.norm(d, axis=1) + 1e-8)).mean())

    untrained = mean_cosine()
    assert abs(untrained) < 0.3, f"an untrained actor already points at the goal ({untrained:.3f}): the test is void"
    model.learn(300)
    trained = mean_cosine()
    assert trained > 0.5, f"mean cosine of the action with g - s is {trained:.3f}"


@pytest.mark.parametrize(
    "cls, kwargs, field",
    [
        *[
            (cls, kwargs, field)
            for cls in (GCIQL, NFGCIQL, GCIVL)
            for kwargs, field in [
                (dict(discount=1.5), "discount"),
                (dict(expectile=1.0), "expectile"),
                (dict(tau=0.0), "tau"),
                (dict(alpha=-1.0), "alpha"),
                (dict(alpha=float("nan")), "alpha"),
                (dict(value_p_curgoal=0.5), "value_p_curgoal"),
                (dict(policy_kwargs=dict(actor_head="diffusion")), "actor_head"),
            ]
        ],
        (GCIQL, dict(actor_loss="ddpg"), "actor_loss"),
        (NFGCIQL, dict(actor_loss=None), "actor_loss"),
        (GCBC, dict(discount=0.0), "discount"),
        (GCBC, dict(batch_size=1.5), "batch_size"),
        (GCBC, dict(actor_p_trajgoal=0.5), "actor_p_trajgoal"),
        (GCBC, dict(policy_kwargs=dict(actor_head="diffusion")), "actor_head"),
        (GCBC, dict(policy_kwargs=dict(temperature=-1.0)), "temperature"),
    ],
)
def test_bad_arguments_are_named(cls, kwargs, field, small_point_dataset) -> None:
    with pytest.raises(ValueError, match=field):
        cls(dataset=small_point_dataset, **kwargs)


def test_named_flat_losses_against_hand_computation() -> None:
    """GCIQL's value and critic losses and GCBC's likelihood, by hand on 3 rows; a (B, 1) input is refused."""
    from sb3_nfhiql.common.algorithm.losses import bc_loss, iql_value_loss, td_critic_loss

    v, target_q = th.tensor([0.0, -1.0, -2.0]), th.tensor([-1.0, -1.0, 0.0])
    # diffs -1, 0, +2 with expectile 0.9: weights 0.1, 0.9, 0.9
    th.testing.assert_close(iql_value_loss(v, target_q, 0.9), th.tensor((0.1 * 1 + 0.9 * 0 + 0.9 * 4) / 3))
    q, backup = th.tensor([[1.0, 2.0, 3.0], [0.0, 2.0, 5.0]]), th.tensor([1.0, 1.0, 1.0])
    th.testing.assert_close(td_critic_loss(q, backup), th.tensor((0 + 1 + 4) / 3 + (1 + 1 + 16) / 3))
    th.testing.assert_close(bc_loss(th.tensor([-1.0, -2.0, -3.0])), th.tensor(2.0))
    with pytest.raises(ValueError, match=r"target_q: expected the same shape \(B,\)"):
        iql_value_loss(v.unsqueeze(-1), target_q.unsqueeze(-1), 0.9)
    with pytest.raises(ValueError, match=r"q_backup: expected shape \(B,\)"):
        td_critic_loss(q, backup.unsqueeze(-1))
    with pytest.raises(ValueError, match=r"log_prob: expected shape \(B,\)"):
        bc_loss(th.zeros(3, 1))
