"""The tree is ruff clean (the project's lint configuration is in pyproject.toml)."""

from __future__ import annotations

import ast
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def _ruff(*args: str) -> subprocess.CompletedProcess:
    ruff = shutil.which("ruff")
    if ruff is None:
        pytest.fail("ruff is not installed (it is part of the test extra)")
    return subprocess.run([ruff, *args], cwd=ROOT, capture_output=True, text=True)


def test_ruff_is_clean():
    out = _ruff("check", "servolab", "derivations", "tests", "benchmarks", "book/_ext")
    assert out.returncode == 0, out.stdout + out.stderr


def test_ruff_format_is_clean():
    """servolab, tests, benchmarks and the book's extensions are as ``ruff format`` writes
    them. (derivations/ is not: its long report strings would exceed the line length once
    re-indented.)"""
    out = _ruff("format", "--check", "servolab", "tests", "benchmarks", "book/_ext")
    assert out.returncode == 0, out.stdout + out.stderr


#: The most positional parameters a function of servolab may take (issue 26): more
#: belong together as one named bundle (a NamedTuple, as ``servolab.data.layout.Model``).
MAX_POSITIONAL = 8


def long_signatures(root: Path) -> list[str]:
    """``file:line name (count)`` of every def and lambda below ``root`` (closures too)
    with more than ``MAX_POSITIONAL`` positional parameters (``self`` and ``*args``
    count; keyword-only ones do not)."""
    found = []
    for path in sorted(root.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.Lambda):
                a = node.args
                count = len(a.posonlyargs) + len(a.args) + (a.vararg is not None)
                if count > MAX_POSITIONAL:
                    name = getattr(node, "name", "<lambda>")
                    found.append(f"{path.relative_to(root)}:{node.lineno} {name} ({count})")
    return found


def test_no_function_takes_more_than_eight_positional_parameters():
    assert long_signatures(ROOT / "servolab") == []


def test_the_signature_check_sees_closures_lambdas_and_star_args(tmp_path):
    (tmp_path / "m.py").write_text(
        "def outer():\n"
        "    def inner(a, b, c, d, e, f, g, h, i): ...\n"
        "    return lambda a, b, c, d, e, f, g, h, *rest: 0\n"
        "def fine(a, b, c, d, e, f, g, h, *, i, j): ...\n"
    )
    assert long_signatures(tmp_path) == ["m.py:2 inner (9)", "m.py:3 <lambda> (9)"]
