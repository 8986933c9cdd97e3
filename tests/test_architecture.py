"""The package's rooms import only rooms below them, and nothing imports in a circle.

Every module's imports are read from its source (``ast``, top-level and
function-level alike) and checked against the room order of DESIGN.md: the
CLI parses and prints; analysis never imports the simulator; the simulator
never reads or writes files; plots imports nothing above it (it draws data it
is handed).

The rules for the model-vs-measurement half (``compare``, ``plots/compare.py``,
``cli/{compare,fit,diagnose}.py``) are checked in tests of their own, so a
failure says which half broke. No function outside the numba kernels is
:data:`MAX_FUNCTION_LINES` lines or longer.
"""

from __future__ import annotations

import ast
from functools import cache
from pathlib import Path

import groanmeter

PACKAGE_DIR = Path(groanmeter.__file__).parent

#: Plumbing every room may use: the version, the errors, the registry and executor patterns,
#: the TOML reader, the sections Ctrl-C and SIGTERM wait for.
PLUMBING = {"package", "errors", "registry", "executors", "tomlfile", "signals"}

#: Room -> the rooms (or single modules) it may import besides itself and PLUMBING, bottom up.
ALLOWED: dict[str, set[str]] = {
    "errors": set(),
    "registry": set(),
    "executors": set(),
    "tomlfile": set(),
    "signals": set(),
    "io": set(),  # Recording, readers, writers (also of simulation results)
    "effects": set(),
    "model": {"effects"},
    # the simulator never touches files: from io only the in-memory Recording nouns
    "sim": {"model", "effects", "groanmeter.io.recording"},
    "analysis": {"io"},  # never the model or the simulator
    "plots": {"groanmeter.io.atomic"},  # draws data it is handed; writes atomically
    "htmlreport": {"groanmeter.io.atomic"},  # the one HTML report builder
    # batch --diagnose runs compare.diagnose per recording (sim: the kernels before forking)
    "batch": {"analysis", "io", "plots", "htmlreport", "compare", "sim", "model", "effects"},
    "compare": {"analysis", "sim", "model", "effects", "io", "plots", "htmlreport"},
    "synth": {"sim", "model", "effects", "io"},
    "cli": {"*"},
    "__main__": {"cli"},
}

#: Modules of the model-vs-measurement half (checked in tests of their own).
COMPARE_MODULES = ("groanmeter.compare", "groanmeter.plots.compare", "groanmeter.cli.compare",
                   "groanmeter.cli.fit", "groanmeter.cli.diagnose")  # fmt: skip

#: A function this long (def line to last line, decorators left out) is split into steps.
MAX_FUNCTION_LINES = 120
#: Modules exempt from the length rule: the numba kernels, one loop each by design.
LONG_FUNCTIONS_ALLOWED = {"groanmeter.sim._kernels"}

#: CLI modules a command module may import (shared options), besides the library.
CLI_SHARED = {"groanmeter.cli.options", "groanmeter.cli.model_options"}


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE_DIR.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


@cache
def _modules() -> dict[str, Path]:
    return {_module_name(p): p for p in sorted(PACKAGE_DIR.rglob("*.py"))}


