from sb3_nfhiql.hiql.hiql import HIQL
from sb3_nfhiql.hiql.policies import HIQLPolicy, MultiInputPolicy

__all__ = ["HIQL", "HIQLPolicy", "MultiInputPolicy"]
