"""The compiled-code cache follows every source file (numba alone would not)."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import numba

import servolab
from servolab import _jit


def test_cache_dir_is_keyed_by_all_sources():
    if os.environ.get("NUMBA_CACHE_DIR"):
        return  # a user's own cache directory is respected as it is
    assert numba.config.CACHE_DIR.endswith(_jit.source_hash())


def test_editing_a_callee_changes_the_cache_key(tmp_path):
    """Copy the package, change a law kernel only, and the key changes."""
    copy = tmp_path / "servolab"
    shutil.copytree(
        Path(servolab.__file__).resolve().parent, copy, ignore=shutil.ignore_patterns("__pycache__")
    )
    before = _jit.source_hash(copy)
    assert before == _jit.source_hash()
    laws = copy / "kernels" / "laws.py"
    laws.write_text(laws.read_text() + "\n# an edit\n")
    assert _jit.source_hash(copy) != before
