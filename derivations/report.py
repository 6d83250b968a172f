"""Run every check and render the rows as a text table, JSON, Markdown or LaTeX."""

from __future__ import annotations

import json
import textwrap
import time
from collections.abc import Callable, Sequence
from pathlib import Path

from . import (
    crosscheck,
    error_dynamics,
    filtered_regression,
    gaps,
    laws,
    lemma1,
    lemma2,
    theorem1,
    theorem2,
)
from .core import ERROR, Row, call_safely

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
)


def run_all(
    include_numeric: bool = True,
    timings: dict[str, float] | None = None,
    only: Sequence[str] | None = None,
) -> list[Row]:
    """Run every section (or the sections named in ``only``, names of :data:`SECTIONS`);
    an exception inside a check becomes an ``error`` row."""
    names = [name for name, _ in SECTIONS]
    unknown = sorted(set(only or ()) - set(names))
    if unknown:
        raise ValueError(f"unknown section(s) {unknown}; sections are {names}")
    rows: list[Row] = []
    for name, func in SECTIONS:
        if only is not None and name not in only:
            continue
        if not include_numeric and func is crosscheck.checks:
            continue
        start = time.perf_counter()
        if func is gaps.checks:  # symbolic verdicts always; servolab probes when numeric
            rows.extend(call_safely(lambda: gaps.checks(numeric=include_numeric), name))
        else:
            rows.extend(call_safely(func, name))
        if timings is not None:
            timings[name] = time.perf_counter() - start
    return rows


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
    counts = {s: sum(r.status == s for r in rows) for s in sorted({r.status for r in rows})}
    lines.append("-" * min(width, len(head) + 60))
    lines.append("rows: " + ", ".join(f"{k} {v}" for k, v in counts.items()))
    return "\n".join(lines)


def to_json(rows: Sequence[Row]) -> str:
    """JSON list of objects with keys equation, claim, status, note."""
    return json.dumps([r.as_dict() for r in rows], indent=2, ensure_ascii=False)


def _md(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def to_markdown(rows: Sequence[Row]) -> str:
    """Markdown table."""
    out = ["| equation | claim | status | correction / evidence |", "|---|---|---|---|"]
    out += [f"| {_md(r.equation)} | {_md(r.claim)} | **{r.status}** | {_md(r.note)} |"
            for r in rows]
    return "\n".join(out) + "\n"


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
    render = {"json": to_json, "markdown": to_markdown, "latex": to_latex, "text": to_text}[fmt]
    Path(path).write_text(render(rows), encoding="utf-8")


__all__ = ["SECTIONS", "run_all", "has_errors", "to_text", "to_json", "to_markdown",
           "to_latex", "write"]
