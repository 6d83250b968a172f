"""Run every check and render the rows as a text table, JSON, Markdown or LaTeX."""

from __future__ import annotations

import functools
import json
import os
import textwrap
import time
from collections.abc import Callable, Sequence
from pathlib import Path

from . import (
    certificates,
    crosscheck,
    error_dynamics,
    filtered_regression,
    gaps,
    laws,
    lemma1,
    lemma2,
    probes,
    scope,
    steps,
    theorem1,
    theorem2,
)
from .core import ERROR, READING, Row, call_safely
from .pool import context as pool_context

#: (name, function) in the paper's order
SECTIONS: tuple[tuple[str, Callable[[], list[Row]]], ...] = (
    ("error dynamics (6)-(12), (32)", error_dynamics.checks),
    ("filtered regression (13)-(17)", filtered_regression.checks),
    ("Lemma 1 (18)", lemma1.checks),
    ("Lemma 2 (19)-(20), excitation", lemma2.checks),
    ("Theorem 1 (22)-(24)", theorem1.checks),
    ("laws (26), (28), (29)", laws.checks),
    ("Theorem 2 (33)-(36)", theorem2.checks),
    ("numerical cross-checks", crosscheck.checks),
    ("proof gaps: boundedness, compact set, gains, solutions, BIBO, V(0)", gaps.checks),
    ("steps without a row before: Barbalat, x2(0), projection, [0, T), mu~1, III-C, (5), La",
     steps.checks),
    ("certificates: LMI (24), Psi-free Gram bound, SMT (36), intervals for kappa",
     certificates.checks),
    ("scope: finite time, closed-loop PE, Remark 3's online test", scope.checks),
)


#: the sections' checks in pieces that can run side by side (each piece returns rows; a
#: section's rows are its pieces' rows in this order, the same as its ``checks()``)
PARTS: dict[Callable[[], list[Row]], tuple[Callable[[], list[Row]], ...]] = {
    theorem1.checks: (theorem1.check_eq23, theorem1.check_eq24_line1,
                      theorem1.check_eq24_line2, theorem1.check_omega, theorem1.check_ideal),
    theorem2.checks: (theorem2.check_eq33, theorem2.check_eq35, theorem2.check_eq36,
                      theorem2.check_settling),
    certificates.checks: (certificates.check_lmi_24, certificates.checks_exact),
}
#: rough CPU seconds of each piece on a quiet machine, measured with a warm numba cache
#: (largest first is handed out first; a piece not named costs 1); a compiled_loop piece
#: costs a compile on an empty cache
COST: dict[str, float] = {
    "compiled_loop@gaps": 7.0, "checks_symbolic_first@gaps": 2.6, "checks_rest@gaps": 2.3,
    "checks@lemma1": 2.5,
    "check_eq24_line1@theorem1": 2.0, "check_eq24_line2@theorem1": 2.0,
    "check_eq36@theorem2": 2.0, "checks@error_dynamics": 1.8, "checks@lemma2": 1.8,
    "check_eq35@theorem2": 1.8, "checks@steps": 1.6, "checks@crosscheck": 1.5,
    "checks@laws": 1.3, "checks@filtered_regression": 1.0, "check_eq33@theorem2": 0.8,
    "check_eq23@theorem1": 0.7, "check_settling@theorem2": 0.4, "check_omega@theorem1": 0.3,
    "check_ideal@theorem1": 0.1, "check_lmi_24@certificates": 2.0,
    "checks_exact@certificates": 0.8, "checks@scope": 1.0,
}
_DEFAULT_SECTIONS = SECTIONS


#: the ranks of the pool's order (:func:`schedule`): the probes' loops compiled first (the
#: symbolic pieces run beside them), the pieces that simulate last (the probes and the
#: numerical cross-checks: their loop is ready by then, not compiled a second time in the
#: other process), the rest between; within a rank, largest first (:data:`COST`)
RANK: dict[str, int] = {"compiled_loop@gaps": 0, "checks_rest@gaps": 2,
                        "checks_symbolic_first@gaps": 2, "checks@crosscheck": 2}


def _pieces(func: Callable[[], list[Row]], include_numeric: bool) -> list[Callable[[], list[Row]]]:
    if func is gaps.checks:  # symbolic verdicts always; servolab probes when numeric
        loops = [functools.partial(gaps.compiled_loop, i)
                 for i in range(len(probes.LOOPS))] if include_numeric else []
        return [*loops, functools.partial(gaps.checks_symbolic_first, numeric=include_numeric),
                functools.partial(gaps.checks_rest, numeric=include_numeric)]
    return list(PARTS.get(func, (func,)))


