"""Print a pip constraints file pinning every runtime dependency of pyproject.toml at its
declared lower bound (``name>=X`` -> ``name==X``), for the lowest-versions smoke venv of
``.ci/run``: ``python .ci/lower_bounds.py > constraints.txt; pip install -c constraints.txt .``
A dependency without a lower bound is an error: each must name the oldest version tested.
"""

from __future__ import annotations

import re
import sys
import tomllib
from pathlib import Path

PYPROJECT = Path(__file__).resolve().parents[1] / "pyproject.toml"


def lower_bounds(pyproject: Path = PYPROJECT) -> list[str]:
    """``name==lower`` for each entry of ``[project] dependencies``."""
    deps = tomllib.loads(pyproject.read_text())["project"]["dependencies"]
    pins = []
    for dep in deps:
        name = re.match(r"\s*([A-Za-z0-9_.\-]+)", dep).group(1)
        lower = re.search(r">=\s*([\w.]+)", dep)
        if not lower:
            raise SystemExit(f"{pyproject}: dependency {dep!r} has no lower bound (>=)")
        pins.append(f"{name}=={lower.group(1)}")
    return pins


if __name__ == "__main__":
    print("\n".join(lower_bounds(Path(sys.argv[1]) if len(sys.argv) > 1 else PYPROJECT)))
