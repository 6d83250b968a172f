"""The book's ``execute_ahead`` extension (``book/_ext/execute_ahead.py``): the notebooks to
be read are executed in parallel into myst-nb's cache, where myst-nb then finds them.

The notebooks here are tiny and wait for each other: each writes a file when it starts and
waits for the other's, so both succeed only if they run at the same time (no timing is
asserted).
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import SimpleNamespace

import nbformat
import pytest

ROOT = Path(__file__).resolve().parents[2]


def _extension():
    path = ROOT / "book" / "_ext" / "execute_ahead.py"
    spec = importlib.util.spec_from_file_location("_servolab_execute_ahead", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


ahead = _extension()

#: a cell that says it started and waits (up to 60 s) for the notebook named ``other``
MEET = """
import pathlib, time
pathlib.Path("{me}.started").touch()
for _ in range(600):
    if pathlib.Path("{other}.started").exists():
        break
    time.sleep(0.1)
else:
    raise RuntimeError("{other} never started beside {me}")
print("met {other}")
"""

TEXT_NOTEBOOK = """---
file_format: mystnb
kernelspec:
  name: python3
  display_name: Python 3
---
# A MyST text notebook

```{{code-cell}} python
{code}
```
"""


def _notebook(folder: Path, name: str, code: str) -> Path:
    nb = nbformat.v4.new_notebook()
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3"}
    nb.cells = [nbformat.v4.new_markdown_cell(f"# {name}"), nbformat.v4.new_code_cell(code)]
    path = folder / f"{name}.ipynb"
    nbformat.write(nb, path)
    return path


def _env(folder: Path):
    """What the extension reads of Sphinx's environment: myst-nb's and MyST's configuration
    (as myst-nb sets them) and the path of a document."""
    from myst_nb.core.config import NbParserConfig
    from myst_parser.config.main import MdParserConfig

    config = NbParserConfig(
        execution_mode="cache", execution_cache_path=str(folder / "cache"), execution_timeout=90
    )
    suffix = {"text": ".md", "plain": ".md"}
    return SimpleNamespace(
        mystnb_config=config,
        myst_config=MdParserConfig(),
        doc2path=lambda doc: str(folder / f"{doc}{suffix.get(doc, '.ipynb')}"),
    )


def _read(path: Path, env):
    from myst_nb.core.read import create_nb_reader

    text = path.read_text()
    return create_nb_reader(str(path), env.myst_config, env.mystnb_config, text).read(text)


@pytest.mark.slow
def test_notebooks_run_side_by_side_into_the_cache_myst_nb_reads(tmp_path, monkeypatch):
    from jupyter_cache import get_cache

    monkeypatch.setattr(ahead.os, "cpu_count", lambda: 2)  # two processes whatever the machine
    _notebook(tmp_path, "a", MEET.format(me="a", other="text"))
    (tmp_path / "text.md").write_text(TEXT_NOTEBOOK.format(code=MEET.format(me="text", other="a")))
    _notebook(tmp_path, "broken", "raise ValueError('on purpose')")
    (tmp_path / "plain.md").write_text("# Not a notebook\n")
    env = _env(tmp_path)
    ahead.execute_ahead(None, env, ["a", "text", "broken", "plain"])

    cache = get_cache(str(tmp_path / "cache"))
    stored = {Path(r.uri).name for r in cache.list_cache_records()}
    assert stored == {"a.ipynb", "text.md"}  # the failed notebook is left to myst-nb
    for name, other in (("a.ipynb", "text"), ("text.md", "a")):
        # what myst-nb reads from the page matches the stored copy, with its output
        record = cache.match_cache_notebook(_read(tmp_path / name, env))
        assert record.data["execution_seconds"] > 0
        _, executed = cache.merge_match_into_notebook(_read(tmp_path / name, env))
        outputs = [o for c in executed.cells if c.cell_type == "code" for o in c.outputs]
        assert [o.get("text", "").strip() for o in outputs] == [f"met {other}"]
    # a second pass finds nothing to do: every notebook stored is matched, none run again
    for started in tmp_path.glob("*.started"):
        started.unlink()
    ahead.execute_ahead(None, env, ["a", "text"])
    assert not list(tmp_path.glob("*.started"))


def test_only_the_cache_mode_executes_ahead(tmp_path):
    env = _env(tmp_path)
    _notebook(tmp_path, "a", "open('ran', 'w').close()")
    for changes in ({"execution_mode": "force"}, {"execution_in_temp": True}):
        env.mystnb_config = env.mystnb_config.copy(**changes)
        ahead.execute_ahead(None, env, ["a"])
        assert not (tmp_path / "ran").exists() and not (tmp_path / "cache").exists()
        env = _env(tmp_path)


def test_a_cells_time_is_read_and_its_stamps_removed():
    cell = nbformat.v4.new_code_cell("pass")
    cell.metadata["execution"] = {
        "iopub.execute_input": "2026-12-17T10:00:01.250000Z",
        "shell.execute_reply": "2026-12-17T10:00:03.000000Z",
    }
    assert ahead._cell_seconds(cell) == 1.75
    assert "execution" not in cell.metadata  # else the stored copy never matches the page
    assert ahead._cell_seconds(nbformat.v4.new_code_cell("pass")) == 0.0
