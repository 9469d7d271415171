"""The layer diagram of docs/DESIGN.md, checked on the source: every import (top-level or inside a function)
points to the module's own layer or one below, and an algorithm imports another only where it subclasses it."""

from __future__ import annotations

import ast
import pathlib
import re

import pytest

from sb3_nfhiql.algos import ALGO_PATHS, get_algo

ROOT = pathlib.Path(__file__).resolve().parent.parent
PACKAGE = ROOT / "sb3_nfhiql"

# The algorithm packages come from the registry: registering one places its package in layer 3.
ALGORITHMS = {module.split(".")[1] for module, _ in ALGO_PATHS.values()}
# First component below sb3_nfhiql -> layer (docs/DESIGN.md, "Layers").
LAYERS = {
    "version": 0, "common": 0,
    "formats": 1, "envs": 1,
    "datasets": 2,
    **dict.fromkeys(ALGORITHMS, 3),
    "evaluation": 4, "deploy": 4,
    "algos": 5, "hyperparams": 5, "cli": 5, "cli_checks": 5, "runs": 5, "run_files": 5, "rollouts": 5, "zoo": 5,
    "training": 5, "run_config": 5,
    "tune": 5,
    "__init__": 5, "__main__": 5,
}

# Inside common/ (docs/DESIGN.md, "Layers"): what each part may import of the others.
COMMON_LAYERS = {
    "__init__": 0, "utils": 0, "archives": 0,
    "export": 1,  # the torch-free runtime: nothing of torch below it
    "data": 2,
    "nn": 3,
    "policies": 4,
    "checkpoints": 5,
    "algorithm": 6,
}


def _parents() -> dict[str, set[str]]:
    """An algorithm package may import the packages of the registered algorithms its class subclasses (SB3's
    DDPG(TD3) pattern), and no other."""
    package = {get_algo(name): module.split(".")[1] for name, (module, _) in ALGO_PATHS.items()}
    return {own: {package[base] for base in cls.__mro__[1:] if base in package} for cls, own in package.items()}


PARENTS = _parents()


