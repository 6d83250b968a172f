"""Tests for ``derivations``: the report, the CLI, the machinery, and the paper's verdicts.

Mutation tests live in ``test_mutations.py``; the numerical cross-checks in
``test_crosscheck.py``.
"""

from __future__ import annotations

import json
import sys

import numpy as np
import pytest
import sympy as sp

from derivations import STATUSES, report
from derivations import __main__ as cli
from derivations.core import (
    CORRECTED,
    ERROR,
    EXAMPLE,
    FALSIFIED,
    READING,
    VERIFIED,
    RationalForm,
    Row,
    Term,
    _instance_nonzero,
    certificate_residual,
    ddt,
    fn,
    freeze,
    is_zero,
    judge_equal,
    solve_linear_ode,
    t,
)
from derivations.core import r as r_
from derivations.falsify import search


@pytest.fixture(scope="module")
def rows() -> list[Row]:
    """Every symbolic row (the numeric cross-checks are tested separately), from the one
    run per test process that ``test_gaps.py`` shares (``report.cached_sections``)."""
    return [r for rows in report.cached_sections(False).values() for r in rows]


def _row(rows: list[Row], equation: str) -> Row:
    found = [r for r in rows if r.equation == equation]
    assert found, f"no row {equation!r}; rows: {[r.equation for r in rows]}"
    return found[0]


# ---------------------------------------------------------------------------------------
# the report as a whole
# ---------------------------------------------------------------------------------------


def test_no_check_errors(rows):
    assert not report.has_errors(rows), [r for r in rows if r.status == ERROR]


def test_every_status_is_known_and_every_row_has_a_note(rows):
    for r in rows:
        assert r.status in STATUSES
        assert r.note.strip(), r


def test_required_equations_are_covered(rows):
    eqs = {r.equation for r in rows}
    for needed in (
        "(6) line 1",
        "(9)",
        "(11) line 2",
        "(11) line 3",
        "(16)",
        "(17)",
        "Lemma 1 (18)",
        "(23) line 1",
        "(23) line 2",
        "(24) line 1",
        "(24) line 2",
        "(26)",
        "(28)",
        "(29)",
        "(32)",
        "(33)",
        "(35) line 1",
        "(35) line 2",
        "(35) line 3",
        "(36)",
        "(36) settling time",
        "(19)",
        "(20)",
    ):
        assert needed in eqs, needed


# ---------------------------------------------------------------------------------------
# verdicts about the paper (each is a finding the checks must reproduce)
# ---------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "equation",
    [
        "(6) line 1",
        "(6) line 2",
        "(9)",
        "(12)",
        "(11) line 1",
        "(11) line 3",
        "(32)",
        "(16)",
        "P1 symmetry",
        "(23) line 1",
        "(23) line 2",
        "(24) line 1",
        "(24) line 2",
        "Theorem 1, Omega",
        "Theorem 1, eps = 0",
        "(26)",
        "(28)",
        "(29)",
        "(33)",
        "(35) line 1",
        "(35) line 2",
        "(35) line 3",
        "(19)",
        "(20)",
        "Lemma 2, last step",
        "Lemma 1 bound",
    ],
)
def test_steps_that_hold(rows, equation):
    assert _row(rows, equation).status == VERIFIED, _row(rows, equation)


def test_eq11_line2_sign_and_missing_eps(rows):
    r = _row(rows, "(11) line 2")
    assert r.status == CORRECTED
    assert "- W2~'phi2" in r.note and "+ eps" in r.note


def test_eq17_and_lemma1_need_zero_initial_velocity(rows):
    for eq in ("(17)", "Lemma 1 (18)"):
        r = _row(rows, eq)
        assert r.status == CORRECTED
        assert "x2(0) = 0" in r.note


def test_eq36_constant_needs_square_root(rows):
    r = _row(rows, "(36)")
    assert r.status == CORRECTED
    assert "counterexample" in r.note and "sqrt(lambda_max" in r.note


def test_section5_regressor_is_not_pe(rows):
    r = _row(rows, "V (sim-a regressor)")
    assert r.status == FALSIFIED
    assert "[1, 0, 0, 0, -1, 0]" in r.note


def test_lemma2_integrand_and_p1_at_zero(rows):
    assert _row(rows, "Lemma 2 proof, (19), (20)").status == CORRECTED
    assert _row(rows, "Lemma 2 / Thm 1-2").status == CORRECTED


def test_settling_time_formula_and_name_clash(rows):
    r = _row(rows, "(36) settling time")
    assert r.status == CORRECTED
    assert "T = 2*sqrt(V0)/mu" in r.note and "T_d" in r.note


# ---------------------------------------------------------------------------------------
# command line and renderers
# ---------------------------------------------------------------------------------------


