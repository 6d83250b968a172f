"""The compiled-code cache follows every source file (numba alone would not); servolab uses
numba's public API only; the first-use notice scales its time by the machine's speed."""

from __future__ import annotations

import ast
import os
import re
import shutil
from pathlib import Path

import numba
import pytest

import servolab
from servolab import _jit

PACKAGE = Path(servolab.__file__).resolve().parent


def test_cache_dir_is_keyed_by_all_sources():
    if os.environ.get("NUMBA_CACHE_DIR"):
        return  # a user's own cache directory is respected as it is
    assert numba.config.CACHE_DIR.endswith(_jit.source_hash())


def test_editing_a_callee_changes_the_cache_key(tmp_path):
    """Copy the package, change a law kernel only, and the key changes."""
    copy = tmp_path / "servolab"
    shutil.copytree(PACKAGE, copy, ignore=shutil.ignore_patterns("__pycache__"))
    before = _jit.source_hash(copy)
    assert before == _jit.source_hash()
    laws = copy / "kernels" / "laws.py"
    laws.write_text(laws.read_text() + "\n# an edit\n")
    assert _jit.source_hash(copy) != before


#: numba's modules that are its implementation, not its API (issue 38): none may be imported
PRIVATE_MODULES = (
    "compiler", "compiler_machinery", "pipeline", "ir", "ir_utils", "caching", "codegen",
    "registry", "sigutils", "lowering", "untyped_passes", "typed_passes", "object_mode_passes",
    "inline_closurecall", "typeinfer", "funcdesc", "compiler_lock", "base", "cpu", "analysis",
    "rewrites", "bytecode", "interpreter", "dispatcher", "serialize",
)  # fmt: skip


def private_uses(source: str) -> list[str]:
    """What ``source`` (Python text) uses of numba's or llvmlite's internals: an import of a
    module of :data:`PRIVATE_MODULES` or of ``llvmlite.binding``, an assignment to an
    object's ``__class__`` or to a ``_``-attribute of anything but ``self``/``cls``."""
    found = []
    for node in ast.walk(ast.parse(source)):
        names = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module:
            names = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
        for name in names:
            parts = name.split(".")
            if name.startswith("llvmlite.binding") or (
                parts[:2] == ["numba", "core"] and len(parts) > 2 and parts[2] in PRIVATE_MODULES
            ):
                found.append(f"line {node.lineno}: import {name}")
        targets = []
        if isinstance(node, ast.Assign):
            targets = node.targets
        elif isinstance(node, ast.AugAssign | ast.AnnAssign):
            targets = [node.target]
        for target in targets:
            for t in ast.walk(target):
                if not isinstance(t, ast.Attribute):
                    continue
                owner = t.value.id if isinstance(t.value, ast.Name) else ""
                dunder = t.attr.startswith("__") and t.attr.endswith("__")
                private = t.attr.startswith("_") and not dunder and owner not in ("self", "cls")
                if t.attr == "__class__" or private:
                    found.append(f"line {t.lineno}: assignment to .{t.attr}")
    for m in re.finditer(r"setattr\([^,]+,\s*['\"](_\w*)['\"]", source):
        found.append(f"setattr of {m.group(1)}")
    return found


def test_servolab_uses_no_private_numba_or_llvmlite_name():
    """Issue 38: numba's public API only, in every module of the package."""
    bad = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        name = str(path.relative_to(PACKAGE))
        uses = private_uses(path.read_text())
        if uses:
            bad[name] = uses
    assert bad == {}


@pytest.mark.parametrize(
    "line",
    [
        "from numba.core import compiler",
        "from numba.core.typed_passes import NopythonTypeInference",
        "import numba.core.caching",
        "from llvmlite import binding as llvm",
        "import llvmlite.binding",
        "dispatcher.__class__ = Kernel",
        "dispatcher._cache = SharedCodeCache(fn)",
        "fn.py_func._x += 1",
        "setattr(dispatcher, '_cache', None)",
    ],
)
def test_the_private_use_check_finds_each_kind(line):
    assert private_uses(line), line


def test_the_private_use_check_passes_public_api():
    ok = (
        "import numba\nfrom numba import types\nfrom numba.extending import intrinsic\n"
        "from numba.core import cgutils\nimport llvmlite.ir\nself._lock = 1\nx.value = 2\n"
    )
    assert private_uses(ok) == []


def test_the_notice_time_scales_with_the_machines_speed():
    """The quoted range is the reference machine's on a machine as fast or faster, and
    grows in proportion on a slower one (its calibration loop slower by that factor)."""
    ref = _jit.REFERENCE_LOOP_SECONDS
    assert _jit.scaled_range((9, 12), ref) == (9, 12)
    assert _jit.scaled_range((9, 12), ref / 4) == (9, 12)  # not below the reference's
    assert _jit.scaled_range((9, 12), 5 * ref) == (45, 60)
    low, high = _jit.scaled_range((6, 8), 2.5 * ref)
    assert (low, high) == (15, 20) and low < high
    assert _jit.scaled_range((0, 0), ref) == (0, 1)  # a range, never one number
    assert 0 < _jit.machine_speed(repeats=1) < 10  # a time [s], measured


def test_the_notice_quotes_the_scaled_range(monkeypatch, capsys):
    """The line names the engine, the range scaled by the speed measured now, and the
    cache folder; it is printed once per engine and process."""
    monkeypatch.setattr(_jit, "_announced", set())
    monkeypatch.setattr(_jit, "machine_speed", lambda: 3 * _jit.REFERENCE_LOOP_SECONDS)
    monkeypatch.setattr(_jit, "in_disk_cache", lambda engine: False)
    monkeypatch.delenv(_jit.NOTICE_VARIABLE, raising=False)
    if numba.config.DISABLE_JIT:
        return
    assert _jit.announce_first_use("probe")
    low, high = _jit.scaled_range((10, 30), 3 * _jit.REFERENCE_LOOP_SECONDS)
    err = capsys.readouterr().err
    assert f"compiling the probe engine with numba (about {low}-{high} s" in err
    assert numba.config.CACHE_DIR in err
    assert not _jit.announce_first_use("probe")  # once
