"""The Jupyter Book builds offline with warnings as errors, no page shows an error, and every
page reads offline as it would online.

The book is built once per session into a temporary folder with
``jupyter-book build book -W -n --keep-going``. Its notebooks are executed through the
jupyter-cache folder that ``tests/docs/test_notebooks.py`` also uses, so every notebook runs once
per session whichever file runs first.

Then every page is opened in headless Chromium with the network off
(``tests/support/book_browser.py``): no request may leave the machine, math must be typeset,
images load, notebook pages show every figure their notebook made, code fits or wraps, and the
console stays free of errors. Chromium
is Debian's ``chromium`` (``.ci/run`` installs it); without it these tests fail in CI and are
skipped elsewhere. ``SERVOLAB_BOOK_SCREENSHOTS=DIR`` saves a screenshot of every page.
"""

from __future__ import annotations

import importlib.util
import os
import re
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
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
    """Import ``tests/<folder>/<name>.py`` by path (works whatever pytest's import mode)."""
    path = ROOT / "tests" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(f"_servolab_{path.stem}", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


nbtests = _sibling("docs/test_notebooks")
browser = _sibling("support/book_browser")

#: TeX a reader must never see in a page's text (outside code): math delimiters, commands,
#: ``$...$`` that dollarmath did not parse
RAW_TEX = re.compile(r"\\[()\[\]]|\$\$|\\[A-Za-z]{2,}|\$[^$\s][^$\n]{0,80}\$")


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
def chromium() -> str:
    """A Chromium executable: required in CI, which installs it."""
    exe = browser.find_chromium()
    if exe is None:
        if os.environ.get("CI"):
            pytest.fail("Chromium is missing: .ci/run installs it with apt-get install chromium")
        pytest.skip("Chromium is not installed (apt-get install chromium); CI runs these tests")
    try:
        import websocket  # noqa: F401
    except ImportError:
        pytest.fail("websocket-client is missing: install the docs extra, pip install '.[docs]'")
    return exe


@pytest.fixture(scope="module")
def book(tmp_path_factory):
    """Build the book; return the jupyter-book output and the HTML folder."""
    jb = shutil.which("jupyter-book")
    if jb is None:
        pytest.fail("jupyter-book is not installed (it is part of the docs extra)")
    nbtests.start_derivations(nbtests.session_dir(tmp_path_factory))
    nbtests.warm_up_kernels(nbtests.session_dir(tmp_path_factory))
    cache_dir = nbtests.shared_cache_dir(tmp_path_factory)
    # The notebooks first, each once per session (the notebook tests may be executing some
    # of them in another worker): the build then finds them all in the cache.
    nbtests.execute_all(nbtests.NOTEBOOKS[::-1], cache_dir)
    out = tmp_path_factory.mktemp("book")
    yaml = _yaml()
    config = yaml.safe_load((BOOK / "_config.yml").read_text())
    # The same configuration, with the session's shared notebook cache; the local extension
    # paths become absolute since they are relative to the configuration file.
    config["execute"]["cache"] = str(cache_dir)
    sphinx = config.setdefault("sphinx", {})
    sphinx["local_extensions"] = {
        name: str(BOOK / path) for name, path in sphinx.get("local_extensions", {}).items()
    }
    config_path = out / "_config.yml"
    config_path.write_text(yaml.safe_dump(config, sort_keys=False))
    # A CPU-bound process beside the build while it executes the cells of its Markdown
    # pages (EXECUTED_PAGES: the derivations report): the book must build on a busy
    # machine. It stops once they are all executed (stored in the cache), so that it does
    # not slow the rest of the test session for the rest of the build.
    hog = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    beside: dict[str, bool] = {}
    watch = threading.Thread(target=_stop_when_executed, args=(hog, cache_dir, beside), daemon=True)
    watch.start()
    try:
        proc = _build(jb, config_path, out)
    finally:
        hog.kill()
        hog.wait()
    watch.join()
    proc.pages_executed_beside_the_hog = beside.get("executed", False)
    return proc, out / "_build" / "html"


#: the book's Markdown pages with code cells, which the build itself executes
EXECUTED_PAGES = sorted(p for p in BOOK.glob("*.md") if "{code-cell}" in p.read_text())


def _stop_when_executed(hog: subprocess.Popen, cache_dir: Path, beside: dict) -> None:
    """Kill ``hog`` once every page of :data:`EXECUTED_PAGES` is in the execution cache
    (the build stores a page there when its cells have run), and say so in ``beside``; the
    build's end kills it otherwise."""
    from jupyter_cache import get_cache

    cache = get_cache(str(cache_dir))
    wanted = {str(p) for p in EXECUTED_PAGES}
    while hog.poll() is None:
        if wanted <= {r.uri for r in cache.list_cache_records()}:
            beside["executed"] = True
            hog.kill()
            return
        time.sleep(0.5)


def _build(jb: str, config_path: Path, out: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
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
    # the pages the build executes ran while the CPU hog did
    assert EXECUTED_PAGES and proc.pages_executed_beside_the_hog
    # ... ahead of Sphinx's reading (book/_ext/execute_ahead.py), so that myst-nb found every
    # page in the cache and executed none itself
    ahead = [line for line in log.splitlines() if line.startswith("execute_ahead: ")]
    for page in EXECUTED_PAGES:
        assert any(f" {page.name} executed in " in line for line in ahead), ahead
    assert "Executed notebook in" not in log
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


def test_the_book_imports_the_checkout_it_belongs_to(monkeypatch):
    """servolab_docs puts the repository first on sys.path and PYTHONPATH: the API page's
    autodoc and the notebooks' kernels import this checkout's servolab and derivations (an
    installed servolab names derivations servolab_derivations, issue 44)."""
    path = BOOK / "_ext" / "servolab_docs.py"
    spec = importlib.util.spec_from_file_location("_servolab_book_ext", path)
    ext = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(ext)
    monkeypatch.setattr(sys, "path", [p for p in sys.path if p != str(ROOT)])
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(["/elsewhere", str(ROOT)]))
    ext.checkout_first()
    assert sys.path[0] == str(ROOT)
    assert os.environ["PYTHONPATH"].split(os.pathsep) == [str(ROOT), "/elsewhere"]


def test_book_sources_are_single_copies():
    """book/notebooks and book/docs point at the repository's folders (no copies)."""
    for name in ("notebooks", "docs"):
        link = BOOK / name
        assert link.is_symlink() and link.resolve() == (ROOT / name).resolve(), link


#: a page with every fault the offline check must catch: MathJax from a CDN and the TeX it
#: would have typeset, an image from a loopback name other than 127.0.0.1 (refused by the
#: browser's rules, although the server would answer), code cut at the page width, a console
#: error and an error output
FAULTY_PAGE = """<!DOCTYPE html><html><head><title>faulty</title>
<script src="https://cdn.jsdelivr.net/npm/mathjax@3/es5/tex-mml-chtml.js"></script></head>
<body style="width: 600px"><p>The estimate \\(\\hat\\Theta\\) converges.</p>
<img id="near" src="{base}dot.gif"><img id="far" src="http://localhost:{port}/dot.gif">
<pre style="white-space: pre">{long_line}</pre>
<div class="output traceback">ValueError</div>
<script>console.error("boom");</script></body></html>"""
#: the same page without its faults
CLEAN_PAGE = """<!DOCTYPE html><html><head><title>clean</title></head>
<body style="width: 600px"><p>The estimate converges.</p><img src="{base}dot.gif">
<pre style="white-space: pre-wrap">{long_line}</pre></body></html>"""
#: a 1x1 GIF
DOT_GIF = bytes.fromhex(
    "47494638396101000100800000000000ffffff21f90401000000002c00000000010001000002024401003b"
)


def test_offline_browser_reports_what_a_reader_would_see(chromium, tmp_path):
    """The check itself: a CDN script fails to load (proxied to nowhere: the rule is in force,
    not merely a missing network), a loopback name other than 127.0.0.1 is not resolved, and
    every fault of the faulty page is reported while its clean twin passes."""
    (tmp_path / "dot.gif").write_bytes(DOT_GIF)
    with browser.Server(tmp_path) as server, browser.OfflineBrowser(chromium) as tab:
        fields = {"base": server.base, "port": server.port, "long_line": "x = 1; " * 60}
        (tmp_path / "faulty.html").write_text(FAULTY_PAGE.format(**fields))
        (tmp_path / "clean.html").write_text(CLEAN_PAGE.format(**fields))
        faulty = tab.visit(
            server.base + "faulty.html", local=server.base, error_markers=HTML_ERROR_MARKERS
        )
        clean = tab.visit(
            server.base + "clean.html", local=server.base, error_markers=HTML_ERROR_MARKERS
        )
    cdn = "https://cdn.jsdelivr.net/npm/mathjax@3/es5/tex-mml-chtml.js"
    far = f"http://localhost:{server.port}/dot.gif"
    assert set(faulty.external_requests) == {cdn, far}
    assert f"{cdn} (net::ERR_PROXY_CONNECTION_FAILED)" in faulty.failed_loads
    assert f"{far} (net::ERR_NAME_NOT_RESOLVED)" in faulty.failed_loads
    assert faulty.dom["broken_images"] == [far]  # the 127.0.0.1 image loaded
    assert faulty.dom["mathjax_version"] is None
    problems = "\n".join(faulty.problems(RAW_TEX))
    for expected in (
        "raw TeX '\\\\('",
        "raw TeX '\\\\hat'",
        "code cut at the page width",
        "console: boom",
        "error output ('class=\"output traceback')",
        f"broken image: {far}",
    ):
        assert expected in problems, (expected, problems)
    assert clean.problems(RAW_TEX) == [], clean.problems(RAW_TEX)


def _executed_outputs(cache_dir: Path, notebook: Path) -> tuple[int, int]:
    """(figures, widgets) among the outputs of ``notebook`` as the book's build executed it."""
    import nbformat
    from jupyter_cache import get_cache

    _, executed = get_cache(cache_dir).merge_match_into_notebook(nbformat.read(notebook, 4))
    data = [
        out.get("data", {})
        for cell in executed.cells
        if cell.cell_type == "code"
        for out in cell.get("outputs", [])
    ]
    return (
        sum("image/png" in d for d in data),
        sum("application/vnd.jupyter.widget-view+json" in d for d in data),
    )


def _page_problems(report, page: str, html: Path, cache_dir: Path) -> list[str]:
    """What is wrong with one visited page (see :func:`test_every_page_reads_offline`)."""
    found = report.problems(RAW_TEX)
    dom = report.dom
    source = (html / page).read_text(encoding="utf-8")
    if 'class="math' in source and (dom["mathjax_version"] is None or not dom["typeset"]):
        found.append("math on the page, but MathJax typeset nothing")
    if page.startswith("notebooks/"):
        figures, widgets = _executed_outputs(cache_dir, ROOT / Path(page).with_suffix(".ipynb"))
        if not figures or dom["output_images"] != figures:
            found.append(f"{dom['output_images']} figures shown, the notebook made {figures}")
        if dom["widget_notes"] != widgets:
            found.append(f"{dom['widget_notes']} widget notes for {widgets} widgets")
    return found


@pytest.mark.slow
def test_every_page_reads_offline(book, chromium, tmp_path_factory):
    """Every page in headless Chromium with the network off, opened from the disk (as a reader
    without a server does) and served over HTTP: nothing requested from outside, no load
    failure, no console error, math typeset by the book's own MathJax, no raw TeX, images
    loaded, code that fits or wraps, no error output; a notebook page shows every figure its
    executed notebook holds, and a note where the notebook displayed a widget."""
    proc, html = book
    assert proc.returncode == 0, "the build failed: see test_book_builds_with_warnings_as_errors"
    index = (html / "index.html").read_text(encoding="utf-8")
    assert 'http-equiv="Refresh" content="0; url=intro.html"' in index  # a redirect, no page
    pages = sorted(
        p.relative_to(html).as_posix()
        for p in html.rglob("*.html")
        if not any(part.startswith("_") for part in p.relative_to(html).parts)
        and p.name != "index.html"
    )
    assert "intro.html" in pages and "errata.html" in pages
    cache_dir = nbtests.shared_cache_dir(tmp_path_factory)
    shots = browser.screenshot_dir()
    problems, summary = {}, []
    with browser.Server(html) as server, browser.OfflineBrowser(chromium) as tab:
        for how, base in (("file", html.as_uri() + "/"), ("http", server.base)):
            for page in pages:
                report = tab.visit(base + page, local=base, error_markers=HTML_ERROR_MARKERS)
                if shots is not None:
                    tab.screenshot(shots / f"{how}_{page.replace('/', '_')}.png")
                found = _page_problems(report, page, html, cache_dir)
                summary.append(
                    f"{how} {page}: {report.dom['typeset']} formulas, "
                    f"{report.dom['output_images']} figures, {len(found)} problems"
                )
                if found:
                    problems[f"{how} {page}"] = found
    print("\n".join(summary))
    assert not problems, "\n".join(
        f"{page}: {len(found)} problems\n  " + "\n  ".join(found[:12])
        for page, found in problems.items()
    )


@pytest.mark.slow
def test_solutions_are_folded_offline(book, chromium):
    """A notebook page shows each exercise's solution folded (closed, its code hidden) under
    "Show the solution", and a click opens it, from the disk with the network off."""
    import nbformat

    proc, html = book
    assert proc.returncode == 0, "the build failed: see test_book_builds_with_warnings_as_errors"
    nb = nbformat.read(ROOT / "notebooks" / "02_adaptive_laws.ipynb", as_version=4)
    solutions = [c for c in nb.cells if "solution" in c.metadata.get("tags", [])]
    page = (html / "notebooks" / "02_adaptive_laws.html").as_uri()
    with browser.OfflineBrowser(chromium) as tab:
        report = tab.visit(page, local=html.as_uri(), error_markers=HTML_ERROR_MARKERS)
        folds = browser.folded_solutions(tab)
        shots = browser.screenshot_dir()
        if shots is not None:
            tab.screenshot(shots / "folded_solutions_opened.png")
    assert not report.external_requests and not report.console_errors
    assert folds["count"] == len(solutions) >= 3, folds
    assert all(not f["open"] and not f["code_shown"] for f in folds["before"]), folds
    assert all(f["open"] and f["code_shown"] for f in folds["after"]), folds


# ------------------------------------------------------------------------ the student book


def _page_text(page: Path) -> str:
    """What a reader can read on an HTML page: tags removed (syntax highlighting splits
    code into spans), entities decoded."""
    import html as html_module

    return html_module.unescape(re.sub(r"<[^>]+>", "", page.read_text(encoding="utf-8")))


@pytest.fixture(scope="module")
def student_book(book, tmp_path_factory):
    """The student book (book/student_book.py), built after the instructor book so that its
    executed pages come from the same cache: the released notebooks are not executed. Its
    notebooks are the release the package ships (no second nbgrader run)."""
    spec = importlib.util.spec_from_file_location(
        "_servolab_student_book", BOOK / "student_book.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    out = tmp_path_factory.mktemp("student-book")
    start = time.perf_counter()
    # the package's release: tests/course/test_course.py checks that it is the notebooks' release
    from servolab.course.grading import PACKAGED_RELEASE

    cache = nbtests.shared_cache_dir(tmp_path_factory)
    proc = module.build(out, cache=cache, strict=True, released=PACKAGED_RELEASE)
    print(f"student book built in {time.perf_counter() - start:.0f} s")
    return proc, out / "_build" / "html"


@pytest.mark.slow
def test_the_student_book_has_no_solution(book, student_book):
    """Every page of the student book is free of the solutions, the hidden tests and the model
    explanations of the instructor's notebooks, which the instructor book shows (the same
    search finds them there)."""
    course = _sibling("course/test_course")
    proc, html = student_book
    assert proc.returncode == 0, (proc.stdout + proc.stderr)[-5000:]
    assert "(student edition)" in (html / "intro.html").read_text(encoding="utf-8")
    keys = {p.name: course._solution_lines(p) for p in sorted((ROOT / "notebooks").glob("*.ipynb"))}
    found = {}
    for page in sorted(html.rglob("*.html")):
        # the course guide names nbgrader's markers: they count on the notebooks' pages
        markers = page.parent.name == "notebooks"
        hits = course._answer_key_in(_page_text(page), set().union(*keys.values()), markers)
        if hits:
            found[str(page.relative_to(html))] = hits[:3]
    assert not found, found
    _, instructor = book
    for name, lines in keys.items():
        page = instructor / "notebooks" / name.replace(".ipynb", ".html")
        text = _page_text(page)
        assert sum(line in text for line in lines) >= len(lines) // 2, name  # the search works
        student_page = _page_text(html / "notebooks" / name.replace(".ipynb", ".html"))
        assert "YOUR ANSWER HERE" in student_page and "Graded test of exercise" in student_page
