from sb3_nfhiql.gcivl.gcivl import GCIVL
from sb3_nfhiql.gcivl.policies import GCIVLPolicy, MultiInputPolicy

__all__ = ["GCIVL", "GCIVLPolicy", "MultiInputPolicy"]
