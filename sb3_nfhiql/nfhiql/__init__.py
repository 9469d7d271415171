from sb3_nfhiql.nfhiql.nfhiql import NFHIQL
from sb3_nfhiql.nfhiql.policies import MultiInputPolicy, NFHIQLPolicy

__all__ = ["NFHIQL", "NFHIQLPolicy", "MultiInputPolicy"]
