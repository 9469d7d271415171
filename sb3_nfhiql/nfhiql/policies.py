"""The NF-HIQL policy: goal_rep, two value heads and their target, the high and low actors, hierarchical predict."""

from __future__ import annotations

import copy
from collections.abc import Sequence
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.type_aliases import Schedule

from sb3_nfhiql.common.data.dataset import GoalDataset
from sb3_nfhiql.common.export.hierarchy import PolicyState, hierarchical_step, initial_state
from sb3_nfhiql.common.nn.heads import ConditionalHead
from sb3_nfhiql.common.nn.networks import EnsembleMLP, GoalRep, as_array, describes, length_normalize
from sb3_nfhiql.common.policies import ACTOR_HEADS, GoalConditionedPolicy, make_head, mean_std

SUBGOAL_SPACES = ("rep", "state")


class NFHIQLPolicy(GoalConditionedPolicy):
    """HIQL's networks with both actors as conditional heads (RealNVP flows by default).

    :param observation_space: Dict with ``observation`` and ``desired_goal`` (and optionally ``achieved_goal``)
    :param action_space: Box action space
    :param lr_schedule: learning-rate schedule of the single Adam optimiser
    :param rep_dim: size of the goal representation ``phi``
    :param subgoal_space: ``"rep"``: subgoals are ``phi(s, s_{t+k})`` (HIQL); ``"state"``: the standardised future
        goal view
    :param value_hidden: hidden widths of each value head and of ``goal_rep``
    :param value_layer_norm: LayerNorm in the value heads and ``goal_rep``
    :param actor_head: ``"flow"`` (NF-HIQL) or ``"gaussian"`` (HIQL), for both levels
    :param high_actor_head: the high level's head, overriding ``actor_head`` (None: ``actor_head``)
    :param low_actor_head: the low level's head, overriding ``actor_head`` (None: ``actor_head``)
    :param high_actor_kwargs: constructor arguments of the high-level head
    :param low_actor_kwargs: constructor arguments of the low-level head
    :param subgoal_update_interval: steps a sampled subgoal is held at prediction time (1 re-plans every step)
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
        rep_dim: int = 10,
        subgoal_space: str = "rep",
        value_hidden: Sequence[int] = (512, 512, 512),
        value_layer_norm: bool = True,
        actor_head: str = "flow",
        high_actor_head: str | None = None,
        low_actor_head: str | None = None,
        high_actor_kwargs: dict[str, Any] | None = None,
        low_actor_kwargs: dict[str, Any] | None = None,
        subgoal_update_interval: int = 1,
        temperature: float = 1.0,
        normalize_observations: bool = False,
        optimizer_class: type[th.optim.Optimizer] = th.optim.Adam,
        optimizer_kwargs: dict[str, Any] | None = None,
    ) -> None:
        if subgoal_space not in SUBGOAL_SPACES:
            raise ValueError(f"subgoal_space: expected one of {SUBGOAL_SPACES}, found {subgoal_space!r}")
        heads = (("actor_head", actor_head), ("high_actor_head", high_actor_head), ("low_actor_head", low_actor_head))
        for name, head in heads:
            if head not in ACTOR_HEADS and not (head is None and name != "actor_head"):
                raise ValueError(f"{name}: expected one of {ACTOR_HEADS}, found {head!r}")
        if not (isinstance(subgoal_update_interval, (int, np.integer)) and subgoal_update_interval >= 1):
            raise ValueError(f"subgoal_update_interval: expected an integer >= 1, found {subgoal_update_interval!r}")
        self.rep_dim, self.subgoal_space = rep_dim, subgoal_space
        self.value_hidden, self.value_layer_norm = tuple(value_hidden), value_layer_norm
        self.actor_head = actor_head
        self.high_actor_head, self.low_actor_head = high_actor_head, low_actor_head
        self.high_actor_kwargs = dict(high_actor_kwargs or {})
        self.low_actor_kwargs = dict(low_actor_kwargs or {})
        self.subgoal_update_interval = int(subgoal_update_interval)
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
        self.subgoal_dim = self.rep_dim if self.subgoal_space == "rep" else self.goal_dim
        self.goal_rep = GoalRep(self.obs_dim, self.goal_dim, self.value_hidden, self.rep_dim, self.value_layer_norm)
        self.value = EnsembleMLP(2, self.obs_dim + self.rep_dim, self.value_hidden, 1, self.value_layer_norm)
        self.target_value = copy.deepcopy(self.value)
        self.target_value.requires_grad_(False)
        high_kwargs = dict(self.high_actor_kwargs)
        high_head = self.high_actor_head or self.actor_head
        if high_head == "flow" and self.subgoal_space == "rep":
            # phi lies on a sphere, which has no finite maximum-likelihood density: noise keeps the flow from
            # shrinking onto it (docs/DESIGN.md, "Target noise").
            high_kwargs.setdefault("noise_std", 0.05)
        self.high_actor = make_head(high_head, self.subgoal_dim, self.obs_dim + self.goal_dim, high_kwargs)
        low_head = self.low_actor_head or self.actor_head
        self.low_actor = make_head(low_head, self.action_dim, self.obs_dim + self.subgoal_dim, self.low_actor_kwargs)
        self.register_buffer("subgoal_mean", th.zeros(self.goal_dim))
        self.register_buffer("subgoal_std", th.ones(self.goal_dim))

    # ---- statistics and input scaling -------------------------------------------------------------------
    @th.no_grad()
    def set_statistics(self, dataset: GoalDataset) -> None:
        """Store the dataset's statistics; the goal view's always, for standardised ``"state"`` subgoals."""
        super().set_statistics(dataset)
        mean, std = mean_std(dataset.achieved_goals)
        self.subgoal_mean.copy_(mean)
        self.subgoal_std.copy_(std)

    def state_subgoal(self, goal: th.Tensor) -> th.Tensor:
        """Raw goal-space vector -> the standardised subgoal the actors see in ``subgoal_space="state"``."""
        return (goal - self.subgoal_mean) / self.subgoal_std

    # ---- networks ---------------------------------------------------------------------------------------
    def values(self, obs: th.Tensor, rep: th.Tensor, target: bool = False) -> th.Tensor:
        """``V_i(s, g)`` from ``[s; phi(s, g)]`` for both heads: ``(2, B)``."""
        net = self.target_value if target else self.value
        return net(th.cat([obs, rep], dim=-1)).squeeze(-1)

    def high_context(self, obs: th.Tensor, goal: th.Tensor) -> th.Tensor:
        return th.cat([obs, goal], dim=-1)

    def low_context(self, obs: th.Tensor, subgoal: th.Tensor) -> th.Tensor:
        return th.cat([obs, subgoal], dim=-1)

    def flow_heads(self) -> list[ConditionalHead]:
        return [self.high_actor, self.low_actor]

    def _numpy_actors(self, arrays: dict[str, np.ndarray], copy: bool, missing: list[str]) -> dict[str, Any] | None:
        """The hierarchy as data: the high head on ``high_context(s, g)``, latent subgoals length-normalised,
        the low head on ``low_context(s, z)``, then the clip (see :meth:`numpy_spec`)."""
        if not describes(self, NFHIQLPolicy, "high_context", "low_context", "propose_subgoal", "act"):
            # the spec states NFHIQLPolicy's contexts and steps: a subclass that changed one would get a stale pass
            missing.append(f"{type(self).__name__} overrides high_context, low_context, propose_subgoal or act")
            return None
        high = self._export_head("high_actor", "high", arrays, copy, missing)
        low = self._export_head("low_actor", "low", arrays, copy, missing)
        if high is None or low is None:
            return None
        arrays["subgoal_mean"] = as_array(self.subgoal_mean, copy)
        arrays["subgoal_std"] = as_array(self.subgoal_std, copy)
        return {
            "kind": "hierarchical", "subgoal_space": self.subgoal_space, "subgoal_dim": self.subgoal_dim,
            "subgoal_update_interval": self.subgoal_update_interval,
            "high_context": ["obs", "goal"],
            "subgoal": "length_normalize" if self.subgoal_space == "rep" else None,
            "low_context": ["obs", "subgoal"],
            "high": high, "low": low,
        }

    # ---- prediction -------------------------------------------------------------------------------------
    def initial_state(self, n_envs: int) -> PolicyState:
        """Per-env ``(subgoal, steps held, goal it was planned for)``; NaN goals force a first plan."""
        return initial_state(n_envs, self.subgoal_dim, self.goal_dim)

    @th.no_grad()
    def propose_subgoal(self, obs: th.Tensor, goal: th.Tensor, deterministic: bool) -> th.Tensor:
        """``z ~ pi_h(. | s, g)``, back on the sphere of radius ``sqrt(d)`` for latent subgoals."""
        z = self._sample(self.high_actor, self.high_context(self.scale_obs(obs), self.scale_goal(goal)), deterministic)
        return length_normalize(z) if self.subgoal_space == "rep" else z

    @th.no_grad()
    def act(self, obs: th.Tensor, subgoal: th.Tensor, deterministic: bool) -> th.Tensor:
        """``a ~ pi_l(. | s, z)``, clipped to the action bounds."""
        return self.clip_actions(
            self._sample(self.low_actor, self.low_context(self.scale_obs(obs), subgoal), deterministic)
        )

    def predict(  # type: ignore[override]
        self,
        observation: dict[str, np.ndarray],
        state: PolicyState | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray, PolicyState]:
        """Hierarchical action: re-plan a subgoal per env when its episode starts, when it has been held for
        ``subgoal_update_interval`` steps or when the desired goal changed; then the low-level action.

        :param observation: Dict with ``observation`` and ``desired_goal`` (finite values), unbatched or
            ``(n_envs, dim)``
        :param state: None, or the state the previous call returned for the same envs
        :param episode_start: ``[n_envs]`` bools, one per env
        :param deterministic: the heads' deterministic strategy, else a sample at the policy's temperature
        :return: actions and the next state (pass it back, as with RecurrentPPO); bad inputs raise ``ValueError``
            or ``TypeError`` naming the key or the part of the state (``sb3_nfhiql.common.export.hierarchy``)
        """
        if self.training:  # walking the module tree costs more than the actors themselves at batch 1
            self.set_training_mode(False)
        engine = self._numpy_policy(deterministic, self._rows(observation))
        if engine is not None:
            engine.spec["subgoal_update_interval"] = self.subgoal_update_interval
            return engine.predict(observation, state, episode_start)
        obs_np, goal_np, unbatched = self._as_batch(observation)

        def propose(obs: np.ndarray, goal: np.ndarray) -> np.ndarray:
            return self.propose_subgoal(self._tensor(obs), self._tensor(goal), deterministic).cpu().numpy()

        def act(obs: np.ndarray, subgoal: np.ndarray) -> np.ndarray:
            return self.act(self._tensor(obs), self._tensor(subgoal), deterministic).cpu().numpy()

        actions, state = hierarchical_step(
            obs_np, goal_np, state, episode_start, self.subgoal_update_interval, propose, act,
            subgoal_dim=self.subgoal_dim,
        )
        actions = actions.reshape((len(obs_np), *self.action_space.shape))
        return (actions[0] if unbatched else actions), state

    def _tensor(self, x: np.ndarray) -> th.Tensor:
        return th.as_tensor(x, device=self.device)

    def _predict(self, observation: Any, deterministic: bool = False) -> th.Tensor:
        # Stateless one-step action (re-plans every call), for code that calls the policy as a module.
        obs, goal = observation["observation"], observation["desired_goal"]
        return self.act(obs, self.propose_subgoal(obs, goal, deterministic), deterministic)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(
            rep_dim=self.rep_dim,
            subgoal_space=self.subgoal_space,
            value_hidden=self.value_hidden,
            value_layer_norm=self.value_layer_norm,
            actor_head=self.actor_head,
            high_actor_head=self.high_actor_head,
            low_actor_head=self.low_actor_head,
            high_actor_kwargs=self.high_actor_kwargs,
            low_actor_kwargs=self.low_actor_kwargs,
            subgoal_update_interval=self.subgoal_update_interval,
        )
        return data


MultiInputPolicy = NFHIQLPolicy
