"""The package's modules import each other one way: no cycle in the graph of `import` and
`from ... import` statements (function-level ones included) between sd.* modules."""
from __future__ import annotations

import ast
from pathlib import Path

SD = Path(__file__).resolve().parent.parent / "sd"


def _module_name(path: Path) -> str:
    parts = path.relative_to(SD.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _graph() -> dict[str, set[str]]:
    files = {_module_name(p): p for p in SD.rglob("*.py")}
    graph: dict[str, set[str]] = {name: set() for name in files}
    for name, path in files.items():
        for node in ast.walk(ast.parse(path.read_text())):
            targets = []
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                # `from sd.envs import videos` names a module; `from sd.x import f` the module x
                targets = [f"{node.module}.{a.name}" if f"{node.module}.{a.name}" in files else node.module
                           for a in node.names]
            for target in targets:
                if target in files and target != name:
                    graph[name].add(target)
    return graph


def _cycle(graph):
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(node):
        state[node] = 1
        stack.append(node)
        for nxt in sorted(graph[node]):
            if state.get(nxt) == 1:
                return stack[stack.index(nxt):] + [nxt]
            if nxt not in state and (found := visit(nxt)):
                return found
        stack.pop()
        state[node] = 2
        return None

    for node in sorted(graph):
        if node not in state and (found := visit(node)):
            return found
    return None


def test_no_import_cycles_between_modules():
    graph = _graph()
    # packages import their own submodules to re-export them; a submodule importing its
    # package's public names back would be a cycle through __init__, which is checked too
    assert "sd.masks.specs" in graph["sd.masks.base"]            # the graph sees real edges
    assert "sd.envs.builtin_videos" in graph["sd.envs.video_sources"]
    cycle = _cycle(graph)
    assert cycle is None, " -> ".join(cycle)


def test_the_cycle_finder_finds_a_cycle():
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert _cycle({"a": {"b"}, "b": set()}) is None


def test_nothing_imports_the_top_cli():
    """sd.cli loads the subcommands' modules by name (importlib), an edge this graph cannot
    see: a subcommand importing sd.cli back (for help text, say) would be a hidden loop.
    Help text lives in sd.catalogue, which imports no CLI."""
    graph = _graph()
    assert not [name for name, deps in graph.items() if "sd.cli" in deps]
    assert not [dep for dep in graph["sd.catalogue"] if dep.endswith(".cli")]
