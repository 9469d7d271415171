"""GCIVL beyond the algorithm contract (tests/test_contract.py: training, save/load, predict, export, resume, bad
input, SB3 compatibility): its value loss on a hand-made batch, the actor's advantage and weights, and that the
value really learns."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch as th
from scipy.stats import spearmanr

from sb3_nfhiql import GCIVL, DiagGaussianHead
from sb3_nfhiql.common.data.buffers import FlatBatch
from sb3_nfhiql.gcivl.gcivl import GCIVLInputs, actor_advantage, actor_loss, scaled_inputs, value_loss

from conftest import point_dataset

SMALL = dict(value_hidden=(32, 32), actor_kwargs=dict(hidden=(32, 32)))


class TablePolicy:
    """A stand-in for :class:`GCIVLPolicy` whose value heads are tables keyed by the (1-D) ``(s, g)`` of a row: a
    loss that reads the wrong states, goals or heads (target for online) finds no entry.

    :param online: ``(s, g) -> (V_1, V_2)`` of the online heads, returned with gradient (:attr:`v`)
    :param target: ``(s, g) -> (V_1, V_2)`` of the target heads
    :param log_prob: what the actor's ``log_prob`` returns
    """

    def __init__(self, online: dict, target: dict | None = None, log_prob: list[float] | None = None) -> None:
        self.keys = list(online)
        self.v = th.tensor([online[k] for k in self.keys]).T.contiguous().requires_grad_(True)  # (2, entries)
        self.target = target or {}
        self.actor = self
        self._log_prob = th.tensor(log_prob or []).requires_grad_(True)

    def values(self, obs: th.Tensor, goal: th.Tensor, target: bool = False) -> th.Tensor:
        rows = [(float(o[0]), float(g[0])) for o, g in zip(obs, goal)]
        if target:
            return th.tensor([self.target[r] for r in rows]).T
        return self.v[:, [self.keys.index(r) for r in rows]]

    # the actor's interface
    def actor_context(self, obs: th.Tensor, goal: th.Tensor) -> th.Tensor:
        return th.cat([obs, goal], dim=-1)

    def log_prob(self, actions: th.Tensor, context: th.Tensor) -> th.Tensor:
        return self._log_prob

    def max_log_scale(self) -> th.Tensor:
        return th.tensor(0.0)


def column(*xs: float) -> th.Tensor:
    return th.tensor(xs).unsqueeze(-1)


def table_batch(s: th.Tensor, rewards: list[float], masks: list[float]) -> FlatBatch:
    n = len(s)
    return FlatBatch(
        observations=s, next_observations=s + 10, actions=th.zeros(n, 2), value_goals=th.full((n, 1), 100.0),
        rewards=th.tensor(rewards), masks=th.tensor(masks), actor_goals=th.full((n, 1), 200.0),
    )


def table_inputs(batch: FlatBatch) -> GCIVLInputs:
    # the identity scaling: the tables are keyed by the raw values
    return GCIVLInputs(batch.observations, batch.next_observations, batch.value_goals, batch.actor_goals)


def small_model(**kwargs) -> GCIVL:
    kwargs.setdefault("policy_kwargs", SMALL)
    return GCIVL(dataset=point_dataset(num_episodes=6, length=41), batch_size=64, seed=0, device="cpu", **kwargs)


# ---- the value loss -------------------------------------------------------------------------------------
def test_value_loss_equals_a_hand_computation() -> None:
    """Three rows, gamma 0.5, expectile 0.9. Per row: q = r + gamma m min_i V_target_i(s', g),
    A = q - mean_i V_target_i(s, g), and head i regresses r + gamma m V_target_i(s', g) with weight |0.9 - 1(A < 0)|.

    row 0: q = -1 + 0.5 * -1.0 = -1.5, A = -1.5 - 0.1 = -1.6 (weight 0.1); targets -1.25, -1.5; errors -1.25, -2.0
    row 1: q = -1 + 0.5 * -2.0 = -2.0, A = -2.0 + 1.0 = -1.0 (weight 0.1); targets -1.5, -2.0; errors -0.5, -1.5
    row 2 (at the goal, mask 0): q = 0, A = 0 + 2.2 = 2.2 (weight 0.9); targets 0, 0; errors 2.0, 1.5
    L = [0.1 (1.5625 + 4) + 0.1 (0.25 + 2.25) + 0.9 (4 + 2.25)] / 3 = 6.43125 / 3 = 2.14375
    """
    online = {(0.0, 100.0): (0.0, 0.5), (1.0, 100.0): (-1.0, -0.5), (2.0, 100.0): (-2.0, -1.5)}
    target = {
        (0.0, 100.0): (0.2, 0.0), (1.0, 100.0): (-1.2, -0.8), (2.0, 100.0): (-2.0, -2.4),  # V_target(s, g)
        (10.0, 100.0): (-0.5, -1.0), (11.0, 100.0): (-1.0, -2.0), (12.0, 100.0): (0.0, 0.0),  # V_target(s', g)
    }
    p = TablePolicy(online, target)
    batch = table_batch(column(0.0, 1.0, 2.0), rewards=[-1.0, -1.0, 0.0], masks=[1.0, 1.0, 0.0])
    loss, info = value_loss(p, table_inputs(batch), batch, discount=0.5, expectile=0.9)
    assert float(loss.detach()) == pytest.approx(2.14375, abs=1e-6)
    assert float(info["value_loss"]) == pytest.approx(2.14375, abs=1e-6)
    assert float(info["adv_mean"]) == pytest.approx((-1.6 - 1.0 + 2.2) / 3, abs=1e-6)
    assert float(info["v_mean"]) == pytest.approx(-4.5 / 6, abs=1e-6)
    # dL/dV_i = -2 w (target_i - V_i) / B: only the online heads get a gradient (the targets are constants)
    loss.backward()
    expected = -2 / 3 * th.tensor([[0.1 * -1.25, 0.1 * -0.5, 0.9 * 2.0], [0.1 * -2.0, 0.1 * -1.5, 0.9 * 1.5]])
    th.testing.assert_close(p.v.grad, expected)


def test_value_loss_refuses_rows_that_would_broadcast() -> None:
    p = TablePolicy({(0.0, 100.0): (0.0, 0.0)}, {(0.0, 100.0): (0.0, 0.0), (10.0, 100.0): (0.0, 0.0)})
    batch = table_batch(column(0.0), rewards=[-1.0], masks=[1.0])
    with pytest.raises(ValueError, match=r"rewards: expected shape \(B,\)"):
        value_loss(p, table_inputs(batch), batch._replace(rewards=batch.rewards[:, None]), 0.9, 0.9)


# ---- the actor ------------------------------------------------------------------------------------------
def test_actor_weights_are_exp_alpha_advantage_clipped_at_100() -> None:
    """A = mean_i V_i(s', g_a) - mean_i V_i(s, g_a) of the online heads (the stand-in has no target entry for the
    actor goal); with alpha 10 the advantages -0.1, 0, 0.2, 0.5 weigh e^-1, 1, e^2 and 100 (not e^5)."""
    adv = [-0.1, 0.0, 0.2, 0.5]
    online = {}
    for i, a in enumerate(adv):
        online[(float(i), 200.0)] = (0.3 + i, -0.3 - i)  # mean 0
        online[(10.0 + i, 200.0)] = (a + 0.4, a - 0.4)  # mean a
    log_prob = [-1.0, -2.0, -0.5, -3.0]
    p = TablePolicy(online, log_prob=log_prob)
    batch = table_batch(column(0.0, 1.0, 2.0, 3.0), rewards=[-1.0] * 4, masks=[1.0] * 4)
    loss, info = actor_loss(p, table_inputs(batch), batch, alpha=10.0)
    weights = [math.exp(-1.0), 1.0, math.exp(2.0), 100.0]
    assert float(loss.detach()) == pytest.approx(-sum(w * lp for w, lp in zip(weights, log_prob)) / 4, rel=1e-6)
    assert float(info["weight_clipped"]) == 0.25 and float(info["weight_mean"]) == pytest.approx(sum(weights) / 4)
    assert float(info["adv_mean"]) == pytest.approx(sum(adv) / 4, abs=1e-6)
    assert {"actor_loss", "adv_std", "ess", "max_log_scale"} <= set(info)
    loss.backward()
    assert p.v.grad is None, "the advantage must carry no gradient into the value"
    th.testing.assert_close(p._log_prob.grad, -th.tensor(weights) / 4)


def test_actor_advantage_is_of_the_online_heads_without_gradient() -> None:
    model = small_model()
    p = model.policy
    with th.no_grad():  # a target that differs from the online heads, so that reading it would show
        for q in p.target_value.parameters():
            q.add_(0.5 * th.randn_like(q))
    batch = model.sampler.sample(64)
    x = scaled_inputs(p, batch)
    adv = actor_advantage(p, x.s, x.s_next, x.actor_goals)
    assert adv.shape == (64,) and not adv.requires_grad
    with th.no_grad():
        online = p.values(x.s_next, x.actor_goals).mean(0) - p.values(x.s, x.actor_goals).mean(0)
        target = p.values(x.s_next, x.actor_goals, target=True).mean(0) - p.values(x.s, x.actor_goals, True).mean(0)
    th.testing.assert_close(adv, online)
    assert not th.allclose(adv, target, atol=1e-3)
    # The actor's loss moves the actor alone...
    loss, _ = actor_loss(p, x, batch, alpha=3.0)
    loss.backward()
    assert all(q.grad is None for q in p.value.parameters())
    assert all(q.grad is not None for q in p.actor.parameters())
    # ...so the full loss gives the value exactly the value loss's gradient.
    p.optimizer.zero_grad(set_to_none=True)
    value_loss(p, x, batch, model.discount, model.expectile)[0].backward()
    alone = [q.grad.clone() for q in p.value.parameters()]
    p.optimizer.zero_grad(set_to_none=True)
    model.compute_losses(batch)[0].backward()
    for a, q in zip(alone, p.value.parameters()):
        th.testing.assert_close(q.grad, a, rtol=0, atol=0)


def test_alpha_zero_is_behaviour_cloning() -> None:
    model = small_model(alpha=0.0)
    p = model.policy
    batch = model.sampler.sample(64)
    x = scaled_inputs(p, batch)
    loss, info = actor_loss(p, x, batch, alpha=0.0)
    bc = -p.actor.log_prob(batch.actions, p.actor_context(x.s, x.actor_goals)).mean()
    assert th.equal(loss, bc)
    assert float(info["weight_mean"]) == 1.0 and float(info["ess"]) == pytest.approx(1.0)


# ---- the algorithm --------------------------------------------------------------------------------------
def test_losses_logged_and_only_the_target_value_is_polyak_averaged() -> None:
    model = small_model(tau=0.1)
    p = model.policy
    optimised = {id(q) for group in p.optimizer.param_groups for q in group["params"]}
    assert not any(id(q) in optimised for q in p.target_value.parameters())
    assert all(id(q) in optimised for q in [*p.value.parameters(), *p.actor.parameters()])
    assert not hasattr(p, "critic") and not hasattr(p, "goal_rep"), "GCIVL has no critic and no goal representation"
    start = [q.clone() for q in p.target_value.parameters()]
    info = model.train_step()
    expected = {
        "value/value_loss", "value/v_mean", "value/v_std", "value/adv_mean", "actor/actor_loss", "actor/adv_mean",
        "actor/adv_std", "actor/weight_mean", "actor/weight_clipped", "actor/ess", "actor/max_log_scale",
    }
    assert set(info) == expected and all(bool(th.isfinite(v)) for v in info.values())
    # target <- 0.9 target + 0.1 online, after the optimiser step
    for q0, qt, q in zip(start, p.target_value.parameters(), p.value.parameters()):
        th.testing.assert_close(qt, 0.9 * q0 + 0.1 * q)


def test_defaults_are_ogbenchs() -> None:
    model = GCIVL(_init_setup_model=False)
    assert (model.discount, model.tau, model.expectile, model.alpha) == (0.99, 0.005, 0.9, 10.0)
    assert (model.learning_rate, model.batch_size) == (3e-4, 1024)
    s = model.sampling
    assert (s.value_p_curgoal, s.value_p_trajgoal, s.value_p_randomgoal, s.value_geom_sample) == (0.2, 0.5, 0.3, True)
    assert (s.actor_p_curgoal, s.actor_p_trajgoal, s.actor_p_randomgoal, s.actor_geom_sample) == (0.0, 1.0, 0.0, False)
    p = small_model(policy_kwargs={}).policy
    assert p.value_hidden == (512, 512, 512) and p.value_layer_norm
    assert isinstance(p.actor, DiagGaussianHead) and p.actor.log_std is None  # OGBench's constant std
    assert [m.out_features for m in p.actor.trunk if isinstance(m, th.nn.Linear)] == [512, 512, 512]


def test_a_short_learn_makes_the_value_loss_fall_and_rank_goals() -> None:
    ds = point_dataset(num_episodes=20, length=101, seed=1)
    model = GCIVL(dataset=ds, batch_size=256, learning_rate=1e-3, discount=0.9, tau=0.05, seed=0, device="cpu",
                  policy_kwargs=dict(value_hidden=(64, 64), actor_kwargs=dict(hidden=(32, 32))))
    batches = [model.sampler.sample(1024) for _ in range(2)]

    def held_out_loss() -> float:
        p = model.policy
        with th.no_grad():
            losses = [value_loss(p, scaled_inputs(p, b), b, model.discount, model.expectile)[0] for b in batches]
        return float(sum(losses)) / len(losses)

    before = held_out_loss()
    model.learn(200)
    after = held_out_loss()
    assert after < 0.25 * before, f"value loss {before:.3f} -> {after:.3f}"
    # The loss could also fall by fitting the one-step reward alone: V must rank goals by temporal distance and be
    # worth several rewards less for far goals than for near ones (the TD backup propagated).
    rng = np.random.default_rng(0)
    e = rng.integers(ds.num_episodes, size=1000)
    t = rng.integers(0, ds.episode_lengths[e] - 1)
    k = np.minimum(t + rng.integers(0, 20, size=1000), ds.episode_lengths[e] - 1)
    s, g = (th.as_tensor(ds.observations[ds.episode_starts[e] + i]) for i in (t, k))
    p = model.policy
    with th.no_grad():
        v = p.values(p.scale_obs(s), p.scale_goal(g)).mean(0).numpy()
    rho = spearmanr(v, -(k - t)).statistic
    assert rho > 0.5, f"Spearman of V with minus the temporal distance is {rho:.3f}"
    near, far = np.median(v[k - t <= 1]), np.median(v[k - t >= 8])
    assert near - far > 1.5, f"V(<= 1 step) - V(>= 8 steps) is {near - far:.2f}"
