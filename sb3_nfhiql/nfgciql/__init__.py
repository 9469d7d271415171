from sb3_nfhiql.nfgciql.nfgciql import NFGCIQL
from sb3_nfhiql.nfgciql.policies import MultiInputPolicy, NFGCIQLPolicy

__all__ = ["NFGCIQL", "NFGCIQLPolicy", "MultiInputPolicy"]
