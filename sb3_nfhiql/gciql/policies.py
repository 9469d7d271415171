"""The GCIQL policy: the flat actor plus IQL's critic ``Q_i(s, a, g)`` (with its target) and value ``V(s, g)``."""

from __future__ import annotations

import copy
from collections.abc import Sequence
from typing import Any

import torch as th

from sb3_nfhiql.common.nn.networks import EnsembleMLP, mlp
from sb3_nfhiql.common.policies import FlatGoalPolicy


class GCIQLPolicy(FlatGoalPolicy):
    """Flat goal-conditioned IQL: two critic heads with a Polyak target, one value head, a flat actor.

    :param value_hidden: hidden widths of each critic head and of the value network
    :param value_layer_norm: LayerNorm in the critic and value networks
    :param args: see :class:`sb3_nfhiql.common.policies.FlatGoalPolicy` (``actor_head``: ``"gaussian"`` by default,
        ``"flow"`` is NF-GCIQL)
    """

    def __init__(
        self,
        *args: Any,
        value_hidden: Sequence[int] = (512, 512, 512),
        value_layer_norm: bool = True,
        **kwargs: Any,
    ) -> None:
        self.value_hidden, self.value_layer_norm = tuple(value_hidden), value_layer_norm
        super().__init__(*args, **kwargs)

    def _build_networks(self) -> None:
        super()._build_networks()
        self.critic = EnsembleMLP(
            2, self.obs_dim + self.action_dim + self.goal_dim, self.value_hidden, 1, self.value_layer_norm
        )
        self.target_critic = copy.deepcopy(self.critic)
        self.target_critic.requires_grad_(False)
        self.value = mlp(self.obs_dim + self.goal_dim, self.value_hidden, 1, layer_norm=self.value_layer_norm)

    def q_values(self, obs: th.Tensor, actions: th.Tensor, goal: th.Tensor, target: bool = False,
                 frozen: bool = False) -> th.Tensor:
        """``Q_i(s, a, g)`` of both heads from scaled inputs: ``(2, B)``.

        :param target: the target critic's
        :param frozen: the online critic's with its parameters held fixed: gradients reach the inputs only
            (DDPG+BC's Q term)
        """
        net = self.target_critic if target else self.critic
        x = th.cat([obs, actions, goal], dim=-1)
        if frozen:
            fixed = {name: value.detach() for name, value in net.named_parameters()}
            return th.func.functional_call(net, fixed, (x,)).squeeze(-1)
        return net(x).squeeze(-1)

    def values(self, obs: th.Tensor, goal: th.Tensor) -> th.Tensor:
        """``V(s, g)`` from scaled inputs: ``(B,)``."""
        return self.value(th.cat([obs, goal], dim=-1)).squeeze(-1)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(value_hidden=self.value_hidden, value_layer_norm=self.value_layer_norm)
        return data


MultiInputPolicy = GCIQLPolicy
