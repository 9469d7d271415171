"""NF-GCIQL's policy: GCIQL's networks with a normalizing-flow actor."""

from __future__ import annotations

from typing import Any

from sb3_nfhiql.gciql.policies import GCIQLPolicy


class NFGCIQLPolicy(GCIQLPolicy):
    """NF-GCIQL (the paper's flat baseline): GCIQL's critic and value with a conditional RealNVP actor."""

    def __init__(self, *args: Any, actor_head: str = "flow", **kwargs: Any) -> None:
        super().__init__(*args, actor_head=actor_head, **kwargs)


MultiInputPolicy = NFGCIQLPolicy
