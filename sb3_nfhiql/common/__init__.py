"""What the algorithms are built from, one sub-package per kind of thing, each layer importing only those below it
(``tests/test_layers.py``):

- ``utils``, ``archives``: argument checks and errors; limits on the zip archives read from files;
- ``export/``: the torch-free NumPy runtime of exported policies and the hierarchical control loop;
- ``data/``: the goal dataset, the relabelling samplers, dataset checks, the name resolvers;
- ``nn/``: networks, density heads (Gaussian, conditional RealNVP), mixed precision;
- ``policies``: the goal-conditioned policy every algorithm's policy builds on, and the flat actor policy;
- ``checkpoints/``: model zips that load without unpickling;
- ``algorithm/``: the offline training loop, the losses, the search ranges, the time budget, the allocator.

Before 0.9.0 these were modules of ``common/`` itself (``sb3_nfhiql.common.dataset``, ...). Those names still
import, as the modules they became (:data:`MOVED`), so that older code, a policy class named by an older
checkpoint and a zip pickled by 0.3.0 load as before. Nothing is imported before a name is asked for: the NumPy
runtime still imports without torch.
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.machinery
import sys
from types import ModuleType

#: module names before 0.9.0 -> the modules they are now
MOVED = {
    f"sb3_nfhiql.common.{old}": f"sb3_nfhiql.common.{new}"
    for old, new in {
        "dataset": "data.dataset", "buffers": "data.buffers", "episodes": "data.episodes", "sources": "data.sources",
        "networks": "nn.networks", "heads": "nn.heads", "flows": "nn.flows", "precision": "nn.precision",
        "runtime": "export.runtime", "hierarchy": "export.hierarchy",
        "save_util": "checkpoints.save_util", "model_zips": "checkpoints.model_zips",
        "checkpoint_checks": "checkpoints.checks",
        "offline_algorithm": "algorithm.offline_algorithm", "budget": "algorithm.budget",
        "allocator": "algorithm.allocator", "losses": "algorithm.losses", "search": "algorithm.search",
    }.items()
}


class _MovedModules(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    """Imports an old module name as the module it became: the same module object under both names (so classes,
    and pickles naming them, are the same)."""

    def find_spec(self, fullname: str, path: object = None,
                  target: object = None) -> importlib.machinery.ModuleSpec | None:
        if fullname not in MOVED:
            return None
        return importlib.machinery.ModuleSpec(fullname, self)

    def create_module(self, spec: importlib.machinery.ModuleSpec) -> ModuleType:
        module = importlib.import_module(MOVED[spec.name])
        spec.loader_state = module.__spec__
        return module

    def exec_module(self, module: ModuleType) -> None:
        # The import system has just written the alias's spec onto the real module: give it back its own.
        module.__spec__ = module.__spec__.loader_state


if not any(isinstance(finder, _MovedModules) for finder in sys.meta_path):
    sys.meta_path.append(_MovedModules())
