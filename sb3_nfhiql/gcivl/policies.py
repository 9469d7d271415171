"""The GCIVL policy: the flat actor plus two goal-conditioned value heads ``V_i(s, g)`` and their Polyak target."""

from __future__ import annotations

import copy
from collections.abc import Sequence
from typing import Any

import torch as th

from sb3_nfhiql.common.nn.networks import EnsembleMLP
from sb3_nfhiql.common.policies import FlatGoalPolicy


class GCIVLPolicy(FlatGoalPolicy):
    """Goal-conditioned implicit V-learning: two value heads on ``[s; g]`` with a Polyak target, a flat actor.

    There is no critic ``Q(s, a, g)`` (the value is learnt from states alone) and no goal representation ``phi``:
    the heads read the scaled goal itself, as OGBench's ``gcivl``.

    :param value_hidden: hidden widths of each value head
    :param value_layer_norm: LayerNorm in the value heads
    :param args: see :class:`sb3_nfhiql.common.policies.FlatGoalPolicy` (``actor_head``: ``"gaussian"`` by default,
        OGBench's)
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
        # Both heads in one EnsembleMLP: they see the same input, so its first layer is one matmul for the two.
        self.value = EnsembleMLP(2, self.obs_dim + self.goal_dim, self.value_hidden, 1, self.value_layer_norm)
        self.target_value = copy.deepcopy(self.value)
        self.target_value.requires_grad_(False)

    def values(self, obs: th.Tensor, goal: th.Tensor, target: bool = False) -> th.Tensor:
        """``V_i(s, g)`` of both heads (or their targets) from scaled inputs: ``(2, B)``.

        :param obs: scaled observations ``(B, obs_dim)``
        :param goal: scaled goals ``(B, goal_dim)``
        :param target: the Polyak target heads rather than the online ones
        """
        net = self.target_value if target else self.value
        return net(th.cat([obs, goal], dim=-1)).squeeze(-1)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(value_hidden=self.value_hidden, value_layer_norm=self.value_layer_norm)
        return data


MultiInputPolicy = GCIVLPolicy
