"""NF-GCBC: goal-conditioned behaviour cloning with a conditional RealNVP policy trained by plain likelihood
(Ghugare & Eysenbach 2025, "Normalizing Flows are Capable Models for RL"): no value function, no hierarchy."""

from __future__ import annotations

import os
from typing import Any, ClassVar, TypeVar

import torch as th
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, Schedule

from sb3_nfhiql.common.data.dataset import GoalDataset
from sb3_nfhiql.gcbc.gcbc import GCBC
from sb3_nfhiql.nfgcbc.policies import NFGCBCPolicy

SelfNFGCBC = TypeVar("SelfNFGCBC", bound="NFGCBC")


class NFGCBC(GCBC):
    """GCBC with a flow actor: maximise ``log pi(a_t + sigma * eps | s_t, g)`` (target noise ``sigma`` = the head's
    ``noise_std``, 0.1) for goals ``g`` at geometric offsets along the trajectory. The loss is GCBC's; what differs
    is the policy (:class:`NFGCBCPolicy`: encoder, LayerNorm, LU mixing, noise and its Tweedie step) and the
    goal sampling and batch of the paper's code (geometric goals, batch 256).

    :param policy: ``"MultiInputPolicy"`` or a policy class
    :param env: optional goal env with Dict observations; training needs none
    :param dataset: a :class:`GoalDataset`, a path or a built-in dataset name (see :func:`sb3_nfhiql.load_dataset`)
    :param learning_rate: Adam's learning rate
    :param batch_size: transitions per gradient step
    :param discount: goals lie ``Geometric(1 - discount)`` steps ahead (the reference: 0.99; 0.97 on manipulation)
    :param actor_p_curgoal: share of goals equal to the current state
    :param actor_p_trajgoal: share of goals from the same trajectory
    :param actor_p_randomgoal: share of goals from the whole dataset
    :param actor_geom_sample: geometric (True) or uniform trajectory goals
    :param max_grad_norm: clip the global gradient norm (None: off)
    :param compile_losses: ``torch.compile`` the losses (None: where it pays; see :class:`OfflineGoalAlgorithm`)
    :param matmul_precision: float32 matmul precision of the gradient steps (``"medium"``: bfloat16 inside)
    :param keep_freed_memory: reuse freed memory rather than page-fault every step (Linux, CPU; process-wide)
    :param dataset_kwargs: arguments of ``load_dataset`` for a dataset given by path or name
    :param policy_kwargs: ``actor_kwargs`` (laid over NF-GCBC's flow), ``temperature``, ... (see
        :class:`NFGCBCPolicy`)
    :param tensorboard_log: TensorBoard folder
    :param verbose: 0 silent, 1 info
    :param device: ``"auto"``, ``"cpu"`` or ``"cuda"``
    :param seed: seed of everything random
    :param precision: ``"fp32"``, or ``"bf16"``: bfloat16 matmuls with float32 master weights (see
        :class:`~sb3_nfhiql.common.algorithm.offline_algorithm.OfflineGoalAlgorithm`)
    :param ema_decay: act with an exponential moving average of the weights of this decay (None: the trained
        weights act; see :class:`~sb3_nfhiql.common.algorithm.offline_algorithm.OfflineGoalAlgorithm`)
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {"MultiInputPolicy": NFGCBCPolicy}
    policy: NFGCBCPolicy

    def __init__(
        self,
        policy: str | type[NFGCBCPolicy] = "MultiInputPolicy",
        env: GymEnv | str | None = None,
        dataset: str | os.PathLike | GoalDataset | None = None,
        learning_rate: float | Schedule = 3e-4,
        batch_size: int = 256,
        discount: float = 0.99,
        actor_p_curgoal: float = 0.0,
        actor_p_trajgoal: float = 1.0,
        actor_p_randomgoal: float = 0.0,
        actor_geom_sample: bool = True,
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
        super().__init__(
            policy,
            env,
            dataset,
            learning_rate=learning_rate,
            batch_size=batch_size,
            discount=discount,
            actor_p_curgoal=actor_p_curgoal,
            actor_p_trajgoal=actor_p_trajgoal,
            actor_p_randomgoal=actor_p_randomgoal,
            actor_geom_sample=actor_geom_sample,
            max_grad_norm=max_grad_norm,
            compile_losses=compile_losses,
            matmul_precision=matmul_precision,
            keep_freed_memory=keep_freed_memory,
            dataset_kwargs=dataset_kwargs,
            policy_kwargs=policy_kwargs,
            tensorboard_log=tensorboard_log,
            verbose=verbose,
            device=device,
            seed=seed,
            precision=precision,
            ema_decay=ema_decay,
            _init_setup_model=_init_setup_model,
        )

    def learn(
        self: SelfNFGCBC,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 1000,
        tb_log_name: str = "NFGCBC",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfNFGCBC:
        return super().learn(total_timesteps, callback, log_interval, tb_log_name, reset_num_timesteps, progress_bar)
