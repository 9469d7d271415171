"""The networks: MLPs, ensembles and HIQL's goal representation, the conditional density heads (a diagonal
Gaussian, the conditional RealNVP) and the mixed-precision scopes they compute in. Each exports itself as plain
arrays for the NumPy runtime (:mod:`sb3_nfhiql.common.export`)."""