def _key(piece: Callable[[], list[Row]]) -> str:
    base = getattr(piece, "func", piece)
    return f"{base.__name__}@{base.__module__.rsplit('.', 1)[-1]}"


def _run_piece(piece: Callable[[], list[Row]], name: str) -> tuple[list[Row], float, float]:
    start, cpu = time.perf_counter(), time.process_time()
    rows = call_safely(piece, name)
    return rows, time.perf_counter() - start, time.process_time() - cpu


def default_workers() -> int:
    """Processes :func:`run_all` uses by default: 2 where there are 2 cores or more."""
    return 2 if (os.cpu_count() or 1) >= 2 else 1


def run_all(
    include_numeric: bool = True,
    timings: dict[str, float] | None = None,
    only: Sequence[str] | None = None,
    workers: int | None = None,
    cpu: dict[str, float] | None = None,
) -> list[Row]:
    """Run every section (or the sections named in ``only``, names of :data:`SECTIONS`);
    an exception inside a check becomes an ``error`` row.

    ``workers`` processes (default :func:`default_workers`) run the sections' pieces
    (:data:`PARTS`) side by side; the rows come back in the paper's order whatever the
    schedule.  With ``workers=1``, or when :data:`SECTIONS` has been replaced (tests), the
    sections run one after the other in this process.  ``timings`` receives the wall-clock
    seconds of each section, ``cpu`` its CPU seconds (sections read from the shared folder
    of :data:`CACHE_VARIABLE` cost none here and are left out of ``cpu``).
    """
    by_section = run_sections(include_numeric, timings, only, workers, cpu)
    return [row for rows in by_section.values() for row in rows]


def run_sections(
    include_numeric: bool = True,
    timings: dict[str, float] | None = None,
    only: Sequence[str] | None = None,
    workers: int | None = None,
    cpu: dict[str, float] | None = None,
) -> dict[str, list[Row]]:
    """As :func:`run_all`, the rows grouped by section name (in the paper's order)."""
    names = [name for name, _ in SECTIONS]
    unknown = sorted(set(only or ()) - set(names))
    if unknown:
        raise ValueError(f"unknown section(s) {unknown}; sections are {names}")
    chosen = [(name, func) for name, func in SECTIONS
              if (only is None or name in only)
              and (include_numeric or func is not crosscheck.checks)]
    folder = os.environ.get(CACHE_VARIABLE)
    if folder and SECTIONS is _DEFAULT_SECTIONS:
        return _shared_sections(Path(folder), chosen, include_numeric, timings, workers, cpu)
    return _compute_sections(chosen, include_numeric, timings, workers, cpu)


#: The environment variable naming a folder where :func:`run_sections` keeps each section's
#: rows for other processes, keyed by the sources of ``derivations`` and ``servolab`` (the
#: test session sets it, so that its tests, notebook 07 and the book's report page compute
#: each section once). Unset, every call computes.
CACHE_VARIABLE = "SERVOLAB_DERIVATIONS_CACHE"


def _sources_hash() -> str:
    """A hash of every source file of ``derivations`` and ``servolab`` (the numeric checks
    run servolab): the same for a checkout's ``derivations`` and the installed
    ``servolab_derivations`` of the same files, so that either reads the sections the
    other wrote (notebook 07 imports the installed name)."""
    import hashlib
    import importlib.util

    digest = hashlib.sha256()
    servolab = importlib.util.find_spec("servolab")
    roots = [Path(__file__).resolve().parent]
    if servolab is not None and servolab.origin:
        roots.append(Path(servolab.origin).resolve().parent)
    for i, root in enumerate(roots):  # by path within each package: a checkout's
        for path in sorted(root.rglob("*.py")):  # derivations/ and an installed copy agree
            digest.update(f"{i}/{path.relative_to(root).as_posix()}".encode())
            digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


def _shared_sections(folder, chosen, include_numeric, timings, workers, cpu=None):
    """:func:`run_sections` through the folder of :data:`CACHE_VARIABLE`: the sections no
    process has computed yet are computed here (holding a lock, so that another process
    waits for them instead of computing them again), the others are read."""
    import fcntl
    import pickle

    folder.mkdir(parents=True, exist_ok=True)
    tag = _sources_hash()

    def path(name, func):
        numeric = include_numeric and func is gaps.checks  # the only section that differs
        slug = "".join(c if c.isalnum() else "-" for c in name)
        return folder / f"{tag}-{slug}{'-numeric' if numeric else ''}.pickle"

    with open(folder / "lock", "a") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            missing = [(n, f) for n, f in chosen if not path(n, f).exists()]
            computed: dict[str, float] = {}
            fresh = _compute_sections(missing, include_numeric, computed, workers, cpu)
            for name, func in missing:  # a section whose check raised is computed again
                if not has_errors(fresh[name]):
                    path(name, func).write_bytes(pickle.dumps((fresh[name], computed[name])))
            stored = {n: (fresh[n], computed[n]) if n in fresh else
                      pickle.loads(path(n, f).read_bytes()) for n, f in chosen}
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)
    if timings is not None:
        for name, (_, sec) in stored.items():
            timings[name] = timings.get(name, 0.0) + sec
    return {name: rows for name, (rows, _) in stored.items()}


