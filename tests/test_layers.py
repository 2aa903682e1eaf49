"""The package's import graph, read from the source with ``ast``: every import points down the stack, no circles.

The stack, bottom to top (README, "Layout"): a module may import its own layer and the layers below it, never
one above. Inside a layer the graph of modules must still have no cycle; a package's ``__init__`` counts as a
module of its own, so a submodule that imports its package while the package imports it is a circle. Nothing
inside the package imports the root ``dynamo`` (it only re-exports, lazily, for users).
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1] / "src" / "dynamo"

LAYERS = [
    ("errors", "version", "utils", "settings", "outputs"),   # shared helpers: depend on nothing of ours above
    ("encoders",),
    ("data",),                                               # store, windows, images, features (embedding cache), formats
    ("envs",),                                               # simulators, experts, the one episode loop, collect
    ("ssl",),                                                # objectives
    ("config", "checkpoint", "train"),                       # presets, the one pretraining loop, its checkpoints
    ("policies",),
    ("eval",),
    ("experiments",),                                        # tables, stages, reproduce, quickstart
    ("cli", "__main__"),                                     # argparse and printing only
]
LAYER_OF = {top: i for i, names in enumerate(LAYERS) for top in names}


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def import_graph() -> dict[str, set[str]]:
    """module -> the dynamo modules it imports (anywhere in the file: lazy imports inside functions count too)."""
    files = {module_name(p): p for p in ROOT.rglob("*.py")}
    graph = {}
    for name, path in files.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        deps = set()
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                deps.update(a.name for a in node.names if a.name.split(".")[0] == "dynamo")
            elif isinstance(node, ast.ImportFrom):
                if node.level:   # relative: from . import x / from ..y import z
                    base = package.split(".")[: len(package.split(".")) - node.level + 1]
                    mod = ".".join(base + ([node.module] if node.module else []))
                else:
                    mod = node.module or ""
                if mod.split(".")[0] != "dynamo":
                    continue
                subs = [f"{mod}.{a.name}" for a in node.names if f"{mod}.{a.name}" in files]
                deps.update(subs or [mod])       # `from pkg import submodule` points at the submodule
                if len(subs) < len(node.names):
                    deps.add(mod)                # ... and names defined in pkg itself point at pkg
        graph[name] = {d for d in deps if d != name}
    return graph


def layer(module: str) -> int | None:
    parts = module.split(".")
    return LAYER_OF.get(parts[1]) if len(parts) > 1 else None


def test_every_module_has_a_layer():
    missing = sorted(m for m in import_graph() if m != "dynamo" and layer(m) is None)
    assert not missing, f"modules outside the stack (add them to LAYERS): {missing}"


def test_no_module_imports_the_root_package():
    offenders = sorted(m for m, deps in import_graph().items() if m != "dynamo" and "dynamo" in deps)
    assert not offenders, f"import from dynamo.errors / the module itself, not the root package: {offenders}"


def test_imports_point_down_the_stack():
    upward = sorted(f"{m} -> {d}" for m, deps in import_graph().items() if m != "dynamo"
                    for d in deps if d != "dynamo" and layer(d) is not None and layer(d) > layer(m))
    assert not upward, "imports that point up the stack:\n" + "\n".join(upward)


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    state: dict[str, int] = {}   # 1 = on the current path, 2 = done
    path: list[str] = []

    def visit(m: str) -> list[str] | None:
        state[m] = 1
        path.append(m)
        for d in sorted(graph.get(m, ())):
            if state.get(d) == 1:
                return path[path.index(d):] + [d]
            if d not in state and (found := visit(d)):
                return found
        path.pop()
        state[m] = 2
        return None

    for m in sorted(graph):
        if m not in state and (found := visit(m)):
            return found
    return None


def test_no_import_circles():
    cycle = find_cycle({m: d for m, d in import_graph().items() if m != "dynamo"})
    assert cycle is None, "import circle: " + " -> ".join(cycle)


def test_the_cycle_finder_finds_a_cycle():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": set()}) is None


def test_the_graph_sees_lazy_and_from_imports():
    g = import_graph()
    assert "dynamo.errors" in g["dynamo.data.store"]                   # from dynamo.errors import DynamoError
    assert "dynamo.policies.deploy" in g["dynamo"]                     # the root's lazy re-export, inside a function
    assert "dynamo.encoders.resnet" in g["dynamo.encoders"]            # from dynamo.encoders.resnet import ...
