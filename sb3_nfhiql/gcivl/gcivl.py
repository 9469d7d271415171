"""GCIVL: goal-conditioned implicit V-learning (OGBench's ``gcivl``), a flat actor trained by AWR on an
action-free value."""

from __future__ import annotations

import os
from typing import Any, ClassVar, NamedTuple, TypeVar

import torch as th
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, Schedule

from sb3_nfhiql.common.algorithm.losses import (
    MAX_AWR_WEIGHT,
    Info,
    awr_info,
    awr_loss,
    awr_weights,
    ivl_value_info,
    ivl_value_loss,
    prefixed,
)
from sb3_nfhiql.common.algorithm.offline_algorithm import OfflineGoalAlgorithm
from sb3_nfhiql.common.data.buffers import FlatBatch, GoalSampling
from sb3_nfhiql.common.data.dataset import GoalDataset
from sb3_nfhiql.common.utils import check_non_negative, check_open_unit
from sb3_nfhiql.gcivl.policies import GCIVLPolicy

SelfGCIVL = TypeVar("SelfGCIVL", bound="GCIVL")


# ---- the losses -----------------------------------------------------------------------------------------
class GCIVLInputs(NamedTuple):
    """The scaled inputs both losses read; rows are ``B``."""

    s: th.Tensor  # s_t
    s_next: th.Tensor  # s_{t+1}
    value_goals: th.Tensor  # g of the value loss
    actor_goals: th.Tensor  # g of the actor


def scaled_inputs(p: GCIVLPolicy, batch: FlatBatch) -> GCIVLInputs:
    """The batch's observations and goals in the policy's input scaling, once for both losses."""
    return GCIVLInputs(
        s=p.scale_obs(batch.observations),
        s_next=p.scale_obs(batch.next_observations),
        value_goals=p.scale_goal(batch.value_goals),
        actor_goals=p.scale_goal(batch.actor_goals),
    )


def value_loss(
    p: GCIVLPolicy, x: GCIVLInputs, batch: FlatBatch, discount: float, expectile: float
) -> tuple[th.Tensor, Info]:
    """HIQL's action-free IQL on both heads (:func:`~sb3_nfhiql.common.algorithm.losses.ivl_value_loss`), on ``[s; g]``:

    ``q = r + gamma * m * min_i V_target_i(s', g)``, ``A = q - mean_i V_target_i(s, g)``,
    ``L_V = sum_i mean(|tau - 1(A < 0)| * (r + gamma * m * V_target_i(s', g) - V_i(s, g))^2)``.

    :param p: the policy
    :param x: the scaled inputs
    :param batch: the batch (rewards and masks, ``(B,)``)
    :param discount: ``gamma``
    :param expectile: ``tau`` of expectile regression
    """
    v = p.values(x.s, x.value_goals)
    with th.no_grad():
        # One target pass over s and s' (the goal repeated): (2, 2B), split back into two (2, B).
        target_v, target_next_v = p.values(
            th.cat([x.s, x.s_next]), th.cat([x.value_goals, x.value_goals]), target=True
        ).chunk(2, dim=-1)
    loss, adv = ivl_value_loss(v, target_v, target_next_v, batch.rewards, batch.masks, discount, expectile)
    return loss, ivl_value_info(loss, v, adv)


def actor_advantage(p: GCIVLPolicy, obs: th.Tensor, next_obs: th.Tensor, goals: th.Tensor) -> th.Tensor:
    """``A = mean_i V_i(s', g) - mean_i V_i(s, g)``, ``(B,)``: the online heads, without gradient (the actor must not
    move the value). The value has no action input: the value of the state the data's action led to stands in for
    ``Q(s, a, g)``.

    :param p: the policy
    :param obs: scaled ``s``
    :param next_obs: scaled ``s'``
    :param goals: scaled actor goals
    """
    with th.no_grad():
        v, next_v = p.values(th.cat([obs, next_obs]), th.cat([goals, goals])).mean(dim=0).chunk(2)
    return next_v - v


