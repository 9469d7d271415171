from sb3_nfhiql.nfgcbc.nfgcbc import NFGCBC
from sb3_nfhiql.nfgcbc.policies import NFGCBC_ACTOR_KWARGS, MultiInputPolicy, NFGCBCPolicy

__all__ = ["NFGCBC", "NFGCBCPolicy", "NFGCBC_ACTOR_KWARGS", "MultiInputPolicy"]
