"""NF-HIQL: HIQL with both policies as conditional RealNVP flows, trained by advantage-weighted maximum likelihood."""

from __future__ import annotations

import os
from typing import Any, ClassVar, TypeVar

import torch as th
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, Schedule

from sb3_nfhiql.common.algorithm.losses import Info, prefixed
from sb3_nfhiql.common.algorithm.offline_algorithm import OfflineGoalAlgorithm
from sb3_nfhiql.common.data.buffers import (
    GoalRelabelSampler,
    HierarchicalBatch,
    HierarchicalGoalSampling,
    HierarchicalRelabelSampler,
)
from sb3_nfhiql.common.data.dataset import GoalDataset
from sb3_nfhiql.common.utils import check_non_negative, check_open_unit
from sb3_nfhiql.nfhiql.losses import high_actor_loss, hiql_passes, low_actor_loss, value_loss
from sb3_nfhiql.nfhiql.policies import NFHIQLPolicy

#: far above any goal representation in use (OGBench: 10): a larger one is a typo or a hostile file
MAX_REP_DIM = 4096

SelfNFHIQL = TypeVar("SelfNFHIQL", bound="NFHIQL")


class NFHIQL(OfflineGoalAlgorithm):
    """NF-HIQL (and, with Gaussian heads, HIQL): offline hierarchical goal-conditioned RL.

    One value function ``V(s, g)`` on HIQL's goal representation ``phi``, trained by action-free IQL; a high-level
    policy ``pi_h(z | s, g)`` proposing the subgoal ``z = phi(s, s_{t+k})`` and a low-level policy ``pi_l(a | s, z)``,
    both trained by advantage-weighted maximum likelihood.

    :param policy: ``"MultiInputPolicy"`` or a policy class
    :param env: optional goal env with Dict observations; training needs none
    :param dataset: a :class:`GoalDataset`, a path or a built-in dataset name (see :func:`sb3_nfhiql.load_dataset`)
    :param learning_rate: Adam's learning rate
    :param batch_size: transitions per gradient step
    :param discount: ``gamma``
    :param tau: Polyak rate of the target value heads
    :param expectile: ``tau`` of expectile regression (0.5 is mean regression)
    :param high_alpha: AWR inverse temperature ``beta_h`` of the high-level policy
    :param low_alpha: AWR inverse temperature ``beta_l`` of the low-level policy
    :param subgoal_steps: ``k``, how far ahead subgoals lie
    :param rep_dim: size of ``phi``
    :param subgoal_space: ``"rep"`` (phi, HIQL) or ``"state"`` (standardised raw goal view, the paper authors' code)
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
    :param policy_kwargs: network sizes, head settings, ``subgoal_update_interval``, ... (see :class:`NFHIQLPolicy`)
    :param tensorboard_log: TensorBoard folder
    :param verbose: 0 silent, 1 info
    :param device: ``"auto"``, ``"cpu"`` or ``"cuda"``
    :param seed: seed of everything random
    :param precision: ``"fp32"``, or ``"bf16"``: bfloat16 matmuls with float32 master weights (see
        :class:`~sb3_nfhiql.common.algorithm.offline_algorithm.OfflineGoalAlgorithm`)
    :param ema_decay: act with an exponential moving average of the weights of this decay (None: the trained
        weights act; see :class:`~sb3_nfhiql.common.algorithm.offline_algorithm.OfflineGoalAlgorithm`)
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {"MultiInputPolicy": NFHIQLPolicy}
    policy: NFHIQLPolicy
    sampler_class: ClassVar[type[GoalRelabelSampler]] = HierarchicalRelabelSampler

    def __init__(
        self,
        policy: str | type[NFHIQLPolicy] = "MultiInputPolicy",
        env: GymEnv | str | None = None,
        dataset: str | os.PathLike | GoalDataset | None = None,
        learning_rate: float | Schedule = 3e-4,
        batch_size: int = 1024,
        discount: float = 0.99,
        tau: float = 0.005,
        expectile: float = 0.7,
        high_alpha: float = 3.0,
        low_alpha: float = 3.0,
        subgoal_steps: int = 25,
        rep_dim: int = 10,
        subgoal_space: str = "rep",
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
        check_non_negative(high_alpha=high_alpha, low_alpha=low_alpha)
        if not (isinstance(rep_dim, int) and not isinstance(rep_dim, bool) and 1 <= rep_dim <= MAX_REP_DIM):
            raise ValueError(f"rep_dim: expected an integer in [1, {MAX_REP_DIM}], found {rep_dim!r}")
        sampling = HierarchicalGoalSampling(
            discount=discount,
            subgoal_steps=subgoal_steps,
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
        self.discount, self.tau, self.expectile = discount, tau, expectile
        self.high_alpha, self.low_alpha = high_alpha, low_alpha
        self.subgoal_steps, self.rep_dim, self.subgoal_space = subgoal_steps, rep_dim, subgoal_space
        if _init_setup_model:
            self._setup_model()

    def _policy_args(self) -> dict[str, Any]:
        return dict(rep_dim=self.rep_dim, subgoal_space=self.subgoal_space, **self.policy_kwargs)

    # ---- the losses -------------------------------------------------------------------------------------
    def compute_losses(self, batch: HierarchicalBatch) -> tuple[th.Tensor, Info]:
        """``L_V + L_h + L_l`` of one batch (:mod:`sb3_nfhiql.nfhiql.losses`), logged as ``value/*``,
        ``high_actor/*`` and ``low_actor/*``."""
        passes = hiql_passes(self.policy, batch)
        v_loss, v_info = value_loss(passes, batch, self.discount, self.expectile)
        high_loss, high_info = high_actor_loss(self.policy, passes, self.high_alpha)
        low_loss, low_info = low_actor_loss(self.policy, passes, batch, self.low_alpha)
        info = {**prefixed("value", v_info), **prefixed("high_actor", high_info), **prefixed("low_actor", low_info)}
        return v_loss + high_loss + low_loss, info

    def target_networks(self) -> list[tuple[th.nn.Module, th.nn.Module]]:
        return [(self.policy.value, self.policy.target_value)]

    def learn(
        self: SelfNFHIQL,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 1000,
        tb_log_name: str = "NFHIQL",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfNFHIQL:
        return super().learn(total_timesteps, callback, log_interval, tb_log_name, reset_num_timesteps, progress_bar)