def actor_loss(p: GCIVLPolicy, x: GCIVLInputs, batch: FlatBatch, alpha: float) -> tuple[th.Tensor, Info]:
    """``L_pi = -mean(min(exp(alpha * A), 100) * log pi(a | s, g))`` with :func:`actor_advantage` on the actor goals
    (``alpha = 0``: behaviour cloning).

    :param p: the policy
    :param x: the scaled inputs
    :param batch: the batch (actions)
    :param alpha: the AWR inverse temperature
    """
    adv = actor_advantage(p, x.s, x.s_next, x.actor_goals)
    weights = awr_weights(adv, alpha, MAX_AWR_WEIGHT)
    loss = awr_loss(p.actor.log_prob(batch.actions, p.actor_context(x.s, x.actor_goals)), weights)
    return loss, awr_info(loss, adv, weights, p.actor.max_log_scale())


# ---- the algorithm --------------------------------------------------------------------------------------
class GCIVL(OfflineGoalAlgorithm):
    """Goal-conditioned implicit V-learning with a flat AWR actor (OGBench's ``gcivl``):

    - value: two heads ``V_i(s, g)`` on ``[s; g]`` with a Polyak target, trained by HIQL's action-free IQL loss
      (:func:`value_loss`) on the value goals;
    - actor: ``L_pi = -mean(w * log pi(a | s, g_a))``, ``w = min(exp(alpha * (V(s', g_a) - V(s, g_a))), 100)``,
      ``V`` the mean of the online heads (no gradient; ``g_a`` are the actor goals).

    It is HIQL without the hierarchy and without ``phi``, or GCIQL without the critic. The defaults are OGBench's
    (expectile 0.9, ``alpha`` 10, 3x512 networks).

    :param policy: ``"MultiInputPolicy"`` or a policy class
    :param env: optional goal env with Dict observations; training needs none
    :param dataset: a :class:`GoalDataset`, a path or a built-in dataset name (see :func:`sb3_nfhiql.load_dataset`)
    :param learning_rate: Adam's learning rate
    :param batch_size: transitions per gradient step
    :param discount: ``gamma``
    :param tau: Polyak rate of the target value heads
    :param expectile: ``tau`` of expectile regression (0.5 is mean regression)
    :param alpha: AWR inverse temperature of the actor (0: behaviour cloning)
    :param value_p_curgoal: share of value goals equal to the current state
    :param value_p_trajgoal: share of value goals from the same trajectory (geometric offset)
    :param value_p_randomgoal: share of value goals drawn from the whole dataset
    :param value_geom_sample: geometric (True) or uniform trajectory value goals
    :param actor_p_curgoal: share of actor goals equal to the current state
    :param actor_p_trajgoal: share of actor goals from the same trajectory
    :param actor_p_randomgoal: share of actor goals from the whole dataset
    :param actor_geom_sample: geometric (True) or uniform trajectory actor goals
    :param max_grad_norm: clip the global gradient norm (None: off)
    :param compile_losses: ``torch.compile`` the losses (None: where it pays; see :class:`OfflineGoalAlgorithm`)
    :param matmul_precision: float32 matmul precision of the gradient steps (``"medium"``: bfloat16 inside)
    :param keep_freed_memory: reuse freed memory rather than page-fault every step (Linux, CPU; process-wide)
    :param dataset_kwargs: arguments of ``load_dataset`` for a dataset given by path or name
    :param policy_kwargs: network sizes, ``actor_head``, ``actor_kwargs``, ... (see :class:`GCIVLPolicy`)
    :param tensorboard_log: TensorBoard folder
    :param verbose: 0 silent, 1 info
    :param device: ``"auto"``, ``"cpu"`` or ``"cuda"``
    :param seed: seed of everything random
    :param precision: ``"fp32"``, or ``"bf16"``: bfloat16 matmuls with float32 master weights (see
        :class:`~sb3_nfhiql.common.algorithm.offline_algorithm.OfflineGoalAlgorithm`)
    :param ema_decay: act with an exponential moving average of the weights of this decay (None: the trained
        weights act; see :class:`~sb3_nfhiql.common.algorithm.offline_algorithm.OfflineGoalAlgorithm`)
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {"MultiInputPolicy": GCIVLPolicy}
    policy: GCIVLPolicy

    def __init__(
        self,
        policy: str | type[GCIVLPolicy] = "MultiInputPolicy",
        env: GymEnv | str | None = None,
        dataset: str | os.PathLike | GoalDataset | None = None,
        learning_rate: float | Schedule = 3e-4,
        batch_size: int = 1024,
        discount: float = 0.99,
        tau: float = 0.005,
        expectile: float = 0.9,
        alpha: float = 10.0,
        value_p_curgoal: float = 0.2,
        value_p_trajgoal: float = 0.5,
        value_p_randomgoal: float = 0.3,
        value_geom_sample: bool = True,
        actor_p_curgoal: float = 0.0,
        actor_p_trajgoal: float = 1.0,
        actor_p_randomgoal: float = 0.0,
        actor_geom_sample: bool = False,
        max_grad_norm: float | None = None,
        compile_losses: bool | None = None,
        matmul_precision: str | None = None,
        keep_freed_memory: bool = True,
        dataset_kwargs: dict[str, Any] | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        tensorboard_log: str | None = None,
        verbose: int = 0,
        device: th.device | str = "auto",
        seed: int | None = None,
        precision: str = "fp32",
        ema_decay: float | None = None,
        _init_setup_model: bool = True,
    ) -> None:
        check_open_unit(tau=tau, expectile=expectile)
        check_non_negative(alpha=alpha)
        sampling = GoalSampling(
            discount=discount,
            value_p_curgoal=value_p_curgoal,
            value_p_trajgoal=value_p_trajgoal,
            value_p_randomgoal=value_p_randomgoal,
            value_geom_sample=value_geom_sample,
            actor_p_curgoal=actor_p_curgoal,
            actor_p_trajgoal=actor_p_trajgoal,
            actor_p_randomgoal=actor_p_randomgoal,
            actor_geom_sample=actor_geom_sample,
        )
        super().__init__(
            policy,
            env,
            dataset,
            learning_rate,
            batch_size,
            sampling,
            policy_kwargs=policy_kwargs,
            max_grad_norm=max_grad_norm,
            compile_losses=compile_losses,
            matmul_precision=matmul_precision,
            keep_freed_memory=keep_freed_memory,
            dataset_kwargs=dataset_kwargs,
            tensorboard_log=tensorboard_log,
            verbose=verbose,
            device=device,
            seed=seed,
            precision=precision,
            ema_decay=ema_decay,
        )
        self.discount, self.tau, self.expectile, self.alpha = discount, tau, expectile, alpha
        if _init_setup_model:
            self._setup_model()

    def compute_losses(self, batch: FlatBatch) -> tuple[th.Tensor, Info]:
        """``L_V + L_pi`` of one batch, logged as ``value/*`` and ``actor/*``; every row term is ``(B,)`` (or
        ``(2, B)`` per head)."""
        x = scaled_inputs(self.policy, batch)
        v_loss, v_info = value_loss(self.policy, x, batch, self.discount, self.expectile)
        pi_loss, pi_info = actor_loss(self.policy, x, batch, self.alpha)
        return v_loss + pi_loss, {**prefixed("value", v_info), **prefixed("actor", pi_info)}

    def target_networks(self) -> list[tuple[th.nn.Module, th.nn.Module]]:
        return [(self.policy.value, self.policy.target_value)]

    def learn(
        self: SelfGCIVL,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 1000,
        tb_log_name: str = "GCIVL",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfGCIVL:
        return super().learn(total_timesteps, callback, log_interval, tb_log_name, reset_num_timesteps, progress_bar)
