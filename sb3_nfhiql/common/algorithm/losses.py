"""The losses, written as the paper's equations. Every tensor that enters them is shape ``(B,)`` or ``(heads, B)``.

A ``(B, 1)`` value against ``(B,)`` rewards would broadcast the TD target to ``(B, B)`` and collapse ``V`` to a
constant (docs/DESIGN.md), so each function checks the shapes it is given.
"""

from __future__ import annotations

import torch as th

#: detached tensors to log, by name
Info = dict[str, th.Tensor]


def _check_rows(name: str, x: th.Tensor, batch: int) -> None:
    if x.shape[-1] != batch or x.dim() > 2:
        raise ValueError(f"{name}: expected shape (B,) or (heads, B) with B={batch}, found {tuple(x.shape)}")


def expectile_weight(adv: th.Tensor, expectile: float) -> th.Tensor:
    """``|tau - 1(adv < 0)|``: the asymmetric weight of expectile regression."""
    return (expectile - (adv < 0).to(adv.dtype)).abs()


def ivl_value_loss(
    v: th.Tensor,
    target_v: th.Tensor,
    target_next_v: th.Tensor,
    rewards: th.Tensor,
    masks: th.Tensor,
    discount: float,
    expectile: float,
) -> tuple[th.Tensor, th.Tensor]:
    """Action-free IQL with two heads (HIQL's value loss).

    ``q = r + gamma * mask * min_i V_target_i(s', g)``, ``adv = q - mean_i V_target_i(s, g)``,
    ``L = sum_i mean(|tau - 1(adv < 0)| * (r + gamma * mask * V_target_i(s', g) - V_i(s, g))^2)``.

    :param v: online heads ``V_i(s, g)``, ``(heads, B)``
    :param target_v: target heads ``V_target_i(s, g)``, ``(heads, B)``
    :param target_next_v: target heads ``V_target_i(s', g)``, ``(heads, B)``
    :param rewards: ``(B,)``
    :param masks: ``(B,)``
    :return: the loss and ``adv`` ``(B,)``
    """
    batch = rewards.shape[0]
    for name, x in (("v", v), ("target_v", target_v), ("target_next_v", target_next_v), ("masks", masks)):
        _check_rows(name, x, batch)
    if rewards.dim() != 1:
        raise ValueError(f"rewards: expected shape (B,), found {tuple(rewards.shape)}")
    q = rewards + discount * masks * target_next_v.min(dim=0).values
    adv = q - target_v.mean(dim=0)
    q_i = rewards + discount * masks * target_next_v
    loss = (expectile_weight(adv, expectile) * (q_i - v).square()).mean(dim=-1).sum()
    return loss, adv


def iql_value_loss(v: th.Tensor, target_q: th.Tensor, expectile: float) -> th.Tensor:
    """IQL's value: ``L_V = mean(|tau - 1(q - V < 0)| * (q - V(s, g))^2)``, ``q = min_i Q_target_i(s, a, g)``.

    :param v: ``V(s, g)``, ``(B,)``
    :param target_q: ``q``, ``(B,)`` (no gradient)
    """
    if v.dim() != 1 or target_q.shape != v.shape:
        raise ValueError(f"v, target_q: expected the same shape (B,), found {tuple(v.shape)}, {tuple(target_q.shape)}")
    diff = target_q - v
    return (expectile_weight(diff, expectile) * diff.square()).mean()


def td_critic_loss(q: th.Tensor, q_backup: th.Tensor) -> th.Tensor:
    """IQL's critic: ``L_Q = sum_i mean((Q_i(s, a, g) - (r + gamma * mask * V(s', g)))^2)``.

    :param q: ``Q_i(s, a, g)``, ``(heads, B)``
    :param q_backup: the TD target ``(B,)`` (no gradient)
    """
    if q_backup.dim() != 1:
        raise ValueError(f"q_backup: expected shape (B,), found {tuple(q_backup.shape)}")
    _check_rows("q", q, q_backup.shape[0])
    return (q - q_backup).square().mean(dim=-1).sum()


def bc_loss(log_prob: th.Tensor) -> th.Tensor:
    """Behaviour cloning: ``L = -mean(log pi(a_t | s_t, g))``.

    :param log_prob: ``(B,)``
    """
    if log_prob.dim() != 1:
        raise ValueError(f"log_prob: expected shape (B,), found {tuple(log_prob.shape)}")
    return -log_prob.mean()


def ivl_value_info(loss: th.Tensor, v: th.Tensor, adv: th.Tensor) -> Info:
    """What an IVL value logs (HIQL, NF-HIQL, GCIVL): the loss, the online heads' mean and spread, the mean of the
    target's advantage.

    :param loss: the loss of :func:`ivl_value_loss`
    :param v: online heads ``V_i(s, g)``, ``(heads, B)``
    :param adv: the advantage :func:`ivl_value_loss` returned, ``(B,)``
    """
    v = v.detach()
    return {"value_loss": loss.detach(), "v_mean": v.mean(), "v_std": v.std(), "adv_mean": adv.mean()}


# The clip of the AWR weights (HIQL, OGBench, the paper): exp(alpha * A) <= 100.
MAX_AWR_WEIGHT = 100.0


def awr_weights(adv: th.Tensor, alpha: float, max_weight: float = MAX_AWR_WEIGHT) -> th.Tensor:
    """``w = min(exp(alpha * A), max_weight)``."""
    return th.exp(alpha * adv).clamp_max(max_weight)


def awr_loss(log_prob: th.Tensor, weights: th.Tensor) -> th.Tensor:
    """Advantage-weighted maximum likelihood: ``-mean(w * log pi(x | c))``."""
    _check_rows("log_prob", log_prob, weights.shape[0])
    if log_prob.shape != weights.shape:
        raise ValueError(
            f"log_prob: expected the shape of the weights {tuple(weights.shape)}, found {tuple(log_prob.shape)}"
        )
    return -(weights * log_prob).mean()


def weight_stats(weights: th.Tensor, max_weight: float) -> dict[str, th.Tensor]:
    """Mean, share clipped at ``max_weight`` and effective sample size ``(sum w)^2 / (B sum w^2)`` (1 = uniform)."""
    return {
        "weight_mean": weights.mean(),
        "weight_clipped": (weights >= max_weight).to(weights.dtype).mean(),
        "ess": weights.sum().square() / (weights.numel() * weights.square().sum()),
    }


def awr_info(loss: th.Tensor, adv: th.Tensor, weights: th.Tensor, max_log_scale: th.Tensor) -> Info:
    """What an AWR actor logs: its loss, the advantages' mean and spread, :func:`weight_stats` and the head's
    largest log-scale.

    :param loss: the actor's loss
    :param adv: the advantages ``(B,)`` (detached)
    :param weights: their AWR weights ``(B,)``
    :param max_log_scale: the head's ``max_log_scale()``
    """
    return {
        "actor_loss": loss.detach(),
        "adv_mean": adv.mean(),
        "adv_std": adv.std(),
        **weight_stats(weights, MAX_AWR_WEIGHT),
        "max_log_scale": max_log_scale,
    }


def prefixed(prefix: str, info: Info) -> Info:
    """``{"prefix/key": value}``: one log section per loss, as OGBench logs them."""
    return {f"{prefix}/{key}": value for key, value in info.items()}
