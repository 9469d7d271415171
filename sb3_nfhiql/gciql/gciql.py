"""GCIQL: flat goal-conditioned IQL (OGBench's ``gciql``) with an advantage-weighted (AWR) actor."""

from __future__ import annotations

import os
from typing import Any, ClassVar, TypeVar

import torch as th
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, Schedule

from sb3_nfhiql.common.algorithm.losses import (
    MAX_AWR_WEIGHT,
    awr_loss,
    awr_weights,
    bc_loss,
    iql_value_loss,
    prefixed,
    td_critic_loss,
    weight_stats,
)
from sb3_nfhiql.common.algorithm.offline_algorithm import OfflineGoalAlgorithm
from sb3_nfhiql.common.data.buffers import FlatBatch, GoalSampling
from sb3_nfhiql.common.data.dataset import GoalDataset
from sb3_nfhiql.common.utils import check_non_negative, check_open_unit
from sb3_nfhiql.gciql.policies import GCIQLPolicy

SelfGCIQL = TypeVar("SelfGCIQL", bound="GCIQL")
ACTOR_LOSSES = ("awr", "ddpgbc")


def ddpgbc_loss(policy: GCIQLPolicy, obs: th.Tensor, goal: th.Tensor, context: th.Tensor, actions: th.Tensor,
                alpha: float) -> tuple[th.Tensor, th.Tensor]:
    """DDPG+BC's two terms, ``-mean(q) / mean(|q|)`` and ``-alpha * mean(log pi(a | s, g))``, each a scalar.

    ``q = min_i Q_i(s, clip(mu), g)`` on the online critic with its parameters held fixed (OGBench evaluates it
    outside the differentiated parameters): the Q term moves the actor, never the critic.

    :param policy: the GCIQL policy
    :param obs: scaled observations ``(B, obs_dim)``
    :param goal: scaled actor goals ``(B, goal_dim)``
    :param context: the actor's context of ``obs`` and ``goal``
    :param actions: dataset actions ``(B, action_dim)``
    :param alpha: the behaviour-cloning weight
    """
    mu = policy.actor.deterministic(context, strategy="zero").clamp(-1.0, 1.0)
    q = policy.q_values(obs, mu, goal, frozen=True).min(dim=0).values
    if q.shape != (obs.shape[0],):
        raise ValueError(f"ddpgbc_loss: expected q of shape ({obs.shape[0]},), found {tuple(q.shape)}")
    q_loss = -q.mean() / (q.abs().mean().detach() + 1e-6)
    return q_loss, alpha * bc_loss(policy.actor.log_prob(actions, context))


