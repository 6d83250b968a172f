"""The package's layout: no import circle, no two modules with one file name, none too long.

The import graph is read from the sources with :mod:`ast` (nothing is imported), with
imports inside functions counted as well as module-level ones: a circle that closes only
when a function runs is still a circle a reader must untangle. ``from servolab import x``
and ``servolab.x`` (after ``import servolab``) are resolved through the package's lazy
table (``servolab/__init__.py``: ``_OBJECTS`` and ``_LAZY``) to the module that defines
``x``; the root ``__init__`` itself imports nothing when loaded.
"""

from __future__ import annotations

import ast
import tomllib
from collections import defaultdict
from functools import cache
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PACKAGE = ROOT / "servolab"
#: The longest a module may be, in lines.
MAX_LINES = 600
#: File names that many packages have by convention.
SHARED_NAMES = {"__init__.py", "__main__.py"}


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


@cache
def modules() -> dict[str, Path]:
    """Every module of servolab: dotted name -> file (the released notebooks excluded)."""
    return {
        module_name(path): path
        for path in sorted(PACKAGE.rglob("*.py"))
        if "released" not in path.relative_to(PACKAGE).parts
    }


@cache
def lazy_table() -> dict[str, str]:
    """``servolab``'s names loaded on first use: name -> the module that defines it."""
    tree = ast.parse((PACKAGE / "__init__.py").read_text())
    table: dict[str, str] = {}
    for node in tree.body:
        target = node.targets[0] if isinstance(node, ast.Assign) else None
        if isinstance(node, ast.AnnAssign):
            target = node.target
        if not isinstance(target, ast.Name) or target.id not in ("_OBJECTS", "_LAZY"):
            continue
        value = ast.literal_eval(node.value)
        if isinstance(value, dict):
            for name, item in value.items():
                table[name] = item[0] if isinstance(item, tuple) else item
        else:  # a sequence of submodule names
            table.update({name: f"servolab.{name}" for name in value})
    return table


def resolve(base: str, name: str | None) -> str | None:
    """The module that ``from base import name`` (or ``import base``) loads, if servolab's."""
    if base != "servolab" and not base.startswith("servolab."):
        return None
    if name is not None and f"{base}.{name}" in modules():
        return f"{base}.{name}"
    if base == "servolab" and name is not None:
        return lazy_table().get(name)
    return base if base in modules() else None


def imports_of(name: str, path: Path) -> set[str]:
    """The servolab modules that module ``name`` imports, anywhere in its body."""
    tree = ast.parse(path.read_text(), filename=str(path))
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found: set[str | None] = set()
    root_aliases: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name == "servolab":
                    root_aliases.add(alias.asname or "servolab")
                else:
                    found.add(resolve(alias.name, None))
                    if alias.asname is None and alias.name.startswith("servolab."):
                        root_aliases.add("servolab")
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(anchor + ([base] if base else []))
            for alias in node.names:
                found.add(resolve(base, alias.name))
        elif (
            isinstance(node, ast.Call)
            and isinstance(node.func, ast.Attribute)
            and node.func.attr == "import_module"
            and node.args
            and isinstance(node.args[0], ast.Constant)
            and isinstance(node.args[0].value, str)
        ):
            found.add(resolve(node.args[0].value, None))
    if root_aliases:  # servolab.x after ``import servolab``: the lazy table's module of x
        for node in ast.walk(tree):
            if (
                isinstance(node, ast.Attribute)
                and isinstance(node.value, ast.Name)
                and node.value.id in root_aliases
            ):
                found.add(resolve("servolab", node.attr))
    if name == "servolab":  # the lazy table is read on use, not on import
        found = set()
    found.discard(None)
    found.discard(name)
    found.discard("servolab")  # the root loads nothing (its names are resolved above)
    return {module for module in found if module is not None}


def import_graph() -> dict[str, set[str]]:
    return {name: imports_of(name, path) for name, path in modules().items()}


def circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Each strongly connected group of more than one module, as one circle through it."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    groups: list[list[str]] = []

    def visit(node: str) -> None:  # Tarjan's algorithm; the graph is small
        index[node] = low[node] = len(index)
        stack.append(node)
        on_stack.add(node)
        for nxt in sorted(graph.get(node, ())):
            if nxt not in index:
                visit(nxt)
                low[node] = min(low[node], low[nxt])
            elif nxt in on_stack:
                low[node] = min(low[node], index[nxt])
        if low[node] == index[node]:
            group = []
            while True:
                item = stack.pop()
                on_stack.discard(item)
                group.append(item)
                if item == node:
                    break
            if len(group) > 1:
                groups.append(sorted(group))

    for node in sorted(graph):
        if node not in index:
            visit(node)
    return [one_circle(graph, group) for group in groups]


