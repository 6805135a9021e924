"""The layering the folders show, checked on the source: the wire (protocol/) under the process runtime
(runtime/) under the algorithm and the world (agents/, simworld/, with the scenario schema in configs/),
the tools (standoff/) on top; and no import cycle between modules. Imports inside functions count too."""
from __future__ import annotations

import ast
from pathlib import Path

from procs import ROOT

PACKAGES = ("protocol", "runtime", "agents", "simworld", "configs", "standoff")
# what each layer may import from the project (besides itself)
MAY_IMPORT = {
    "protocol": set(),
    "runtime": {"protocol"},
    "agents": {"protocol", "runtime", "configs", "simworld"},
    "simworld": {"protocol", "runtime", "configs", "agents"},
    "configs": {"protocol", "runtime", "agents", "simworld"},
    "standoff": {"protocol", "runtime", "agents", "simworld", "configs"},
}


def _module(path: Path, root: Path) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def import_graph(root: Path = ROOT) -> dict[str, set[str]]:
    """Project module -> the project modules it imports (a `from a import b` names a.b when that is a module)."""
    files = {_module(p, root): p for pkg in PACKAGES for p in (root / pkg).rglob("*.py")}
    graph: dict[str, set[str]] = {}
    for mod, path in files.items():
        deps: set[str] = set()
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            names: list[str] = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                names = [f"{node.module}.{a.name}" if f"{node.module}.{a.name}" in files else node.module for a in node.names]
            elif (isinstance(node, ast.Call) and node.args and isinstance(node.args[0], ast.Constant)
                  and isinstance(node.args[0].value, str)
                  and (getattr(node.func, "id", None) == "lazy" or getattr(node.func, "attr", None) == "import_module")):
                names = [node.args[0].value]  # a module imported by name when a command runs (cli.lazy)
            deps |= {n for n in names if n.split(".")[0] in PACKAGES and n in files and n != mod}
        graph[mod] = deps
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_no_module_imports_a_layer_above_its_own() -> None:
    bad = [f"{m} imports {d}" for m, deps in import_graph().items() for d in sorted(deps)
           if d.split(".")[0] != m.split(".")[0] and d.split(".")[0] not in MAY_IMPORT[m.split(".")[0]]]
    assert not bad, "\n".join(bad)


def test_the_processes_do_not_import_the_tools_package() -> None:
    graph = import_graph()
    for node in ("agents.node", "simworld.node", "agents.mavlink_adapter"):
        assert not [d for d in graph[node] if d.startswith("standoff")], graph[node]


def test_there_is_no_import_cycle() -> None:
    assert cycles(import_graph()) == []


def test_the_checks_can_fail(tmp_path: Path) -> None:
    """A planted cycle and a planted upward import are found."""
    for pkg in PACKAGES:
        (tmp_path / pkg).mkdir()
        (tmp_path / pkg / "__init__.py").write_text("")
    (tmp_path / "runtime" / "a.py").write_text("from runtime import b\nimport standoff.cli\n")
    (tmp_path / "runtime" / "b.py").write_text("def f():\n    from runtime.a import x\n")
    (tmp_path / "standoff" / "cli.py").write_text("run = lazy('standoff.launch')\n")
    (tmp_path / "standoff" / "launch.py").write_text("import importlib\nm = importlib.import_module('standoff.cli')\n")
    g = import_graph(tmp_path)
    assert sorted(cycles(g)) == [["runtime.a", "runtime.b"], ["standoff.cli", "standoff.launch"]]
    assert "standoff.cli" in g["runtime.a"]
