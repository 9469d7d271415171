"""The data every algorithm trains on: the validated :class:`~sb3_nfhiql.common.data.dataset.GoalDataset`, the
goal-relabelling samplers and their typed batches, the checks of a dataset against the training asked of it, and
the installed resolvers of dataset and env names (:mod:`~sb3_nfhiql.common.data.sources`)."""
