"""GCBC's policy: the flat goal-conditioned actor ``pi(a | s, g)`` of :mod:`sb3_nfhiql.common.policies`."""

from __future__ import annotations

from sb3_nfhiql.common.policies import FlatGoalPolicy


class GCBCPolicy(FlatGoalPolicy):
    """Goal-conditioned behaviour cloning's actor: :class:`FlatGoalPolicy` (a Gaussian head by default)."""


MultiInputPolicy = GCBCPolicy
