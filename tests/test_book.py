"""The Jupyter Book builds offline with warnings as errors, and no page shows an error.

The book is built once per session into a temporary folder with
``jupyter-book build book -W -n --keep-going``. Its notebooks are executed through the
jupyter-cache folder that ``tests/test_notebooks.py`` also uses, so every notebook runs once
per session whichever file runs first.
"""

from __future__ import annotations

import importlib.util
import re
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
BOOK = ROOT / "book"
#: an upper bound for the whole build, notebooks included [s]
BUILD_TIMEOUT = 1800
#: what an error output (or a traceback in any output) looks like in myst-nb's HTML
HTML_ERROR_MARKERS = (
    'class="output traceback',
    "output_error",
    "Traceback (most recent call last)",
    'class="output stderr',
)


def _sibling(name: str):
    """Import ``tests/<name>.py`` by path (works whatever pytest's import mode)."""
    path = ROOT / "tests" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(f"_servolab_{name}", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


nbtests = _sibling("test_notebooks")


def _yaml():
    """PyYAML (installed with jupyter-book, the docs extra)."""
    try:
        import yaml
    except ImportError:
        pytest.fail("PyYAML is missing: install the docs extra, pip install '.[docs]'")
    return yaml


def _toc_files(toc: dict) -> list[str]:
    files = [toc["root"]]
    for part in toc.get("parts", []):
        files += [chapter["file"] for chapter in part.get("chapters", [])]
    files += [chapter["file"] for chapter in toc.get("chapters", [])]
    return files


@pytest.fixture(scope="module")
def book(tmp_path_factory):
    """Build the book; return the jupyter-book output and the HTML folder."""
    jb = shutil.which("jupyter-book")
    if jb is None:
        pytest.fail("jupyter-book is not installed (it is part of the docs extra)")
    nbtests.warm_up_kernels()
    out = tmp_path_factory.mktemp("book")
    yaml = _yaml()
    config = yaml.safe_load((BOOK / "_config.yml").read_text())
    # The same configuration, with the session's shared notebook cache; the local extension
    # paths become absolute since they are relative to the configuration file.
    config["execute"]["cache"] = str(nbtests.shared_cache_dir(tmp_path_factory))
    sphinx = config.setdefault("sphinx", {})
    sphinx["local_extensions"] = {
        name: str(BOOK / path) for name, path in sphinx.get("local_extensions", {}).items()
    }
    config_path = out / "_config.yml"
    config_path.write_text(yaml.safe_dump(config, sort_keys=False))
    proc = subprocess.run(
        [
            jb,
            "build",
            str(BOOK),
            "--config",
            str(config_path),
            "--path-output",
            str(out),
            "-W",
            "-n",
            "--keep-going",
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=BUILD_TIMEOUT,
    )
    return proc, out / "_build" / "html"


def execution_reports(html: Path) -> str:
    """The tracebacks of notebooks that failed inside the build (myst-nb writes each to
    ``reports/<name>.err.log``), so that a failed CI run says which cell failed and why."""
    logs = sorted((html / "reports").rglob("*.err.log")) if (html / "reports").is_dir() else []
    return "".join(f"\n--- {p.name}\n{p.read_text(errors='replace')[-4000:]}" for p in logs)


#: Kernel-process lines that are not Sphinx warnings: the note about the local TCP transport,
#: and what an ipykernel logs when jupyter_client interrupts it (SIGINT) before asking it to
#: shut down: "KeyboardInterrupt caught", or, when the signal lands in a ZMQ callback,
#: tornado's "Uncaught exception in ZMQStream callback" over a KeyboardInterrupt traceback.
KERNEL_NOISE = ("Kernel is running over TCP", "[IPKernelApp] ERROR | KeyboardInterrupt caught")
ZMQ_CALLBACK = "ERROR:tornado.general:Uncaught exception in ZMQStream callback"


def build_problems(log: str) -> list[str]:
    """The warnings and errors in a build log, each with the lines that follow it (a
    traceback says what failed), less the kernel noise above. Cell errors are caught
    apart from this: nb_execution_raise_on_error, and the HTML is checked below."""
    lines = log.splitlines()
    problems = []
    for i, line in enumerate(lines):
        if ("WARNING" not in line and "ERROR" not in line) or any(n in line for n in KERNEL_NOISE):
            continue
        after = lines[i + 1 : i + 40]
        if ZMQ_CALLBACK in line:
            raised = [a for a in after if re.match(r"^[A-Za-z_.]*(Error|Exception|Interrupt)\b", a)]
            if raised and raised[0].startswith("KeyboardInterrupt"):
                continue
        problems.append("\n".join([line, *after[:25]]))
    return problems


def test_build_problems_ignores_only_the_shutdown_interrupt():
    tb = ["Traceback (most recent call last):", '  File "x.py", line 1, in f', "    g()"]
    shutdown = "\n".join([ZMQ_CALLBACK, *tb, "KeyboardInterrupt", "next"])
    crash = "\n".join([ZMQ_CALLBACK, *tb, "ValueError: boom"])
    sphinx = "book/api.md:3: WARNING: py:meth reference target not found: x"
    assert build_problems(shutdown) == []
    assert len(build_problems(crash)) == 1 and "ValueError: boom" in build_problems(crash)[0]
    assert build_problems(f"{KERNEL_NOISE[1]} in kernel\n{sphinx}") == [sphinx]


@pytest.mark.slow
def test_book_builds_with_warnings_as_errors(book):
    proc, html = book
    log = proc.stdout + proc.stderr
    problems = build_problems(log)
    assert proc.returncode == 0 and not problems, (
        "\n".join(problems) or log[-5000:]
    ) + execution_reports(html)
    assert (html / "index.html").exists()
    for line in log.splitlines():
        if "Executed notebook in" in line or "Using cached notebook" in line:
            print(line)


@pytest.mark.slow
def test_html_has_no_error_outputs(book):
    _, html = book
    pages = sorted(html.rglob("*.html"))
    assert pages
    bad = {
        str(p.relative_to(html)): marker
        for p in pages
        for marker in HTML_ERROR_MARKERS
        if marker in p.read_text(encoding="utf-8")
    }
    assert not bad, bad


@pytest.mark.slow
def test_every_notebook_and_doc_has_a_page(book):
    """The toc names every notebook and every docs/*.md, and each one became a page."""
    _, html = book
    listed = set(_toc_files(_yaml().safe_load((BOOK / "_toc.yml").read_text())))
    wanted = {f"notebooks/{p.stem}" for p in (ROOT / "notebooks").glob("*.ipynb")}
    wanted |= {f"docs/{p.stem}" for p in (ROOT / "docs").glob("*.md")}
    assert wanted <= listed, f"add to book/_toc.yml: {sorted(wanted - listed)}"
    for name in sorted(listed):
        assert (html / f"{name}.html").exists(), name


def test_api_page_covers_every_module():
    """book/api.md has an automodule block for every module of servolab and derivations."""
    text = (BOOK / "api.md").read_text()
    documented = set(re.findall(r"^\.\. automodule:: ([\w.]+)", text, flags=re.M))
    modules = set()
    for package in ("servolab", "derivations"):
        for path in (ROOT / package).rglob("*.py"):
            parts = path.relative_to(ROOT).with_suffix("").parts
            if parts[-1] == "__main__" or any(p.startswith("_") and p != "__init__" for p in parts):
                continue
            modules.add(".".join(parts[:-1] if parts[-1] == "__init__" else parts))
    assert modules <= documented, f"add to book/api.md: {sorted(modules - documented)}"


def test_book_sources_are_single_copies():
    """book/notebooks and book/docs point at the repository's folders (no copies)."""
    for name in ("notebooks", "docs"):
        link = BOOK / name
        assert link.is_symlink() and link.resolve() == (ROOT / name).resolve(), link
