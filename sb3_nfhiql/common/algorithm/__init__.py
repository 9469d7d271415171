"""What the algorithm packages build on: the offline training loop (:class:`~sb3_nfhiql.common.algorithm.
offline_algorithm.OfflineGoalAlgorithm`), the losses written as the paper's equations, the search ranges every
search space draws from, the wall-clock budget and the allocator setting that makes CPU steps cheap."""