@cache
def _imports(module: str) -> tuple[tuple[str, int], ...]:
    """Every (imported module, line) of ``module``: groanmeter modules and third-party roots."""
    path = _modules()[module]
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found += [(alias.name, node.lineno) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(base + ([node.module] if node.module else []))
            else:
                base = node.module
            for alias in node.names:  # "from pkg import submodule" imports the submodule
                sub = f"{base}.{alias.name}"
                found.append((sub if sub in _modules() else base, node.lineno))
    return tuple(found)


def _internal(module: str) -> list[tuple[str, int]]:
    return [(t, line) for t, line in _imports(module) if t.split(".")[0] == "groanmeter"]


def _room(module: str) -> str:
    parts = module.split(".")
    return "package" if len(parts) == 1 else parts[1]


def _is_compare(module: str) -> bool:
    return any(module == m or module.startswith(m + ".") for m in COMPARE_MODULES)


def _allowed(source: str, target: str) -> bool:
    room, target_room = _room(source), _room(target)
    rules = ALLOWED[room]
    return (
        target_room in (room, *PLUMBING)
        or "*" in rules
        or target_room in rules
        or any(target == m or target.startswith(m + ".") for m in rules)
    )


def _violations(*, compare: bool) -> list[str]:
    out = []
    for module in _modules():
        if _is_compare(module) != compare:
            continue
        for target, line in _internal(module):
            if not _allowed(module, target):
                out.append(f"{module} (line {line}) imports {target}")
    return out


def test_every_module_is_in_a_known_room():
    assert sorted({_room(m) for m in _modules()} - set(ALLOWED) - {"package"}) == []


def test_rooms_import_only_rooms_below_them():
    assert _violations(compare=False) == []


def test_compare_modules_import_only_rooms_below_them():
    assert _violations(compare=True) == []


def test_the_room_rules_catch_an_upward_import():
    """The checker itself: known-bad edges are refused, known-good ones allowed."""
    assert not _allowed("groanmeter.sim.result", "groanmeter.io.hdf5")
    assert _allowed("groanmeter.sim.result", "groanmeter.io.recording")
    assert not _allowed("groanmeter.analysis.events", "groanmeter.sim.fast")
    assert not _allowed("groanmeter.plots.sweep_map", "groanmeter.sim.sweep")
    assert _allowed("groanmeter.plots.figure", "groanmeter.io.atomic")
    assert not _allowed("groanmeter.io.readers", "groanmeter.analysis.events")
    assert _allowed("groanmeter.cli.sweep", "groanmeter.sim.sweep")


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one node (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(node: str) -> None:
        index[node] = low[node] = len(index)
        stack.append(node)
        on_stack.add(node)
        for nxt in graph.get(node, ()):
            if nxt not in index:
                visit(nxt)
                low[node] = min(low[node], low[nxt])
            elif nxt in on_stack:
                low[node] = min(low[node], index[nxt])
        if low[node] == index[node]:
            component = []
            while True:
                top = stack.pop()
                on_stack.discard(top)
                component.append(top)
                if top == node:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for node in sorted(graph):
        if node not in index:
            visit(node)
    return sorted(found)


def _module_graph(*, with_compare: bool) -> dict[str, set[str]]:
    graph = {}
    for module in _modules():
        if with_compare or not _is_compare(module):
            graph[module] = {
                t
                for t, _ in _internal(module)
                if t != module and (with_compare or not _is_compare(t))
            }
    return graph


def _room_graph(*, with_compare: bool) -> dict[str, set[str]]:
    graph: dict[str, set[str]] = {}
    for module, targets in _module_graph(with_compare=with_compare).items():
        room = _room(module)
        graph.setdefault(room, set()).update(_room(t) for t in targets if _room(t) != room)
    return graph


def test_no_import_cycles_between_modules():
    assert _cycles(_module_graph(with_compare=False)) == []


def test_no_import_cycles_between_rooms():
    assert _cycles(_room_graph(with_compare=False)) == []


def test_no_import_cycles_with_the_compare_modules():
    assert _cycles(_module_graph(with_compare=True)) == []
    assert _cycles(_room_graph(with_compare=True)) == []


def test_the_cycle_finder_finds_a_cycle():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert _cycles({"a": {"b"}, "b": set()}) == []


def _matplotlib_users(*, compare: bool) -> list[str]:
    return [
        f"{module} (line {line})"
        for module in _modules()
        if _is_compare(module) == compare and _room(module) != "plots"
        for target, line in _imports(module)
        if target.split(".")[0] == "matplotlib"
    ]


def test_only_plots_draws_figures():
    assert _matplotlib_users(compare=False) == []


def test_compare_draws_its_figures_in_plots():
    assert _matplotlib_users(compare=True) == []


def _cli_cross_imports(*, compare: bool) -> list[str]:
    return [
        f"{module} (line {line}) imports {target}"
        for module in _modules()
        if _room(module) == "cli" and _is_compare(module) == compare
        for target, line in _internal(module)
        if _room(target) == "cli" and target not in CLI_SHARED | {module}
        and module != "groanmeter.cli.main"
    ]  # fmt: skip


def test_cli_commands_share_only_the_options_modules():
    assert _cli_cross_imports(compare=False) == []


def test_compare_commands_share_only_the_options_modules():
    assert _cli_cross_imports(compare=True) == []


def _function_lengths(source: str) -> list[tuple[int, str, int]]:
    """(lines, qualified name, first line) of every function and method in ``source``."""
    found = []

    def visit(node: ast.AST, prefix: str) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef):
                name = prefix + child.name
                found.append((child.end_lineno - child.lineno + 1, name, child.lineno))
                visit(child, name + ".")
            elif isinstance(child, ast.ClassDef):
                visit(child, prefix + child.name + ".")
            else:
                visit(child, prefix)

    visit(ast.parse(source), "")
    return found


def test_no_function_is_too_long():
    """Every function outside the numba kernels reads as named steps: under 120 lines."""
    too_long = [
        f"{module}.{name} (line {line}): {length} lines"
        for module, path in _modules().items()
        if module not in LONG_FUNCTIONS_ALLOWED
        for length, name, line in _function_lengths(path.read_text())
        if length >= MAX_FUNCTION_LINES
    ]
    assert too_long == []


def test_the_length_rule_measures_def_to_last_line():
    """The checker itself: nested functions and methods are measured, decorators are not."""
    body = "\n".join(f"    x{i} = {i}" for i in range(118))
    source = f"@dec\ndef short():\n{body}\n\nclass A:\n    def m(self):\n        def inner():\n"
    source += "\n".join(f"            y{i} = {i}" for i in range(119)) + "\n"
    lengths = {name: length for length, name, _ in _function_lengths(source)}
    assert lengths == {"short": 119, "A.m": 121, "A.m.inner": 120}