def _component(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "__init__"


def _imports(path: pathlib.Path) -> list[tuple[int, str]]:
    found = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found += [(node.lineno, a.name) for a in node.names if a.name.startswith("sb3_nfhiql")]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and (node.module or "").startswith("sb3_nfhiql"):
            found.append((node.lineno, node.module))
            # `from sb3_nfhiql.common import save_util` imports the module save_util, not the package alone
            for a in node.names:
                inner = ROOT.joinpath(*f"{node.module}.{a.name}".split("."))
                if inner.with_suffix(".py").exists() or inner.is_dir():
                    found.append((node.lineno, f"{node.module}.{a.name}"))
    return found


def _modules() -> list[pathlib.Path]:
    return sorted(PACKAGE.rglob("*.py"))


def _common_part(module: str) -> str:
    parts = module.split(".")
    return parts[2] if len(parts) > 2 else "__init__"


def test_every_module_has_a_layer() -> None:
    components = {p.relative_to(PACKAGE).parts[0].removesuffix(".py") for p in _modules()}
    assert components <= set(LAYERS), f"add {sorted(components - set(LAYERS))} to LAYERS and to docs/DESIGN.md"
    parts = {p.relative_to(PACKAGE / "common").parts[0].removesuffix(".py") for p in (PACKAGE / "common").rglob("*.py")}
    assert parts <= set(COMMON_LAYERS), f"add {sorted(parts - set(COMMON_LAYERS))} to COMMON_LAYERS and DESIGN"


@pytest.mark.parametrize("path", _modules(), ids=lambda p: str(p.relative_to(PACKAGE)))
def test_imports_point_down(path: pathlib.Path) -> None:
    rel = path.relative_to(PACKAGE)
    own = rel.parts[0].removesuffix(".py")
    for line, module in _imports(path):
        target = _component(module)
        assert LAYERS[target] <= LAYERS[own], f"{rel}:{line} imports {module} (layer {LAYERS[target]} > {LAYERS[own]})"
        if own == target == "common":
            mine, theirs = rel.parts[1].removesuffix(".py"), _common_part(module)
            assert COMMON_LAYERS[theirs] <= COMMON_LAYERS[mine], (
                f"{rel}:{line} imports {module} (common layer {COMMON_LAYERS[theirs]} > {COMMON_LAYERS[mine]})")
        if own in ALGORITHMS and target in ALGORITHMS and target != own:
            assert target in PARENTS[own], f"{rel}:{line}: algorithm {own} imports sibling {module}"


def test_names_before_the_common_split_import_as_the_modules_they_became() -> None:
    """Older code and a 0.3.0 pickle name modules as ``sb3_nfhiql.common.dataset`` (text pickle: its names are
    lines, so one can be rewritten as an older version wrote it)."""
    import importlib
    import pickle

    from sb3_nfhiql.common import MOVED
    from sb3_nfhiql.common.data.buffers import GoalSampling

    for old, new in MOVED.items():
        module = importlib.import_module(old)
        assert module is importlib.import_module(new) and module.__spec__.name == new, old
    pickled = pickle.dumps(GoalSampling(discount=0.5), protocol=0).replace(b"common.data.buffers", b"common.buffers")
    assert b"common.buffers" in pickled and pickle.loads(pickled) == GoalSampling(discount=0.5)
    # Every module of the split has its old name; modules added after it (no older name to keep) are listed.
    added_since = {"sb3_nfhiql.common.algorithm.averaging", "sb3_nfhiql.common.algorithm.update"}
    assert set(MOVED.values()) | added_since == {m for m in _module_graph() if m.startswith("sb3_nfhiql.common.")
                                                 and m.count(".") == 3}


def test_subclassed_algorithms_are_found() -> None:
    """The derivation sees SB3's pattern where the package has it (HIQL is NF-HIQL with Gaussian heads)."""
    assert PARENTS["hiql"] == {"nfhiql"} and PARENTS["nfgciql"] == {"gciql"} and PARENTS["nfhiql"] == set()


def test_names_are_resolved_through_installed_sources() -> None:
    """common/ takes env ids and dataset names through what the package root installed."""
    from sb3_nfhiql.common.data import sources
    from sb3_nfhiql.datasets import load_dataset

    assert sources._resolver("dataset_loader") is load_dataset


# Everything a reader needs of the design is in docs/DESIGN.md: no file may point at the notes the project
# started from, which live beside the repository, not in it. Their names are spelled in pieces so that this
# file does not cite them either.
OUTSIDE_NAMES = ("../" + "shared", "SP" + "EC")
OUTSIDE_REFERENCE = re.compile(re.escape(OUTSIDE_NAMES[0]) + r"|\b" + OUTSIDE_NAMES[1] + r"\b")
SOURCES = ("sb3_nfhiql", "tests", "benchmarks", "zoo_configs", "docs")


def test_the_repository_stands_on_its_own() -> None:
    files = [ROOT / name for name in ("README.md", "CONTRIBUTING.md", "CHANGELOG.md", "pyproject.toml")]
    for folder in SOURCES:
        files += [p for p in (ROOT / folder).rglob("*") if p.suffix in (".py", ".md", ".yml", ".toml")]
    me = pathlib.Path(__file__).resolve()
    for path in files:
        if path.resolve() == me or "results" in path.relative_to(ROOT).parts:
            continue
        for number, line in enumerate(path.read_text().splitlines(), 1):
            assert not OUTSIDE_REFERENCE.search(line), f"{path.relative_to(ROOT)}:{number} cites {line.strip()!r}"


def _module_graph() -> dict[str, set[str]]:
    """Module -> the package's modules it imports (at the top or inside a function; ``from a import b`` counts
    as an import of ``a.b`` where that is a module)."""
    names = {}
    for path in _modules():
        parts = path.relative_to(ROOT).with_suffix("").parts
        names[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    graph: dict[str, set[str]] = {name: set() for name in names}
    for name, path in names.items():
        for node in ast.walk(ast.parse(path.read_text())):
            targets: list[str] = []
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                targets = [node.module, *(f"{node.module}.{a.name}" for a in node.names)]
            graph[name] |= {t for t in targets if t in names and t != name}
    return graph


def test_no_import_cycle() -> None:
    """No module reaches itself through imports, lazy ones included: a cycle (the command line and the sweep once
    imported each other) works only while every side imports the other inside functions."""
    graph = _module_graph()
    state: dict[str, int] = {}  # 1: on the current path, 2: done

    def visit(module: str, path: list[str]) -> None:
        state[module] = 1
        for target in sorted(graph[module]):
            if state.get(target) == 1:
                cycle = path[path.index(target):] + [target] if target in path else [module, target]
                raise AssertionError(f"import cycle: {' -> '.join(cycle)}")
            if target not in state:
                visit(target, [*path, target])
        state[module] = 2

    for module in sorted(graph):
        if module not in state:
            visit(module, [module])


def test_no_function_is_longer_than_a_screen() -> None:
    """A function over ~100 lines holds more than one step (the 0.7 `train` held 165, `optimize` 206)."""
    long = []
    for path in _modules():
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                lines = node.end_lineno - node.lineno + 1
                if lines > 100:
                    long.append(f"{path.relative_to(PACKAGE)}:{node.lineno} {node.name} ({lines} lines)")
    assert not long, long
