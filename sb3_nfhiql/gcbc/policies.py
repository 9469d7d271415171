"""The flat goal-conditioned policy: one actor ``pi(a | s, g)``, stateless predict. GCIQL's policy extends it."""

from __future__ import annotations

from typing import Any, Optional

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.type_aliases import Schedule

from sb3_nfhiql.common.heads import ConditionalHead
from sb3_nfhiql.common.policies import ACTOR_HEADS, GoalConditionedPolicy, make_head


class GCBCPolicy(GoalConditionedPolicy):
    """A flat goal-conditioned actor ``pi(a | s, g)`` on the context ``[s; g]`` (Gaussian by default).

    :param observation_space: Dict with ``observation`` and ``desired_goal`` (and optionally ``achieved_goal``)
    :param action_space: Box action space
    :param lr_schedule: learning-rate schedule of the single Adam optimiser
    :param actor_head: ``"gaussian"`` (3x512 MLP, fixed std 1) or ``"flow"`` (conditional RealNVP)
    :param actor_kwargs: constructor arguments of the head
    :param temperature: temperature of stochastic (``deterministic=False``) prediction
    :param normalize_observations: standardise observations and goals with the dataset's statistics
    :param optimizer_class: the optimiser
    :param optimizer_kwargs: its arguments
    """

    def __init__(
        self,
        observation_space: spaces.Dict,
        action_space: spaces.Box,
        lr_schedule: Schedule,
        actor_head: str = "gaussian",
        actor_kwargs: Optional[dict[str, Any]] = None,
        temperature: float = 1.0,
        normalize_observations: bool = False,
        optimizer_class: type[th.optim.Optimizer] = th.optim.Adam,
        optimizer_kwargs: Optional[dict[str, Any]] = None,
    ) -> None:
        if actor_head not in ACTOR_HEADS:
            raise ValueError(f"actor_head: expected one of {ACTOR_HEADS}, found {actor_head!r}")
        self.actor_head = actor_head
        self.actor_kwargs = dict(actor_kwargs or {})
        super().__init__(
            observation_space,
            action_space,
            lr_schedule,
            temperature=temperature,
            normalize_observations=normalize_observations,
            optimizer_class=optimizer_class,
            optimizer_kwargs=optimizer_kwargs,
        )

    def _build_networks(self) -> None:
        """The trainable modules; subclasses add theirs (a module named ``target_*`` stays out of the optimiser)."""
        self.actor = make_head(self.actor_head, self.action_dim, self.obs_dim + self.goal_dim, self.actor_kwargs)

    def actor_context(self, obs: th.Tensor, goal: th.Tensor) -> th.Tensor:
        """The actor's context ``[s; g]`` from scaled observations and goals."""
        return th.cat([obs, goal], dim=-1)

    def flow_heads(self) -> list[ConditionalHead]:
        return [self.actor]

    # ---- prediction -------------------------------------------------------------------------------------
    @th.no_grad()
    def act(self, obs: th.Tensor, goal: th.Tensor, deterministic: bool) -> th.Tensor:
        """``a ~ pi(. | s, g)`` from raw observations and goals, clipped to the action bounds."""
        context = self.actor_context(self.scale_obs(obs), self.scale_goal(goal))
        return self.clip_actions(self._sample(self.actor, context, deterministic))

    def predict(  # type: ignore[override]
        self,
        observation: dict[str, np.ndarray],
        state: Optional[Any] = None,
        episode_start: Optional[np.ndarray] = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray, Optional[Any]]:
        """Flat action for each env; the policy is stateless, so ``state`` comes back unchanged.

        :param observation: Dict with ``observation`` and ``desired_goal``, unbatched or ``(n_envs, dim)``
        :return: actions (float32, within the action bounds) and ``state``
        """
        if self.training:  # walking the module tree costs more than the actors themselves at batch 1
            self.set_training_mode(False)
        engine = self._numpy_policy(deterministic, self._rows(observation))
        if engine is not None:
            return engine.predict(observation, None, None)[0], state
        obs_np, goal_np, unbatched = self._as_batch(observation)
        obs = th.as_tensor(obs_np, device=self.device)
        goal = th.as_tensor(goal_np, device=self.device)
        actions = self.act(obs, goal, deterministic).cpu().numpy()
        actions = actions.reshape((len(obs_np), *self.action_space.shape))
        return (actions[0] if unbatched else actions), state

    def _predict(self, observation: Any, deterministic: bool = False) -> th.Tensor:
        return self.act(observation["observation"], observation["desired_goal"], deterministic)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(actor_head=self.actor_head, actor_kwargs=self.actor_kwargs)
        return data


MultiInputPolicy = GCBCPolicy