def _compute_sections(chosen, include_numeric, timings, workers, cpu=None):
    """The sections ``chosen`` computed here (see :func:`run_sections`)."""
    if not chosen:
        return {}
    workers = default_workers() if workers is None else workers
    jobs = [(name, piece) for name, func in chosen for piece in _pieces(func, include_numeric)]
    results: list[tuple[list[Row], float, float]] | None = None
    if workers > 1 and len(jobs) > 1 and SECTIONS is _DEFAULT_SECTIONS:
        results = _run_parallel(jobs, workers)
    if results is None:
        results = [_run_piece(piece, name) for name, piece in jobs]
    out: dict[str, list[Row]] = {name: [] for name, _ in chosen}
    for (name, _), (piece_rows, sec, cpu_sec) in zip(jobs, results, strict=True):
        out[name].extend(piece_rows)
        if timings is not None:
            timings[name] = timings.get(name, 0.0) + sec
        if cpu is not None:
            cpu[name] = cpu.get(name, 0.0) + cpu_sec
    return out


_CACHE: dict[tuple[str, bool], tuple[Row, ...]] = {}


def cached_sections(include_numeric: bool = False,
                    only: Sequence[str] | None = None) -> dict[str, tuple[Row, ...]]:
    """The rows of the sections named in ``only`` (default: every section), each computed
    once per process and shared by the tests that read them; the missing ones are computed
    together, on the default pool (``run_sections``)."""
    names = [name for name, func in SECTIONS
             if (only is None or name in only)
             and (include_numeric or func is not crosscheck.checks)]
    missing = [name for name in names if (name, include_numeric) not in _CACHE]
    if missing:
        for name, rows in run_sections(include_numeric, only=missing).items():
            _CACHE[name, include_numeric] = tuple(rows)
    return {name: _CACHE[name, include_numeric] for name in names}


def schedule(jobs: Sequence[tuple[str, Callable[[], list[Row]]]]) -> list[int]:
    """The order in which the pool hands out ``jobs`` (indices): by :data:`RANK`, then
    largest first (:data:`COST`); a piece named in neither has rank 1 and cost 1."""

    def rank(i: int) -> tuple[int, float]:
        key = _key(jobs[i][1])
        return RANK.get(key, 1), -COST.get(key, 1.0)

    return sorted(range(len(jobs)), key=rank)


def _run_parallel(jobs: list[tuple[str, Callable[[], list[Row]]]], workers: int):
    """The jobs on a pool of ``workers`` fresh processes (:func:`derivations.pool.context`),
    in the order of :data:`RANK`, largest first within a rank; None if the pool cannot
    start."""
    from concurrent.futures import ProcessPoolExecutor
    from concurrent.futures.process import BrokenProcessPool

    order = schedule(jobs)
    try:
        with ProcessPoolExecutor(max_workers=min(workers, len(jobs)),
                                 mp_context=pool_context()) as pool:
            futures = {i: pool.submit(_run_piece, jobs[i][1], jobs[i][0]) for i in order}
            return [futures[i].result() for i in range(len(jobs))]
    except (BrokenProcessPool, OSError):
        return None


def has_errors(rows: Sequence[Row]) -> bool:
    """True if any row records an exception."""
    return any(r.status == ERROR for r in rows)


def to_text(rows: Sequence[Row], width: int = 110) -> str:
    """Plain-text table: equation | status | claim, with the note wrapped below."""
    eq_w = max(len(r.equation) for r in rows)
    st_w = max(len(r.status) for r in rows)
    head = f"{'equation':<{eq_w}}  {'status':<{st_w}}  claim"
    lines = [head, "-" * min(width, len(head) + 60)]
    indent = " " * (eq_w + st_w + 4)
    for r in rows:
        claim = textwrap.wrap(r.claim, width - len(indent)) or [""]
        lines.append(f"{r.equation:<{eq_w}}  {r.status:<{st_w}}  {claim[0]}")
        lines.extend(indent + c for c in claim[1:])
        for part in textwrap.wrap("note: " + r.note, width - len(indent)):
            lines.append(indent + part)
    lines.append("-" * min(width, len(head) + 60))
    lines.append(summary(rows))
    return "\n".join(lines)


