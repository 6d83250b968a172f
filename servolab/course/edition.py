"""The student edition: the notebooks without their solutions, outputs cleared, checks kept.

A code cell tagged ``solution`` (metadata ``exercise: "NN.k"``) becomes the exercise's stub
(:attr:`servolab.course.core.Exercise.stub`: the variable the check reads, set to ``...``, or a
function whose body is ``...``), so that its check says "not yet" instead of failing with a
NameError. A markdown cell tagged ``solution`` is dropped. Cells tagged ``check`` stay.

Notebooks are read and written as JSON (nbformat 4), without importing nbformat.
"""

from __future__ import annotations

import copy
import json
from pathlib import Path

from servolab.course.core import CourseError, get

#: where the notebooks are in a source checkout
NOTEBOOKS = Path(__file__).resolve().parents[2] / "notebooks"


def tags(cell: dict) -> list[str]:
    """The tags of a notebook cell (a dict of the notebook's JSON)."""
    return list(cell.get("metadata", {}).get("tags", []))


def _lines(text: str) -> list[str]:
    parts = text.split("\n")
    return [p + "\n" for p in parts[:-1]] + [parts[-1]]


def student_notebook(nb: dict) -> dict:
    """A copy of the notebook ``nb`` (its JSON as a dict) as the student edition has it."""
    out = copy.deepcopy(nb)
    cells = []
    for cell in out["cells"]:
        if "solution" in tags(cell):
            if cell["cell_type"] != "code":
                continue
            ex = cell.get("metadata", {}).get("exercise")
            if ex is None:
                raise CourseError("a code cell tagged 'solution' has no metadata 'exercise'")
            stub = {
                "cell_type": "code",
                "execution_count": None,
                "metadata": {"exercise": ex, "tags": ["stub"]},
                "outputs": [],
                "source": _lines(get(ex).stub.rstrip("\n")),
            }
            if "id" in cell:
                stub["id"] = cell["id"]
            cells.append(stub)
            continue
        if cell["cell_type"] == "code":
            cell["outputs"] = []
            cell["execution_count"] = None
        cells.append(cell)
    out["cells"] = cells
    return out


def student_edition(out_dir: str | Path, notebooks: str | Path = NOTEBOOKS) -> list[Path]:
    """Write the student edition of every notebook in ``notebooks`` to ``out_dir``.

    Returns the paths written. :class:`CourseError` (one line) for a source folder without
    notebooks or an ``out_dir`` that is a file or the source folder itself, before writing.
    """
    src, out = Path(notebooks), Path(out_dir)
    paths = sorted(src.glob("*.ipynb")) if src.is_dir() else []
    if not paths:
        raise CourseError(f"no notebooks (*.ipynb) in {str(src)!r}")
    if out.exists() and not out.is_dir():
        raise CourseError(f"OUT {str(out)!r} is a file; give a folder (it is created)")
    if out.resolve() == src.resolve():
        raise CourseError(f"OUT {str(out)!r} is the instructor's folder; give another one")
    editions = []
    for p in paths:
        try:
            editions.append((p.name, student_notebook(json.loads(p.read_text("utf-8")))))
        except (ValueError, KeyError) as err:
            raise CourseError(f"{p.name} is not a notebook ({type(err).__name__}: {err})") from None
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for name, nb in editions:
        (out / name).write_text(json.dumps(nb, indent=1, ensure_ascii=False) + "\n", "utf-8")
        written.append(out / name)
    return written
