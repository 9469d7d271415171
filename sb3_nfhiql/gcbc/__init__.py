from sb3_nfhiql.gcbc.gcbc import GCBC
from sb3_nfhiql.gcbc.policies import GCBCPolicy, MultiInputPolicy

__all__ = ["GCBC", "GCBCPolicy", "MultiInputPolicy"]
