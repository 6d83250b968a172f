"""Execute the book's notebooks ahead of Sphinx's reading, in parallel, into myst-nb's cache.

With ``execute_notebooks: cache`` myst-nb executes a notebook when Sphinx reads its page, one
page after another: on a 2-core machine the book's notebooks took 198 s in a row, one core
idle. Before Sphinx reads (``env-before-read-docs``), this extension executes every page to be
read that is a notebook (a ``.ipynb`` or a MyST text notebook) and that myst-nb's cache does
not hold, one notebook per process on every core, and stores each in that cache as myst-nb
stores it (jupyter-cache's ``add_nb_to_project`` and ``cache_notebook_bundle``, with the
execution time): myst-nb then finds every page cached ("Using cached notebook"). The build's
log gives each notebook's time and its slowest cell's, measured as it ran beside the others.

Each notebook runs as myst-nb would run it (jupyter-cache's ``single_nb_execution`` in the
notebook's own folder, with the book's cell timeout and ``allow_errors``), in a process of
its own (``python execute_ahead.py``); with ``run_in_temp: true`` this extension does
nothing. The longest notebooks start first, by their time in an earlier build's cache
record. A notebook that fails here is not stored: myst-nb executes it again while reading
and reports the failure as it always does. Pages that myst-nb's configuration treats
specially (excluded from execution, file-level ``mystnb`` options, kernel aliases) are left
to myst-nb.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor, as_completed
from pathlib import Path, PurePosixPath


def _pending(env, docnames: list[str], cache) -> list[tuple[Path, object, dict | None]]:
    """The pages of ``docnames`` that are notebooks myst-nb would execute and that ``cache``
    does not hold, as (path, notebook, read format)."""
    from myst_nb.core.read import create_nb_reader

    nb_config = env.mystnb_config
    found = []
    for docname in docnames:
        path = Path(env.doc2path(docname))
        text = path.read_text(encoding="utf8")
        reader = create_nb_reader(str(path), env.myst_config, nb_config, text)
        if reader is None:
            continue
        notebook = reader.read(text)
        posix = PurePosixPath(path.as_posix())
        if (
            any(posix.match(p) for p in nb_config.execution_excludepatterns)
            or nb_config.metadata_key in notebook.metadata
            or nb_config.kernel_rgx_aliases
        ):
            continue
        try:
            cache.match_cache_notebook(notebook)
        except KeyError:
            found.append((path, notebook, reader.read_fmt))
    return found


def _earlier_seconds(cache) -> dict[str, float]:
    """Execution time [s] of each page in an earlier build's cache records, by path."""
    return {
        record.uri: float((record.data or {}).get("execution_seconds") or 0.0)
        for record in cache.list_cache_records()
    }


def _execute(path: Path, notebook, timeout: int | None, allow_errors: bool) -> tuple:
    """Run ``notebook`` (of ``path``) in a process of its own; return (executed notebook or
    None, seconds, slowest cell's seconds, error text or None)."""
    import nbformat

    with tempfile.TemporaryDirectory() as tmp:
        given, done = Path(tmp) / "in.ipynb", Path(tmp) / "out.ipynb"
        nbformat.write(notebook, given)
        cmd = [sys.executable, __file__, str(given), str(path.parent), str(done),
               json.dumps({"timeout": timeout, "allow_errors": allow_errors})]  # fmt: skip
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode != 0 or not done.exists():
            return None, math.nan, math.nan, proc.stderr[-2000:] or f"exit {proc.returncode}"
        report = json.loads(proc.stdout.strip().splitlines()[-1])  # the report is the last line
        executed = nbformat.read(done, as_version=4) if report["error"] is None else None
        return executed, report["seconds"], report["slowest_cell"], report["error"]


def execute_ahead(app, env, docnames: list[str]) -> None:
    """Sphinx ``env-before-read-docs``: execute the pending notebooks of ``docnames`` in
    parallel and store them in myst-nb's cache (see the module's docstring)."""
    nb_config = getattr(env, "mystnb_config", None)
    if nb_config is None or nb_config.execution_mode != "cache" or nb_config.execution_in_temp:
        return
    from jupyter_cache import get_cache
    from jupyter_cache.base import CacheBundleIn
    from sphinx.util import logging

    logger = logging.getLogger(__name__)
    cache = get_cache(nb_config.execution_cache_path or ".jupyter_cache")
    jobs = _pending(env, docnames, cache)
    if not jobs:
        return
    earlier = _earlier_seconds(cache)
    jobs.sort(key=lambda job: -earlier.get(str(job[0]), 0.0))
    workers = min(len(jobs), os.cpu_count() or 1)
    logger.info(f"execute_ahead: {len(jobs)} notebook(s) in {workers} process(es)")
    timeout, allow = nb_config.execution_timeout, nb_config.execution_allow_errors
    with ThreadPoolExecutor(max_workers=workers) as pool:
        futures = {pool.submit(_execute, path, nb, timeout, allow): (path, fmt)
                   for path, nb, fmt in jobs}  # fmt: skip
        for future in as_completed(futures):
            path, read_fmt = futures[future]
            executed, seconds, slowest, error = future.result()
            if executed is None:
                last = (error.strip().splitlines() or ["no message"])[-1]
                logger.info(f"execute_ahead: {path.name} failed ({last}); "
                            "myst-nb executes it again and reports it")  # fmt: skip
                continue
            if read_fmt is not None:
                stage = cache.add_nb_to_project(str(path), read_data=read_fmt)
            else:
                stage = cache.add_nb_to_project(str(path))
            bundle = CacheBundleIn(executed, stage.uri, data={"execution_seconds": seconds})
            cache.cache_notebook_bundle(bundle, check_validity=False, overwrite=True)
            logger.info(f"execute_ahead: {path.name} executed in {seconds:.1f} s "
                        f"(slowest cell {slowest:.1f} s)")  # fmt: skip


def setup(app):
    """Register :func:`execute_ahead` with Sphinx (run before any page is read)."""
    app.connect("env-before-read-docs", execute_ahead)
    return {"parallel_read_safe": True, "parallel_write_safe": True}


def _cell_seconds(cell) -> float:
    """How long ``cell`` ran [s], from the times nbclient stamps into its metadata
    (removed: jupyter-cache hashes cell metadata, so a stored copy with them would never
    match the page again)."""
    from datetime import datetime

    stamps = cell.get("metadata", {}).pop("execution", {})
    begin, end = stamps.get("iopub.execute_input"), stamps.get("shell.execute_reply")
    if not (begin and end):
        return 0.0
    return (datetime.fromisoformat(end[:26]) - datetime.fromisoformat(begin[:26])).total_seconds()


def _main(given: str, cwd: str, done: str, options: str) -> None:
    """Execute the notebook ``given`` in folder ``cwd`` as myst-nb does, write it to
    ``done`` and print its time, its slowest cell's and its error (or null) as JSON."""
    import nbformat
    from jupyter_cache.executors.utils import single_nb_execution

    opts = json.loads(options)
    notebook = nbformat.read(given, as_version=4)
    result = single_nb_execution(notebook, cwd=cwd, timeout=opts["timeout"],
                                 allow_errors=opts["allow_errors"], meta_override=True,
                                 record_timing=True)  # fmt: skip
    slowest = max((_cell_seconds(cell) for cell in result.nb.cells), default=0.0)
    nbformat.write(result.nb, done)
    print(json.dumps({"seconds": result.time, "slowest_cell": slowest, "error": result.exc_string}))


if __name__ == "__main__":
    _main(*sys.argv[1:5])