def one_circle(graph: dict[str, set[str]], group: list[str]) -> list[str]:
    """A shortest path from the group's first module back to it, inside the group."""
    start, members = group[0], set(group)
    paths = {start: [start]}
    frontier = [start]
    while frontier:
        following = []
        for node in frontier:
            for nxt in sorted(graph[node] & members):
                if nxt == start:
                    return paths[node] + [start]
                if nxt not in paths:
                    paths[nxt] = paths[node] + [nxt]
                    following.append(nxt)
        frontier = following
    return group


def test_no_import_circle():
    found = circles(import_graph())
    assert not found, "import circles (module or function level):\n" + "\n".join(
        " -> ".join(circle) for circle in found
    )


def test_the_graph_sees_function_level_and_lazy_imports(tmp_path):
    # the reader of the graph is itself checked: a circle made only by an import inside a
    # function, through the lazy table, is found
    assert "servolab.simulation" in lazy_table().values()
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}
    assert circles(graph) == [["a", "b", "c", "a"]]
    source = tmp_path / "x.py"
    source.write_text("def f():\n    import servolab\n    return servolab.simulate\n")
    assert imports_of("servolab.x", source) == {lazy_table()["simulate"]}
    source.write_text("def f():\n    from servolab import scenarios\n")
    assert imports_of("servolab.x", source) == {"servolab.scenarios"}


def test_no_two_modules_share_a_file_name():
    by_name: dict[str, list[str]] = defaultdict(list)
    for path in modules().values():
        if path.name not in SHARED_NAMES:
            by_name[path.name].append(str(path.relative_to(ROOT)))
    shared = {name: paths for name, paths in by_name.items() if len(paths) > 1}
    assert not shared, "file names used by more than one module:\n" + "\n".join(
        f"{name}: {', '.join(paths)}" for name, paths in sorted(shared.items())
    )


def test_no_module_over_the_line_limit():
    long = {
        str(path.relative_to(ROOT)): lines
        for path in modules().values()
        if (lines := len(path.read_text().splitlines())) > MAX_LINES
    }
    assert not long, f"modules over {MAX_LINES} lines:\n" + "\n".join(
        f"{path}: {lines}" for path, lines in sorted(long.items())
    )


def test_pyproject_installs_every_package_folder_and_derivations_under_its_own_name():
    """setuptools lists the packages it installs by name (pyproject.toml): every folder of
    servolab/ with an ``__init__.py``, and derivations/ as ``servolab_derivations`` (not
    as a top-level ``derivations``, a name another distribution could take)."""
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    folders = {module_name(p) for p in PACKAGE.rglob("__init__.py")}
    listed = set(config["packages"])
    assert listed - {"servolab_derivations"} == folders, (
        f"pyproject.toml [tool.setuptools] packages: add {sorted(folders - listed)}, "
        f"remove {sorted(listed - folders - {'servolab_derivations'})}"
    )
    assert config["package-dir"] == {"servolab_derivations": "derivations"}
    assert not any(name == "derivations" or name.startswith("derivations.") for name in listed)


def test_the_lazy_table_names_modules_that_define_its_names():
    """Every short name of ``servolab`` (``sl.engine``, ``sl.model``, ``sl.Scenario``, ...)
    leads to a module of the tree, and an object's module defines it (read with ast)."""
    tree = ast.parse((PACKAGE / "__init__.py").read_text())
    tables = {
        node.targets[0].id: ast.literal_eval(node.value)
        for node in tree.body
        if isinstance(node, ast.Assign) and isinstance(node.targets[0], ast.Name)
    }
    missing = {n: m for n, m in tables["_LAZY"].items() if m not in modules()}
    assert not missing, f"servolab's lazy table names no module for {missing}"
    for name, (module, attribute) in tables["_OBJECTS"].items():
        assert module in modules(), (name, module)
        body = ast.parse(modules()[module].read_text()).body
        defined = {n.name for n in body if isinstance(n, ast.FunctionDef | ast.ClassDef)}
        defined |= {
            a.asname or a.name for n in body if isinstance(n, ast.ImportFrom) for a in n.names
        }
        assert attribute in defined, f"{module} defines no {attribute} (servolab.{name})"
