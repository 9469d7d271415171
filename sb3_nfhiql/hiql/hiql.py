"""HIQL (Park et al. 2023), the OGBench reference, as NF-HIQL's code with another head."""

from __future__ import annotations

from typing import ClassVar

from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import MaybeCallback

from sb3_nfhiql.hiql.policies import HIQLPolicy
from sb3_nfhiql.nfhiql.nfhiql import NFHIQL


class HIQL(NFHIQL):
    """HIQL (Park et al. 2023; OGBench's reference): NF-HIQL's code with Gaussian actors (3x512 MLP, fixed std 1)."""

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {"MultiInputPolicy": HIQLPolicy}

    def learn(
        self,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 1000,
        tb_log_name: str = "HIQL",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> HIQL:
        return super().learn(total_timesteps, callback, log_interval, tb_log_name, reset_num_timesteps, progress_bar)
