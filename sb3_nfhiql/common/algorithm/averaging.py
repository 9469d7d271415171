"""Averaged policy weights: an exponential moving average of the trained policy, which is what acts.

An offline policy's success can swing by 15-40 points between checkpoints a few thousand gradient steps apart
(NF-HIQL on pointmaze-medium), so the policy a user gets would depend on where training happened to stop. The
average of the recent weights does not swing that way: it is the policy that ``predict``, evaluations, exports
and saved models act with when an algorithm is given ``ema_decay``; the optimiser keeps training the policy itself,
which the average never feeds back into.

After gradient step ``t`` every parameter of the average moves towards the trained one,

    average <- d_t * average + (1 - d_t) * trained,    d_t = min(ema_decay, (1 + t) / (10 + t)),

the warm-up ``(1 + t) / (10 + t)`` keeping the average from remembering the initial weights: it averages over
about the last ``t / 9`` steps until ``t`` reaches ``9 / (1 - ema_decay)``, then over ``1 / (1 - ema_decay)``.
Every parameter is averaged (value, goal representation, both actors), so that a hierarchical policy's subgoals and
the representation its low-level actor reads come from the same average; buffers (the input statistics) are
copied.
"""

from __future__ import annotations

import copy
from typing import Any

import torch as th

from sb3_nfhiql.common.utils import is_real


def check_ema_decay(ema_decay: Any) -> None:
    """``ema_decay``: None (no average) or a number in (0, 1).

    :raises ValueError: naming the argument, the expected and the found value
    """
    if ema_decay is not None and not (is_real(ema_decay) and 0.0 < ema_decay < 1.0):
        raise ValueError(f"ema_decay: expected None or a number in (0, 1), found {ema_decay!r}")


def averaged_copy(policy: th.nn.Module) -> th.nn.Module:
    """A copy of ``policy`` (same class, sizes and weights) without an optimiser or gradients, in eval mode."""
    optimizer = getattr(policy, "optimizer", None)
    policy.optimizer = None  # its state belongs to the trained weights
    try:
        average = copy.deepcopy(policy)
    finally:
        policy.optimizer = optimizer
    average.requires_grad_(False)
    average.set_training_mode(False)
    return average


def decay_at(ema_decay: float, step: int) -> float:
    """``d_t``: the weight of the average after gradient step ``step`` (1-based)."""
    return min(ema_decay, (1.0 + step) / (10.0 + step))


@th.no_grad()
def update_average(average: th.nn.Module, policy: th.nn.Module, ema_decay: float, step: int) -> None:
    """Move ``average``'s parameters towards ``policy``'s after gradient step ``step``."""
    th._foreach_lerp_(list(average.parameters()), [p.detach() for p in policy.parameters()],
                      1.0 - decay_at(ema_decay, step))


@th.no_grad()
def restart_average(average: th.nn.Module, policy: th.nn.Module, weights: bool) -> None:
    """Copy ``policy``'s buffers into ``average`` (the input statistics a dataset may have set), and with
    ``weights`` its parameters too (a run starting from step 0)."""
    for mine, theirs in zip(average.buffers(), policy.buffers()):
        mine.copy_(theirs)
    if weights:
        th._foreach_copy_(list(average.parameters()), [p.detach() for p in policy.parameters()])