def _fake_sections(monkeypatch, funcs):
    monkeypatch.setattr(report, "SECTIONS", tuple((f"s{i}", f) for i, f in enumerate(funcs)))


def test_cli_writes_json_markdown_latex(tmp_path, monkeypatch, capsys):
    fake = [Row("(1)", "a | b", VERIFIED, "ok_1 & 50%"), Row("(2)", "c", FALSIFIED, "x = -1")]
    _fake_sections(monkeypatch, [lambda: fake])
    js, md, tex = tmp_path / "r.json", tmp_path / "r.md", tmp_path / "r.tex"
    code = cli.main(["--json", str(js), "--markdown", str(md), "--latex", str(tex)])
    assert code == 0  # a falsified row is a finding, not an error
    data = json.loads(js.read_text())
    assert data == [r.as_dict() for r in fake]
    assert set(data[0]) == {"equation", "claim", "status", "note"}
    assert "a \\| b" in md.read_text()
    assert r"ok\_1 \& 50\%" in tex.read_text()
    out = capsys.readouterr().out
    assert "(2)" in out and "falsified" in out


def test_cli_exit_status_nonzero_when_a_check_raises(monkeypatch, capsys):
    def broken() -> list[Row]:
        raise RuntimeError("boom")

    _fake_sections(monkeypatch, [lambda: [Row("(1)", "c", VERIFIED, "n")], broken])
    assert cli.main([]) == 1
    assert "RuntimeError: boom" in capsys.readouterr().out


def test_json_of_real_rows_round_trips(rows):
    data = json.loads(report.to_json(rows))
    assert len(data) == len(rows) and all(d["status"] in STATUSES for d in data)


# ---------------------------------------------------------------------------------------
# machinery
# ---------------------------------------------------------------------------------------


def test_is_zero_and_judge_equal():
    x = fn("x")
    assert is_zero(sp.sin(x) ** 2 + sp.cos(x) ** 2 - 1)
    assert is_zero(x + 1) is None
    assert judge_equal(2 * x, x + x)[0] == VERIFIED
    st, note = judge_equal(2 * x, 3 * x)
    assert st == FALSIFIED and "at" in note
    assert judge_equal(2 * x, 3 * x, [("fixed", 2 * x)])[0] == CORRECTED


def test_rational_form_proves_rational_identities_and_only_those():
    """The ring evaluation behind is_zero: a zero numerator is a proof (denominators cancel
    through their least common multiple), a wrong sign or power leaves a non-zero one."""
    x, y = fn("x"), fn("y")
    h = sp.sqrt(x**2 + y**2)
    identity = x / (x + y) + y / (x + y) - 1 + (h + 1) ** 2 / h - h - 2 - 1 / h
    frozen, _ = freeze(identity)
    assert RationalForm([frozen]).is_zero()
    for wrong in (identity + 1 / (x + y) ** 2, identity.subs(y, -y) + 2 * y / (x - y)):
        frozen, _ = freeze(wrong)
        assert not RationalForm([frozen]).is_zero()


def test_an_integral_identity_has_no_witness_and_a_wrong_one_has():
    """is_zero's witness of non-zero for integrals (every generic function a constant,
    quadrature) never fires on an identity; it ends the search on a wrong one."""
    f, ell = fn("f", r_), sp.Symbol("l", positive=True)
    left = sp.Integral(f * sp.exp(-ell * (t - r_)), (r_, 0, t))
    right = sp.exp(-ell * t) * sp.Integral(f * sp.exp(ell * r_), (r_, 0, t))
    assert not _instance_nonzero(left - right)
    assert _instance_nonzero(left - 2 * right)
    assert is_zero(left - 2 * right) is None


def test_ddt_uses_rules():
    x, y = fn("x"), fn("y")
    assert is_zero(ddt(x * y, {x: y, y: -x}) - (y**2 - x**2))


def test_solve_linear_ode_satisfies_its_ode():
    a = sp.Symbol("a", positive=True)
    y0 = sp.Symbol("y0", real=True)
    g = fn("g")
    sol = solve_linear_ode(a, g, y0)
    assert is_zero(sp.diff(sol, t) - (-a * sol + g))
    assert sp.simplify(sol.subs(t, 0).doit() - y0) == 0
    # and a concrete forcing against the closed form
    conc = solve_linear_ode(2, sp.Integer(4), 1).doit()
    assert sp.simplify(conc - (2 - sp.exp(-2 * t))) == 0


def test_public_names_are_listed_before_their_import():
    import derivations

    assert set(derivations.__all__) <= set(dir(derivations))


def test_linear_ode_solution_without_sympys_private_solver(monkeypatch):
    """Where a SymPy release has moved ``FirstLinear`` (not public SymPy), the solution comes
    from ``dsolve`` and is the same expression."""
    from derivations import core

    with_solver = core._generic_linear_solution()
    core._generic_linear_solution.cache_clear()
    monkeypatch.setitem(sys.modules, "sympy.solvers.ode.single", None)  # import fails
    try:
        assert core._generic_linear_solution() == with_solver
    finally:
        core._generic_linear_solution.cache_clear()


