"""NF-GCIQL (the paper's flat baseline): GCIQL's code with a conditional RealNVP actor."""

from __future__ import annotations

from typing import ClassVar

from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import MaybeCallback

from sb3_nfhiql.gciql.gciql import GCIQL
from sb3_nfhiql.nfgciql.policies import NFGCIQLPolicy


class NFGCIQL(GCIQL):
    """NF-GCIQL: flat goal-conditioned IQL whose AWR actor is a conditional RealNVP flow (see :class:`GCIQL`)."""

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {"MultiInputPolicy": NFGCIQLPolicy}

    def learn(
        self,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 1000,
        tb_log_name: str = "NFGCIQL",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> NFGCIQL:
        return super().learn(total_timesteps, callback, log_interval, tb_log_name, reset_num_timesteps, progress_bar)
