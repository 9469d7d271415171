"""NF-GCBC's policy: a flat conditional RealNVP ``pi(a | s, g)`` with the settings that make a flow a strong
behaviour-cloning policy (Ghugare & Eysenbach 2025, "Normalizing Flows are Capable Models for RL")."""

from __future__ import annotations

from typing import Any, ClassVar

import torch as th
from gymnasium import spaces
from stable_baselines3.common.type_aliases import Schedule

from sb3_nfhiql.common.policies import FlatGoalPolicy

#: The flow of NF-GCBC, merged under the user's ``actor_kwargs`` key by key. Each setting is one that paper found
#: essential: a shared context encoder on ``[s; g]`` (4x512 with LayerNorm, to 64 features), LayerNorm in the
#: coupling nets, a learned LU mixing between the couplings, target noise 0.1 and the Tweedie step that removes it
#: from stochastic actions (docs/DESIGN.md, "Baselines on the same code").
NFGCBC_ACTOR_KWARGS: dict[str, Any] = dict(
    n_couplings=6,
    hidden=(256, 256),
    permutation="lu",
    layer_norm=True,
    context_encoder=(512, 512, 512, 512),
    context_features=64,
    noise_std=0.1,
    denoise=True,
)


class NFGCBCPolicy(FlatGoalPolicy):
    """The flow actor of NF-GCBC: :class:`FlatGoalPolicy` with a flow head only, built from
    :data:`NFGCBC_ACTOR_KWARGS` overridden by ``actor_kwargs``.

    :param observation_space: Dict with ``observation`` and ``desired_goal`` (and optionally ``achieved_goal``)
    :param action_space: Box action space
    :param lr_schedule: learning-rate schedule of the single optimiser
    :param actor_kwargs: :class:`~sb3_nfhiql.common.nn.flows.ConditionalRealNVP` arguments laid over
        :data:`NFGCBC_ACTOR_KWARGS` (``context_encoder=()`` and ``context_features=None`` drop the encoder)
    :param temperature: temperature of stochastic (``deterministic=False``) prediction
    :param normalize_observations: standardise observations and goals with the dataset's statistics
    :param optimizer_class: the optimiser
    :param optimizer_kwargs: its arguments
    """

    default_actor_kwargs: ClassVar[dict[str, Any]] = NFGCBC_ACTOR_KWARGS

    def __init__(
        self,
        observation_space: spaces.Dict,
        action_space: spaces.Box,
        lr_schedule: Schedule,
        actor_kwargs: dict[str, Any] | None = None,
        temperature: float = 1.0,
        normalize_observations: bool = False,
        optimizer_class: type[th.optim.Optimizer] = th.optim.Adam,
        optimizer_kwargs: dict[str, Any] | None = None,
    ) -> None:
        super().__init__(
            observation_space,
            action_space,
            lr_schedule,
            actor_head="flow",
            actor_kwargs=actor_kwargs,
            temperature=temperature,
            normalize_observations=normalize_observations,
            optimizer_class=optimizer_class,
            optimizer_kwargs=optimizer_kwargs,
        )

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        del data["actor_head"]  # always a flow: not an argument of this policy
        return data


MultiInputPolicy = NFGCBCPolicy