def test_certificate_rejects_wrong_identity_and_negative_weight():
    x = sp.Symbol("x", real=True)
    ok, _ = certificate_residual(x**2 + 1, [Term.square(1, x), Term(sp.Integer(1), "const")])
    assert ok
    bad, _ = certificate_residual(x**2 + 2, [Term.square(1, x), Term(sp.Integer(1), "const")])
    assert not bad
    neg, _ = certificate_residual(-(x**2), [Term.square(-1, x)])
    assert not neg


def test_falsify_finds_counterexample_and_reports_count():
    def sampler(z):
        return {"x": float(z[0])}

    res = search(lambda p: p["x"] ** 2 - 1.0, sampler, dim=1, n_random=50, seed=1)
    assert res.found and res.margin < 0 and abs(res.counterexample["x"]) < 1
    ok = search(lambda p: p["x"] ** 2, sampler, dim=1, n_random=50, n_optimize=1, seed=1)
    assert not ok.found and ok.tried >= 50 and "no counterexample" in ok.describe()


def test_falsify_adversarial_points_are_tried_first():
    res = search(
        lambda p: p["x"] - 10.0, lambda z: {"x": 100.0}, dim=1, n_random=5, adversarial=[{"x": 0.0}]
    )
    assert res.found and res.tried == 1 and np.isclose(res.counterexample["x"], 0.0)


def test_the_pool_gives_the_rows_of_a_sequential_run_in_the_papers_order(rows):
    names = [name for name, _ in report.SECTIONS]
    (laws_name,) = [n for n in names if n.startswith("laws")]
    shared = report.cached_sections(False)  # computed on the pool of report.run_sections
    assert list(shared) == [n for n in names if not n.startswith("numerical")]
    assert list(shared[laws_name]) == report.run_all(only=[laws_name], workers=1)
    (thm2,) = [n for n in names if n.startswith("Theorem 2")]
    assert [r.equation for r in shared[thm2]] == [
        "(33)",
        "(35) line 1",
        "(35) line 2",
        "(35) line 3",
        "(36)",
        "(36) settling time",
    ]
    (thm1,) = [n for n in names if n.startswith("Theorem 1")]
    assert [r.equation for r in shared[thm1]][:4] == [
        "(23) line 1",
        "(23) line 2",
        "(24) line 1",
        "(24) line 2",
    ]


def test_the_schedule_names_every_piece_of_the_pool():
    """report.COST (the order the pool hands pieces out) names exactly the pieces there are."""
    pieces = {
        report._key(piece)
        for _, func in report.SECTIONS
        for numeric in (False, True)
        for piece in report._pieces(func, numeric)
    }
    assert set(report.COST) == pieces


def test_the_pool_compiles_the_probes_loops_first_and_runs_the_probes_last():
    """With the numeric probes, the pool starts with the fast-engine loop they run (the
    symbolic pieces beside it) and hands out the pieces that simulate last (the two with
    probes and the numerical cross-checks), so that none waits for a compile, or compiles
    the loop a second time, in the middle of its piece; without them nothing compiles."""
    jobs = [(name, piece) for name, func in report.SECTIONS
            for piece in report._pieces(func, True)]  # fmt: skip
    keys = [report._key(jobs[i][1]) for i in report.schedule(jobs)]
    n_loops = len(report.probes.LOOPS)
    assert n_loops == 1 and keys[:n_loops] == ["compiled_loop@gaps"] * n_loops
    last = ["checks@crosscheck", "checks_rest@gaps", "checks_symbolic_first@gaps"]
    assert sorted(keys[-3:]) == last
    assert "compiled_loop@gaps" not in keys[n_loops:]
    gaps_pieces = report._pieces(report.gaps.checks, False)
    assert "compiled_loop@gaps" not in [report._key(p) for p in gaps_pieces]


def test_readings_of_the_text_are_counted_apart(rows):
    assert _row(rows, "Lemma 2, first part").status == CORRECTED  # computed since issue 42
    assert _row(rows, "Lemma 2, second part").status == CORRECTED
    assert not any(r.status == READING for r in rows)
    line = report.summary(rows)
    assert "readings" not in line and "reading " not in line
    assert report.summary([Row("(1)", "c", VERIFIED, "n")]) == "rows: verified 1"
    mixed = [
        Row("(1)", "c", VERIFIED, "n"),
        Row("(2)", "c", READING, "n"),
        Row("(3)", "c", EXAMPLE, "n"),
    ]
    assert report.summary(mixed) == (
        "rows: example 1, verified 1; readings of the text (not verdicts) 1"
    )