class GCIQL(OfflineGoalAlgorithm):
    """Goal-conditioned IQL with a flat actor (and, with a flow head, the paper's NF-GCIQL).

    - value: ``L_V = mean(|tau - 1(q - V < 0)| * (q - V(s, g))^2)``, ``q = min_i Q_target_i(s, a, g)``;
    - critic: ``L_Q = sum_i mean((Q_i(s, a, g) - (r + gamma * mask * V(s', g)))^2)``;
    - actor, ``actor_loss="awr"``: ``L_pi = -mean(w * log pi(a | s, g_a))``,
      ``w = min(exp(alpha * (min_i Q_i(s, a, g_a) - V(s, g_a))), 100)`` (online critic, no gradient; ``g_a`` are the
      actor goals);
    - actor, ``actor_loss="ddpgbc"`` (OGBench's default): ``L_pi = -mean(q) / mean(|q|) - alpha * mean(log pi(a | s,
      g_a))`` with ``q = min_i Q_i(s, clip(mu(s, g_a)), g_a)``, ``mu`` the head's ``"zero"`` output (a Gaussian's
      mean); the gradient of ``q`` reaches the actor only, and the scale ``mean(|q|)`` none.

    OGBench's ``gciql`` uses expectile 0.9 and DDPG+BC (``alpha`` 1.0 on cube and scene, 0.3 on antmaze); this class
    defaults to the paper's NF-GCIQL (AWR actor) and the package's expectile 0.7 (pass ``expectile=0.9,
    actor_loss="ddpgbc"`` for OGBench's).

    :param policy: ``"MultiInputPolicy"`` or a policy class
    :param env: optional goal env with Dict observations; training needs none
    :param dataset: a :class:`GoalDataset`, a path or a built-in dataset name (see :func:`sb3_nfhiql.load_dataset`)
    :param learning_rate: Adam's learning rate
    :param batch_size: transitions per gradient step
    :param discount: ``gamma``
    :param tau: Polyak rate of the target critic
    :param expectile: ``tau`` of expectile regression (0.5 is mean regression)
    :param alpha: AWR inverse temperature of the actor, or DDPG+BC's behaviour-cloning weight
    :param actor_loss: ``"awr"`` or ``"ddpgbc"``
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
    :param policy_kwargs: network sizes, ``actor_head``, ``actor_kwargs``, ... (see :class:`GCIQLPolicy`)
    :param tensorboard_log: TensorBoard folder
    :param verbose: 0 silent, 1 info
    :param device: ``"auto"``, ``"cpu"`` or ``"cuda"``
    :param seed: seed of everything random
    :param precision: ``"fp32"``, or ``"bf16"``: bfloat16 matmuls with float32 master weights (see
        :class:`~sb3_nfhiql.common.algorithm.offline_algorithm.OfflineGoalAlgorithm`)
    :param ema_decay: act with an exponential moving average of the weights of this decay (None: the trained
        weights act; see :class:`~sb3_nfhiql.common.algorithm.offline_algorithm.OfflineGoalAlgorithm`)
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {"MultiInputPolicy": GCIQLPolicy}
    policy: GCIQLPolicy

    def __init__(
        self,
        policy: str | type[GCIQLPolicy] = "MultiInputPolicy",
        env: GymEnv | str | None = None,
        dataset: str | os.PathLike | GoalDataset | None = None,
        learning_rate: float | Schedule = 3e-4,
        batch_size: int = 1024,
        discount: float = 0.99,
        tau: float = 0.005,
        expectile: float = 0.7,
        alpha: float = 3.0,
        actor_loss: str = "awr",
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
        if actor_loss not in ACTOR_LOSSES:
            raise ValueError(f"actor_loss: expected one of {ACTOR_LOSSES}, found {actor_loss!r}")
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
        self.actor_loss = actor_loss
        if _init_setup_model:
            self._setup_model()

    # ---- the losses -------------------------------------------------------------------------------------
    def compute_losses(self, batch: FlatBatch) -> tuple[th.Tensor, dict[str, th.Tensor]]:
        """Value, critic and actor losses of one batch, logged as ``value/*``, ``critic/*`` and ``actor/*``; every row
        term is ``(B,)`` (or ``(2, B)`` per head)."""
        p = self.policy
        s, s_next = p.scale_obs(batch.observations), p.scale_obs(batch.next_observations)
        g_value, g_actor = p.scale_goal(batch.value_goals), p.scale_goal(batch.actor_goals)
        a = batch.actions

        with th.no_grad():
            target_q = p.q_values(s, a, g_value, target=True).min(dim=0).values
            next_v, v_actor = p.values(th.cat([s_next, s]), th.cat([g_value, g_actor])).chunk(2)
            q_backup = batch.rewards + self.discount * batch.masks * next_v
            # Actor advantages: the online critic, as OGBench's gciql.
            q_actor = p.q_values(s, a, g_actor).min(dim=0).values
            adv = q_actor - v_actor  # the AWR weights' argument, and logged for either actor

        v = p.values(s, g_value)
        value_loss = iql_value_loss(v, target_q, self.expectile)
        q = p.q_values(s, a, g_value)
        critic_loss = td_critic_loss(q, q_backup)
        context = p.actor_context(s, g_actor)
        if self.actor_loss == "awr":
            weights = awr_weights(adv, self.alpha, MAX_AWR_WEIGHT)  # adv carries no gradient
            actor_loss = awr_loss(p.actor.log_prob(a, context), weights)
            actor_terms = weight_stats(weights, MAX_AWR_WEIGHT)
        else:
            q_loss, bc_term = ddpgbc_loss(p, s, g_actor, context, a, self.alpha)
            actor_loss = q_loss + bc_term
            actor_terms = {"q_loss": q_loss.detach(), "bc_loss": bc_term.detach()}

        info = {
            **prefixed(
                "value", {"value_loss": value_loss.detach(), "v_mean": v.detach().mean(), "v_std": v.detach().std()}
            ),
            **prefixed("critic", {"critic_loss": critic_loss.detach(), "q_mean": q.detach().mean()}),
            **prefixed(
                "actor",
                {
                    "actor_loss": actor_loss.detach(),
                    "adv_mean": adv.mean(),
                    "adv_std": adv.std(),
                    **actor_terms,
                    "max_log_scale": p.actor.max_log_scale(),
                },
            ),
        }
        return value_loss + critic_loss + actor_loss, info

    def target_networks(self) -> list[tuple[th.nn.Module, th.nn.Module]]:
        return [(self.policy.critic, self.policy.target_critic)]

    def learn(
        self: SelfGCIQL,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 1000,
        tb_log_name: str = "GCIQL",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfGCIQL:
        return super().learn(total_timesteps, callback, log_interval, tb_log_name, reset_num_timesteps, progress_bar)
