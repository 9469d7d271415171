"""HIQL's policy: NF-HIQL's networks with Gaussian actors."""

from __future__ import annotations

from typing import Any

from sb3_nfhiql.nfhiql.policies import NFHIQLPolicy


class HIQLPolicy(NFHIQLPolicy):
    """HIQL (OGBench's reference): the same networks with Gaussian actors (3x512 MLP, fixed std 1)."""

    def __init__(self, *args: Any, actor_head: str = "gaussian", **kwargs: Any) -> None:
        super().__init__(*args, actor_head=actor_head, **kwargs)


MultiInputPolicy = HIQLPolicy