def test_a_shared_folder_computes_each_section_once_per_state_of_the_sources(tmp_path, monkeypatch):
    """With ``CACHE_VARIABLE`` set (the test session sets it), a section computed by one
    process is read by the next; an edit of the sources (another hash) computes it again."""
    name = report.SECTIONS[2][0]  # Lemma 1, a short section
    monkeypatch.setenv(report.CACHE_VARIABLE, str(tmp_path))
    computed = []
    real = report._compute_sections

    def counting(chosen, *args):
        computed.append([n for n, _ in chosen])
        return real(chosen, *args)

    monkeypatch.setattr(report, "_compute_sections", counting)
    first = report.run_all(include_numeric=False, only=[name], workers=1)
    again = report.run_all(include_numeric=False, only=[name], workers=1)
    assert again == first and computed == [[name], []]
    monkeypatch.setattr(report, "_sources_hash", lambda: "edited")
    assert report.run_all(include_numeric=False, only=[name], workers=1) == first
    assert computed == [[name], [], [name]]


# ---------------------------------------------------------------------------------------
# every row has a mutation test (the audit)
# ---------------------------------------------------------------------------------------

MODULES = ("mutations", "gaps", "crosscheck", "certificates")


def _declared_flips() -> dict[str, list[str]]:
    """Row -> the tests of test_derivations_{mutations,gaps,crosscheck,certificates}.py that
    declare, by ``@flips(row)`` (``verdict_flips``), that they move its verdict."""
    import importlib

    declared: dict[str, list[str]] = {}
    for m in MODULES:
        module = importlib.import_module(f"{__package__}.test_{m}")
        for name, test in vars(module).items():
            if name.startswith("test_") and callable(test):
                for eq in getattr(test, "flips", ()):
                    declared.setdefault(eq, []).append(f"{m}::{name}")
    return declared


def test_every_row_has_a_mutation_test(rows, monkeypatch):
    """Each row of the report (the symbolic ones here, the numeric cross-checks by name) is
    declared by a test that moves its verdict; only ``reading`` rows have none (nothing is
    computed there that could come out otherwise). The declarations are read, not run: each
    declaring test checks, when it runs, that it saw the row with two statuses."""
    from derivations import crosscheck

    monkeypatch.setattr(crosscheck, "servolab_available", lambda: False)  # names only
    names = {r.equation for r in rows} | {r.equation for r in crosscheck.checks()}
    readings = {r.equation for r in rows if r.status == READING}
    declared = _declared_flips()
    assert not set(declared) - names, f"declared rows the report has not: {set(declared) - names}"
    assert not readings & set(declared), f"readings declared as moved: {readings & set(declared)}"
    missing = names - readings - set(declared)
    assert not missing, f"rows no mutation test moves: {sorted(missing)}"
    # a row turned into a reading escapes this audit: that is a decision, made here
    assert readings == set(), readings  # Lemma 2's first part is computed since issue 42


def test_flips_fails_a_test_that_does_not_move_its_row():
    """The decorator the audit relies on: a row seen with one status fails the test, a row
    seen with two passes, rows a fixture hands in count, and a row never built fails."""
    from tests.support.verdict_flips import flips

    def build(*statuses: str) -> list[Row]:
        return [Row("(x)", "c", status, "n") for status in statuses]

    unpatched = Row.__init__
    with pytest.raises(AssertionError, match=r"\(x\)': \['verified'\]"):
        flips("(x)")(lambda: build(VERIFIED, VERIFIED))()
    with pytest.raises(AssertionError, match=r"\(y\)': \[\]"):
        flips("(x)", "(y)")(lambda: build(VERIFIED, FALSIFIED))()
    assert len(flips("(x)")(lambda: build(VERIFIED, FALSIFIED))()) == 2
    handed = build(CORRECTED)
    flips("(x)")(lambda rows: build(VERIFIED))(handed)
    assert Row.__init__ is unpatched  # restored, also after a failure


def test_markdown_and_html_tables_keep_a_claims_stars_and_underscores_literal():
    """The report page showed 'Delta* ... P1_f*' in italics (the * and _ read as emphasis):
    the Markdown table escapes them, and the book's HTML table escapes HTML and wraps."""
    from markdown_it import MarkdownIt

    row = Row("(33)", "Delta* = -P1^-1 P1' P1^-1 Delta, k1*s*x2 <x>", VERIFIED, "a_b*c_d")
    html = MarkdownIt("commonmark").enable("table").render(report.to_markdown([row]))
    assert "<em>" not in html and "Delta* = -P1^-1" in html and "k1*s*x2" in html
    assert "&lt;x&gt;" in html
    table = report.to_html([row])
    assert "&lt;x&gt;" in table and "a_b*c_d" in table and "table-layout:fixed" in table
    assert "overflow-wrap:anywhere" in table and "white-space:nowrap" in table
