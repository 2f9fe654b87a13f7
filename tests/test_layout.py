"""The package layout's rules, read from the source: dependencies point one way.

CLI (jaxrl.train) -> run library (jaxrl.run) -> loop / agents / services -> building blocks ->
envs. Every import counts, at module level or inside a function.
"""

from __future__ import annotations

import ast
import pathlib

ROOT = pathlib.Path(__file__).resolve().parent.parent
PACKAGES = ("jaxrl", "envs")


def _module_name(path: pathlib.Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def import_graph() -> dict[str, set[str]]:
    """{module: the project modules it imports}, for every module of jaxrl/ and envs/."""
    modules = {_module_name(p): p for pkg in PACKAGES for p in (ROOT / pkg).rglob("*.py")}
    graph: dict[str, set[str]] = {}
    for name, path in modules.items():
        deps = set()
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    base = ".".join(package.split(".")[: len(package.split(".")) - node.level + 1]
                                    + ([base] if base else []))
                # `from pkg import mod` imports pkg.mod where that is a module
                targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in modules else base
                           for a in node.names]
            else:
                continue
            for target in targets:
                while target and target not in modules:  # a name inside a module
                    target = target.rpartition(".")[0]
                if target and target != name:
                    deps.add(target)
        graph[name] = deps
    return graph


def _cycle(graph):
    """One import cycle as a list of modules, or None."""
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(m):
        state[m] = 1
        stack.append(m)
        for d in sorted(graph[m]):
            if d.startswith(m + ".") or m.startswith(d + "."):
                continue  # a package and its own submodules
            if state.get(d) == 1:
                return stack[stack.index(d):] + [d]
            if d not in state:
                found = visit(d)
                if found:
                    return found
        stack.pop()
        state[m] = 2
        return None

    for m in sorted(graph):
        if m not in state:
            found = visit(m)
            if found:
                return found
    return None


def test_no_import_cycle():
    assert _cycle(import_graph()) is None, " -> ".join(_cycle(import_graph()))


def test_envs_import_nothing_from_jaxrl():
    bad = {m: sorted(d for d in deps if d.split(".")[0] == "jaxrl")
           for m, deps in import_graph().items() if m.split(".")[0] == "envs"}
    assert not any(bad.values()), {m: d for m, d in bad.items() if d}


def test_the_loop_knows_no_agent():
    deps = import_graph()["jaxrl.loop"]
    assert not [d for d in deps if d.startswith("jaxrl.agents")], deps


def test_only_the_entry_point_imports_the_cli():
    importers = sorted(m for m, deps in import_graph().items() if "jaxrl.train" in deps)
    assert importers == ["jaxrl.__main__"], importers
    benchmarks = [p.name for p in (ROOT / "benchmarks").rglob("*.py")
                  if "jaxrl.train import" in p.read_text()]
    assert not benchmarks, f"benchmarks import the CLI: {benchmarks}"


def test_the_cli_is_thin():
    lines = (ROOT / "jaxrl" / "train.py").read_text().count("\n")
    assert lines <= 250, lines


def test_the_graph_reads_imports():
    # The reader itself: it finds what a module imports, at module level and inside functions.
    graph = import_graph()
    assert {"jaxrl.flags", "jaxrl.run", "jaxrl.episodes"} <= graph["jaxrl.train"]
    assert "jaxrl.algorithm" in graph["jaxrl.loop"]
    assert "envs.lander.render" in graph["envs.lander.lunar_lander"]  # inside make_renderer
