from sb3_nfhiql.gciql.gciql import GCIQL
from sb3_nfhiql.gciql.policies import GCIQLPolicy, MultiInputPolicy

__all__ = ["GCIQL", "GCIQLPolicy", "MultiInputPolicy"]
