"""The package's import graph: every module imports only from its own layer or the layers below it, and no
import circle exists (function-local imports count too; `if TYPE_CHECKING:` blocks do not, they never run)."""

import ast
from pathlib import Path

import pytest

import gamma_coop

# Bottom to top; a module belongs to the layer of its longest matching prefix.
LAYERS = (
    ("gamma_coop", "gamma_coop.artifacts", "gamma_coop.progress", "gamma_coop.training", "gamma_coop.tblog",
     "gamma_coop.execution", "gamma_coop.prng_lowering", "gamma_coop.shuffle"),
    ("gamma_coop.overcooked",),
    ("gamma_coop.data",),
    ("gamma_coop.nets",),
    ("gamma_coop.partners",),
    ("gamma_coop.rl",),
    ("gamma_coop.populations",),
    ("gamma_coop.generative",),
    ("gamma_coop.presets", "gamma_coop.sources", "gamma_coop.zoo"),
    ("gamma_coop.cooperator",),
    ("gamma_coop.evaluation",),
    ("gamma_coop.experiment", "gamma_coop.benchmarks", "gamma_coop.zoo.build"),
    ("gamma_coop.grid", "gamma_coop.replicate"),
    ("gamma_coop.cli", "gamma_coop.study"),
)


def module_files(root: Path, package: str) -> dict[str, Path]:
    out = {}
    for f in sorted(root.rglob("*.py")):
        parts = list(f.relative_to(root.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = f
    return {m: f for m, f in out.items() if m == package or m.startswith(package + ".")}


def _type_checking_only(node, parents) -> bool:
    return any(isinstance(p, ast.If) and "TYPE_CHECKING" in ast.unparse(p.test) for p in parents)


def import_graph(root: Path, package: str) -> dict[str, set[str]]:
    """module -> the package's modules it imports (a `from M import name` of a submodule counts as that module)."""
    modules = module_files(root, package)
    graph = {}
    for mod, path in modules.items():
        is_pkg = path.name == "__init__.py"
        tree = ast.parse(path.read_text())
        parents = {}
        for parent in ast.walk(tree):
            for child in ast.iter_child_nodes(parent):
                parents[child] = parent
        deps = set()
        for node in ast.walk(tree):
            chain, p = [], parents.get(node)
            while p is not None:
                chain.append(p)
                p = parents.get(p)
            if _type_checking_only(node, chain):
                continue
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    pkg = mod.split(".") if is_pkg else mod.split(".")[:-1]
                    base = ".".join(pkg[:len(pkg) - node.level + 1] + ([base] if base else []))
                names = [f"{base}.{a.name}" if f"{base}.{a.name}" in modules else base for a in node.names]
            else:
                continue
            deps |= {n for n in names if n in modules and n != mod}
        graph[mod] = deps
    return graph


def layer_of(module: str, layers) -> int:
    best = max((p for layer in layers for p in layer if module == p or module.startswith(p + ".")), key=len)
    return next(i for i, layer in enumerate(layers) if best in layer)


def violations(graph: dict[str, set[str]], layers) -> list[str]:
    """Upward imports, then import circles (as module lists)."""
    found = [f"{m} (layer {layer_of(m, layers)}) imports {d} (layer {layer_of(d, layers)})"
             for m, deps in sorted(graph.items()) for d in sorted(deps) if layer_of(d, layers) > layer_of(m, layers)]
    index, low, stack, on_stack, counter = {}, {}, [], set(), [0]

    def visit(v):  # Tarjan's strongly connected components
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append("import circle: " + " -> ".join(sorted(component)))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def test_every_import_points_down_and_none_is_circular():
    root = Path(gamma_coop.__file__).parent
    assert violations(import_graph(root, "gamma_coop"), LAYERS) == []


def test_every_module_has_a_layer():
    root = Path(gamma_coop.__file__).parent
    for module in module_files(root, "gamma_coop"):
        layer_of(module, LAYERS)  # max() of no prefix raises


@pytest.mark.parametrize("low_imports, circle, expected", [
    ("", False, []),
    ("from pkg.high import thing\n", False, ["pkg.low (layer 0) imports pkg.high (layer 1)",
                                             "import circle: pkg.high -> pkg.low"]),
    ("def f():\n    from pkg import high\n", False, ["pkg.low (layer 0) imports pkg.high (layer 1)",
                                                    "import circle: pkg.high -> pkg.low"]),
    ("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from pkg.high import thing\n", False, []),
    ("", True, ["import circle: pkg.high -> pkg.high2"]),
])
def test_the_check_finds_upward_imports_and_circles(tmp_path, low_imports, circle, expected):
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "low.py").write_text(low_imports)
    (pkg / "high.py").write_text("from pkg import low\n" + ("from pkg.high2 import x\n" if circle else ""))
    (pkg / "high2.py").write_text("from pkg.high import y\n" if circle else "")
    layers = (("pkg", "pkg.low"), ("pkg.high", "pkg.high2"))
    assert violations(import_graph(pkg, "pkg"), layers) == expected
