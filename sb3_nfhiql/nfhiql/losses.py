"""NF-HIQL's three losses, each a short function over one set of batched network passes (docs/DESIGN.md, "The
method").

:func:`hiql_passes` evaluates ``phi`` and the value heads once per distinct input, in batched calls: one with
gradient (the value loss), the rest without. The loss functions read the named fields of its result.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

import torch as th

from sb3_nfhiql.common.algorithm.losses import (
    MAX_AWR_WEIGHT,
    Info,
    awr_info,
    awr_loss,
    awr_weights,
    ivl_value_info,
    ivl_value_loss,
)
from sb3_nfhiql.common.data.buffers import HierarchicalBatch

if TYPE_CHECKING:
    from sb3_nfhiql.nfhiql.policies import NFHIQLPolicy


class HIQLPasses(NamedTuple):
    """What the three losses read; rows are ``B``, value heads ``(2, B)``. Inputs are scaled."""

    s: th.Tensor  # s_t
    high_goals: th.Tensor  # g of the high-level policy
    v: th.Tensor  # V_i(s, g_value), online heads, with gradient
    target_v: th.Tensor  # V_target_i(s, g_value)
    target_next_v: th.Tensor  # V_target_i(s', g_value)
    low_adv: th.Tensor  # V(s', s_{t+k}) - V(s, s_{t+k})
    high_adv: th.Tensor  # V(s_{t+k}, g) - V(s, g)
    low_subgoal: th.Tensor  # the subgoal the low-level policy sees: phi(s, s_{t+k}) or the standardised goal view
    high_target: th.Tensor  # the subgoal the high-level policy must propose


def hiql_passes(p: NFHIQLPolicy, batch: HierarchicalBatch) -> HIQLPasses:
    """Every ``phi`` and ``V`` evaluation of one batch. Actor advantages use the mean of the two online heads."""
    s, s_next = p.scale_obs(batch.observations), p.scale_obs(batch.next_observations)
    s_k = p.scale_obs(batch.high_actor_target_observations)
    goals = (batch.value_goals, batch.low_actor_goals, batch.high_actor_goals)
    g_value, g_low, g_high = (p.scale_goal(g) for g in goals)
    latent = p.subgoal_space == "rep"

    rep_value = p.goal_rep(s, g_value)
    v = p.values(s, rep_value)
    with th.no_grad():
        # One goal_rep call over the stacked inputs; phi(s, s_{t+k}) only where it is the high-level target.
        pairs = [(s_next, g_value), (s, g_low), (s_next, g_low), (s, g_high), (s_k, g_high)]
        if latent:
            pairs.append((s, p.scale_goal(batch.high_actor_targets)))
        reps = p.goal_rep(th.cat([o for o, _ in pairs]), th.cat([g for _, g in pairs])).chunk(len(pairs))
        rep_next_value, rep_low, rep_next_low, rep_high, rep_k_high = reps[:5]
        target_v, target_next_v = p.values(
            th.cat([s, s_next]), th.cat([rep_value.detach(), rep_next_value]), target=True
        ).chunk(2, dim=-1)
        v_low, v_next_low, v_high, v_k_high = (
            p.values(th.cat([s, s_next, s, s_k]), th.cat([rep_low, rep_next_low, rep_high, rep_k_high]))
            .mean(dim=0)
            .chunk(4)
        )
        if latent:
            low_subgoal, high_target = rep_low, reps[5]
        else:
            low_subgoal, high_target = p.state_subgoal(batch.low_actor_goals), p.state_subgoal(batch.high_actor_targets)
    return HIQLPasses(
        s=s,
        high_goals=g_high,
        v=v,
        target_v=target_v,
        target_next_v=target_next_v,
        low_adv=v_next_low - v_low,
        high_adv=v_k_high - v_high,
        low_subgoal=low_subgoal,
        high_target=high_target,
    )


def value_loss(x: HIQLPasses, batch: HierarchicalBatch, discount: float, expectile: float) -> tuple[th.Tensor, Info]:
    """Action-free IQL on both heads:

    ``q = r + gamma * m * min_i V_target_i(s', g)``, ``A = q - mean_i V_target_i(s, g)``,
    ``L_V = sum_i mean(|tau - 1(A < 0)| * (r + gamma * m * V_target_i(s', g) - V_i(s, g))^2)``.
    """
    loss, adv = ivl_value_loss(x.v, x.target_v, x.target_next_v, batch.rewards, batch.masks, discount, expectile)
    return loss, ivl_value_info(loss, x.v, adv)


def high_actor_loss(p: NFHIQLPolicy, x: HIQLPasses, alpha: float) -> tuple[th.Tensor, Info]:
    """``L_h = -mean(min(exp(beta_h * A_h), 100) * log pi_h(z_target | s, g))``,
    ``A_h = V(s_{t+k}, g) - V(s, g)``, ``z_target = phi(s, s_{t+k})`` (or the goal view of ``s_{t+k}``)."""
    weights = awr_weights(x.high_adv, alpha, MAX_AWR_WEIGHT)
    loss = awr_loss(p.high_actor.log_prob(x.high_target, p.high_context(x.s, x.high_goals)), weights)
    return loss, awr_info(loss, x.high_adv, weights, p.high_actor.max_log_scale())


def low_actor_loss(p: NFHIQLPolicy, x: HIQLPasses, batch: HierarchicalBatch, alpha: float) -> tuple[th.Tensor, Info]:
    """``L_l = -mean(min(exp(beta_l * A_l), 100) * log pi_l(a | s, z))``,
    ``A_l = V(s', s_{t+k}) - V(s, s_{t+k})``, ``z = phi(s, s_{t+k})`` (or the goal view of ``s_{t+k}``)."""
    weights = awr_weights(x.low_adv, alpha, MAX_AWR_WEIGHT)
    loss = awr_loss(p.low_actor.log_prob(batch.actions, p.low_context(x.s, x.low_subgoal)), weights)
    return loss, awr_info(loss, x.low_adv, weights, p.low_actor.max_log_scale())
