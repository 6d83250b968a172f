"""The layout of ``servolab.hardware`` and ``servolab.course`` (issue 44): small modules
with one job, names that collide with no other module of servolab, no import circle (at
module or function level), and the course's exercises gathered explicitly, one module per
notebook."""

from __future__ import annotations

import ast
import importlib
from pathlib import Path

import pytest

#: the repository (found upwards: the file may move into a subfolder of tests/)
ROOT = next(p for p in Path(__file__).resolve().parents if (p / "pyproject.toml").is_file())
PACKAGE = ROOT / "servolab"
OURS = ("servolab.hardware", "servolab.course")
#: the longest module of the lab and the course [lines]
MAX_LINES = 600


def _modules() -> dict[str, Path]:
    """Every module of servolab by dotted name (a package by its ``__init__``)."""
    found = {}
    for path in PACKAGE.rglob("*.py"):
        if "released" in path.parts:
            continue
        parts = path.relative_to(ROOT).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        found[name] = path
    return found


def _ours(name: str) -> bool:
    return any(name == p or name.startswith(p + ".") for p in OURS)


def _imports(name: str, path: Path, modules: dict[str, Path]) -> set[str]:
    """The servolab modules ``name`` imports anywhere in its code (module or function
    level; ``from a import b`` counts as ``a.b`` when that is a module, else ``a``)."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(up + ([base] if base else []))
            targets = [
                f"{base}.{a.name}" if f"{base}.{a.name}" in modules else base for a in node.names
            ]
        else:
            continue
        out |= {t for t in targets if t in modules and t != name}
    return out


def _cycle_through(start: str, graph: dict[str, set[str]]) -> list[str] | None:
    """A shortest import path from ``start`` back to itself, or None."""
    frontier, seen = [[start]], {start}
    while frontier:
        nxt = []
        for route in frontier:
            for m in sorted(graph.get(route[-1], ())):
                if m == start:
                    return route + [m]
                if m not in seen:
                    seen.add(m)
                    nxt.append(route + [m])
        frontier = nxt
    return None


def test_no_import_circle_through_the_lab_or_the_course():
    """Neither at module level nor inside a function (an import of a package counts as
    an import of its ``__init__``)."""
    modules = _modules()
    graph = {n: _imports(n, p, modules) for n, p in modules.items()}
    circles = [c for n in sorted(modules) if _ours(n) and (c := _cycle_through(n, graph))]
    assert not circles, " ; ".join(" -> ".join(c) for c in circles)


def test_module_names_do_not_collide_with_another_servolab_module():
    by_file: dict[str, list[str]] = {}
    for name, path in _modules().items():
        if not path.name.startswith("__"):  # __init__, __main__: a package's, by role
            by_file.setdefault(path.name, []).append(name)
    clashes = {f: ns for f, ns in by_file.items() if len(ns) > 1 and any(map(_ours, ns))}
    assert not clashes, clashes


def test_lab_and_course_modules_are_short():
    long = {
        n: k
        for n, p in _modules().items()
        if _ours(n) and (k := len(p.read_text().splitlines())) > MAX_LINES
    }
    assert not long, long


def test_the_exercises_are_gathered_explicitly_one_module_per_notebook():
    from servolab import course
    from servolab.course import bank

    assert [e.id for e in course.exercises()] == [e.id for e in bank.EXERCISES]
    assert [e.id for m in bank.MODULES for e in m.EXERCISES] == [e.id for e in bank.EXERCISES]
    notebooks = sorted(p.stem for p in (ROOT / "notebooks").glob("[0-9][0-9]_*.ipynb"))
    assert [m.__name__.rpartition(".")[2] for m in bank.MODULES] == [f"nb{n}" for n in notebooks]
    for m in bank.MODULES:  # each module holds the exercises of its notebook only
        assert {e.notebook for e in m.EXERCISES} == {m.__name__.rpartition(".nb")[2][:2]}


def test_importing_an_exercise_module_registers_nothing():
    """A module's exercises exist in its ``EXERCISES`` only: importing it again (a fresh
    copy) changes neither the course's list nor raises a duplicate."""
    from servolab import course
    from servolab.course.bank import nb01_servo_and_friction as nb01

    before = [e.id for e in course.exercises()]
    spec = importlib.util.find_spec(nb01.__name__)
    again = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(again)
    assert [e.id for e in again.EXERCISES] == [e.id for e in nb01.EXERCISES]
    assert [e.id for e in course.exercises()] == before


@pytest.mark.parametrize(
    "name",
    ["Rig", "Emulator", "Faults", "VirtualPort", "Sample", "LoopStats", "read_log", "run", "setup"],
)
def test_the_lab_keeps_its_public_names(name):
    from servolab import hardware

    assert name in hardware.__all__ and getattr(hardware, name)
