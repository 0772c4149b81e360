"""The package has no import cycle, and every module imports on its own in a fresh interpreter."""

import ast
import json
import os
import subprocess
import sys
from pathlib import Path

import gen2sm

ROOT = Path(gen2sm.__file__).resolve().parent


def _modules() -> dict[str, Path]:
    mods = {}
    for p in ROOT.rglob("*.py"):
        rel = p.relative_to(ROOT.parent).with_suffix("")
        parts = list(rel.parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        mods[".".join(parts)] = p
    return mods


def _edges(mods: dict[str, Path]) -> dict[str, set[str]]:
    """Module -> gen2sm modules it imports (module level and inside functions alike)."""
    graph: dict[str, set[str]] = {m: set() for m in mods}
    for name, path in mods.items():
        is_pkg = path.name == "__init__.py"
        for node in ast.walk(ast.parse(path.read_text())):
            targets = []
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    pkg = name.split(".") if is_pkg else name.split(".")[:-1]
                    pkg = pkg[: len(pkg) - node.level + 1]
                    base = ".".join(pkg + ([base] if base else []))
                targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in mods else base for a in node.names]
            for t in targets:
                while t and t not in mods:
                    t = t.rpartition(".")[0]
                if t.startswith("gen2sm") and t != name and t != "gen2sm":
                    graph[name].add(t)
    return graph


def _cycle(graph: dict[str, set[str]]) -> list[str] | None:
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(m: str) -> list[str] | None:
        state[m] = 1
        stack.append(m)
        for n in sorted(graph[m]):
            if state.get(n) == 1:
                return stack[stack.index(n):] + [n]
            if n not in state and (found := visit(n)):
                return found
        stack.pop()
        state[m] = 2
        return None

    for m in sorted(graph):
        if m not in state and (found := visit(m)):
            return found
    return None


def test_the_cycle_check_finds_a_cycle():
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert _cycle({"a": {"b"}, "b": set()}) is None


def test_no_import_cycle_between_gen2sm_modules():
    graph = _edges(_modules())
    assert graph["gen2sm.backbones.zero123"] >= {"gen2sm.backbones.zero123_io", "gen2sm.backbones.sampling"}
    assert "gen2sm.backbones.zero123" not in graph["gen2sm.backbones.zero123_io"]
    cycle = _cycle(graph)
    assert cycle is None, "import cycle: " + " -> ".join(cycle)


#: the layers of gen2sm's subpackages: these three never import the two runners above them
_LOWER, _UPPER = ("data", "scores", "backbones"), ("eval", "training")


def _package(module: str) -> str:
    """The unit of the package-level graph: a subpackage's or a top-level module's name (``gen2sm.data.x`` -> ``data``)."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else parts[0]


def _package_graph(graph: dict[str, set[str]]) -> dict[str, set[str]]:
    """Subpackage (or top-level module) -> the others it imports, from the module graph."""
    out: dict[str, set[str]] = {}
    for module, targets in graph.items():
        src = _package(module)
        out.setdefault(src, set()).update(_package(t) for t in targets if _package(t) != src)
    for targets in list(out.values()):
        for t in targets:
            out.setdefault(t, set())
    return out


def _layer_violations(packages: dict[str, set[str]]) -> list[str]:
    """Arrows from the lower layers (``data``, ``scores``, ``backbones``) up to ``eval`` or ``training``, and eval -> training."""
    bad = [f"{a} -> {b}" for a in _LOWER for b in sorted(packages.get(a, ())) if b in _UPPER]
    return bad + (["eval -> training"] if "training" in packages.get("eval", ()) else [])


def test_the_package_checks_find_cycles_and_upward_arrows():
    modules = {"gen2sm.eval.a": {"gen2sm.training.b"}, "gen2sm.training.b": {"gen2sm.eval.c", "gen2sm.data.d"},
               "gen2sm.eval.c": set(), "gen2sm.data.d": {"gen2sm.backbones.e"}, "gen2sm.backbones.e": {"gen2sm.eval.c"}}
    packages = _package_graph(modules)
    assert packages == {"eval": {"training"}, "training": {"eval", "data"}, "data": {"backbones"}, "backbones": {"eval"}}
    assert _cycle(packages) == ["backbones", "eval", "training", "data", "backbones"]
    assert _layer_violations(packages) == ["backbones -> eval", "eval -> training"]


def test_no_import_cycle_between_gen2sm_subpackages_and_layers_point_down():
    packages = _package_graph(_edges(_modules()))
    assert {"data", "eval", "training", "backbones", "scores"} <= packages.keys()
    assert "data" in packages["eval"] and "data" in packages["training"]
    cycle = _cycle(packages)
    assert cycle is None, "package import cycle: " + " -> ".join(cycle)
    bad = _layer_violations(packages)
    assert not bad, f"imports up the layers (data, scores, backbones < eval, training; eval does not import training): {bad}"


def test_every_module_imports_alone_in_topological_order():
    graph = _edges(_modules())
    order: list[str] = []
    seen: set[str] = set()

    def visit(m: str) -> None:
        if m in seen:
            return
        seen.add(m)
        for n in sorted(graph[m]):
            visit(n)
        order.append(m)

    for m in sorted(graph):
        visit(m)
    script = (
        "import importlib, json, sys\n"
        "failed = []\n"
        "for m in json.loads(sys.argv[1]):\n"
        "    for k in [k for k in sys.modules if k == 'gen2sm' or k.startswith('gen2sm.')]:\n"
        "        del sys.modules[k]\n"
        "    try:\n"
        "        importlib.import_module(m)\n"
        "    except Exception as exc:\n"
        "        failed.append(f'{m}: {type(exc).__name__}: {exc}')\n"
        "print(json.dumps(failed))\n"
    )
    env = {**os.environ, "PYTHONPATH": str(ROOT.parent)}
    out = subprocess.run([sys.executable, "-c", script, json.dumps(order)], capture_output=True, text=True, env=env, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    assert json.loads(out.stdout.strip().splitlines()[-1]) == []