def summary(rows: Sequence[Row]) -> str:
    """``rows: corrected 12, ...`` over the verdicts; rows with status ``reading`` (a reading
    of the text, nothing computed that could come out otherwise) are counted apart."""
    verdicts = [r.status for r in rows if r.status != READING]
    counts = {s: verdicts.count(s) for s in sorted(set(verdicts))}
    text = "rows: " + ", ".join(f"{k} {v}" for k, v in counts.items())
    readings = len(rows) - len(verdicts)
    return text + (f"; readings of the text (not verdicts) {readings}" if readings else "")


def to_json(rows: Sequence[Row]) -> str:
    """JSON list of objects with keys equation, claim, status, note."""
    return json.dumps([r.as_dict() for r in rows], indent=2, ensure_ascii=False)


#: characters that Markdown (MyST, CommonMark) would read as markup: each gets a backslash
#: (``*`` and ``_`` in a claim such as ``Delta* ... P1_``... would turn into italics)
_MD_SPECIAL = set("\\`*_{}[]<>#+!|~$^")


def _md(text: str) -> str:
    return "".join("\\" + c if c in _MD_SPECIAL else c for c in text.replace("\n", " "))


def to_markdown(rows: Sequence[Row]) -> str:
    """Markdown table (every Markdown special character escaped: the text reads literally)."""
    out = ["| equation | claim | status | correction / evidence |", "|---|---|---|---|"]
    out += [f"| {_md(r.equation)} | {_md(r.claim)} | **{r.status}** | {_md(r.note)} |"
            for r in rows]
    return "\n".join(out) + "\n"


#: relative column widths of :func:`to_html` (equation, claim, status, evidence)
HTML_WIDTHS = (11, 28, 12, 49)


def to_html(rows: Sequence[Row]) -> str:
    """An HTML table whose columns wrap inside the page width (fixed layout, long tokens
    broken anywhere), text HTML-escaped: the book's report and errata pages."""
    import html

    cell = "vertical-align:top;overflow-wrap:anywhere;padding:2px 6px"
    word = "vertical-align:top;white-space:nowrap;padding:2px 6px"  # a status is one word
    styles = (cell, cell, word, cell)
    cols = "".join(f'<col style="width:{w}%">' for w in HTML_WIDTHS)
    head = "".join(f'<th style="{st}">{h}</th>' for st, h in zip(
        styles, ("equation", "claim", "status", "correction / evidence"), strict=True))
    body = "".join(
        "<tr>" + "".join(f'<td style="{st}">{x}</td>' for st, x in zip(styles, (
            html.escape(r.equation), html.escape(r.claim), f"<b>{html.escape(r.status)}</b>",
            html.escape(r.note)), strict=True)) + "</tr>"
        for r in rows)
    return (f'<table class="derivations-table" style="table-layout:fixed;width:100%;'
            f'font-size:0.85em;border-collapse:collapse"><colgroup>{cols}</colgroup>'
            f"<thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>")


_LATEX_SPECIAL = {"\\": r"\textbackslash{}", "&": r"\&", "%": r"\%", "$": r"\$", "#": r"\#",
                  "_": r"\_", "{": r"\{", "}": r"\}", "~": r"\textasciitilde{}",
                  "^": r"\textasciicircum{}"}


def _tex(text: str) -> str:
    return "".join(_LATEX_SPECIAL.get(c, c) for c in text)


def to_latex(rows: Sequence[Row]) -> str:
    """A ``longtable`` (needs ``\\usepackage{longtable}``)."""
    out = [r"\begin{longtable}{p{0.12\linewidth}p{0.28\linewidth}p{0.1\linewidth}"
           r"p{0.42\linewidth}}",
           r"equation & claim & status & correction / evidence \\ \hline \endhead"]
    out += [f"{_tex(r.equation)} & {_tex(r.claim)} & \\textbf{{{_tex(r.status)}}} & "
            f"{_tex(r.note)} \\\\" for r in rows]
    out.append(r"\end{longtable}")
    return "\n".join(out) + "\n"


def write(rows: Sequence[Row], path: str | Path, fmt: str) -> None:
    """Write ``rows`` to ``path`` as ``fmt`` in {json, markdown, latex, text}."""
    render = {"json": to_json, "markdown": to_markdown, "latex": to_latex, "text": to_text,
              "html": to_html}[fmt]
    Path(path).write_text(render(rows), encoding="utf-8")


__all__ = ["SECTIONS", "PARTS", "COST", "RANK", "schedule", "run_all", "run_sections",
           "cached_sections",
           "default_workers", "has_errors", "summary", "to_text",
           "to_json", "to_markdown", "to_html", "to_latex", "write"]
