"""No import cycle among gen2sm's modules, nor between its packages, at module level (imports inside
functions, which run on use, are the way a lower layer reaches a higher one and are not counted)."""

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[2] / "gen2sm"


def import_graph(root: Path) -> dict[str, set[str]]:
    """Module name -> the package's modules it imports at module level."""
    mods = {}
    for p in root.rglob("*.py"):
        name = ".".join(p.relative_to(root.parent).with_suffix("").parts)
        mods[name.removesuffix(".__init__")] = p

    def resolve(target: str) -> str:
        while target and target not in mods:
            target = target.rsplit(".", 1)[0] if "." in target else ""
        return target

    graph: dict[str, set[str]] = {m: set() for m in mods}
    for m, p in mods.items():
        for node in ast.parse(p.read_text()).body:
            if isinstance(node, ast.ImportFrom) and node.module and node.module.split(".")[0] == root.name:
                targets = [resolve(f"{node.module}.{a.name}") or resolve(node.module) for a in node.names]
            elif isinstance(node, ast.Import):
                targets = [resolve(a.name) for a in node.names if a.name.split(".")[0] == root.name]
            else:
                continue
            graph[m].update(t for t in targets if t and t != m)
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one node (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                found.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def test_no_module_level_import_cycle_between_modules_or_packages():
    graph = import_graph(PACKAGE)
    assert len(graph) > 50 and cycles(graph) == []
    package = {}
    for m, deps in graph.items():
        for d in deps:
            a, b = ".".join(m.split(".")[:2]), ".".join(d.split(".")[:2])
            if a != b:
                package.setdefault(a, set()).add(b)
    assert cycles(package) == []


def test_a_cycle_is_found(tmp_path):
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "a.py").write_text("from pkg.b import x\n")
    (pkg / "b.py").write_text("from pkg import a\nx = 1\n")
    assert cycles(import_graph(pkg)) == [["pkg.a", "pkg.b"]]
