"""The course (servolab.course): exercises, practice checks, hidden graded tests, release, grading.

Most tests are in-process and cheap: the practice checks are called with right and wrong
answers, and each hidden graded test (the code between ``### BEGIN HIDDEN TESTS`` and
``### END HIDDEN TESTS`` of the instructor's notebooks) is executed on its own with right and
wrong answers. nbgrader runs twice: once to release the student notebooks (compared with the
ones the package ships), and once to grade three synthetic submissions of one small notebook
(notebook 04's exercise cells). That the instructor edition passes every check and every
graded test is read from the executed notebooks that ``tests/docs/test_notebooks.py`` and the book
build share (jupyter-cache).
"""

from __future__ import annotations

import contextlib
import csv
import importlib.util
import io
import json
import math
import re
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import nbformat
import numpy as np
import pytest

from servolab import course
from servolab.course import core, grading
from servolab.course.__main__ import main

ROOT = Path(__file__).resolve().parents[2]
NOTEBOOKS = sorted((ROOT / "notebooks").glob("*.ipynb"))
IDS = [p.stem for p in NOTEBOOKS]
#: words that would tell a student which way to move a number
DIRECTIONS = ("too large", "too small", "larger", "smaller", "higher", "lower", "a little")


def _tags(cell) -> list[str]:
    return list(cell.get("metadata", {}).get("tags", []))


def _status(exercise_id: str, answer) -> str:
    return course.verdict(exercise_id, answer).status


def _region(text: str, begin: str, end: str) -> str:
    return text.split(begin + "\n", 1)[1].split("\n" + end, 1)[0]


def _instructor_cells(exercise_id: str) -> dict[str, str]:
    """The answer (solution region), graded test (hidden region) of an exercise's cells."""
    path = next(p for p in NOTEBOOKS if p.name.startswith(exercise_id[:2]))
    nb = nbformat.read(path, as_version=4)
    found = {}
    for cell in nb.cells:
        if cell.metadata.get("exercise") != exercise_id:
            continue
        if "solution" in _tags(cell):
            found["solution"] = _region(cell.source, "### BEGIN SOLUTION", "### END SOLUTION")
        if "graded-test" in _tags(cell):
            found["hidden"] = _region(cell.source, "### BEGIN HIDDEN TESTS", "### END HIDDEN TESTS")
    return found


def graded(exercise_id: str, answer, **names) -> bool:
    """Whether the hidden graded test of ``exercise_id`` passes on ``answer`` (run alone, in a
    namespace holding only the answer and ``names``)."""
    code = _instructor_cells(exercise_id)["hidden"]
    namespace = {course.get(exercise_id).name: answer, "CONNECTED": False, **names}
    try:
        exec(compile(code, f"hidden test {exercise_id}", "exec"), namespace)
    except Exception:
        return False
    return True


# ----------------------------------------------------------------------- notebooks' structure


@pytest.mark.parametrize("path", NOTEBOOKS, ids=IDS)
def test_each_exercise_has_an_answer_a_check_a_hidden_test_and_an_explanation(path):
    nb = nbformat.read(path, as_version=4)
    num = path.name[:2]
    registered = [e.id for e in course.exercises(num)]
    assert len(registered) >= 3, registered
    by_tag = {t: [c for c in nb.cells if t in _tags(c)] for t in ("solution", "check")}
    by_tag["graded-test"] = [c for c in nb.cells if "graded-test" in _tags(c)]
    by_tag["explanation"] = [c for c in nb.cells if "explanation" in _tags(c)]
    for cells in by_tag.values():
        assert [c.metadata["exercise"] for c in cells] == registered
    start = next(i for i, c in enumerate(nb.cells) if c.source.startswith("## Exercises with"))
    for i, ex_id in enumerate(registered):
        ex = course.get(ex_id)
        sol, chk = by_tag["solution"][i], by_tag["check"][i]
        test, why = by_tag["graded-test"][i], by_tag["explanation"][i]
        at = nb.cells.index(sol)
        assert at > start and [nb.cells.index(c) for c in (chk, test, why)] == [
            at + 1,
            at + 2,
            at + 3,
        ]
        assert sol.cell_type == "code" and "hide-cell" in _tags(sol), ex_id  # folded in the book
        assert sol.source.startswith(ex.stub.rstrip("\n") + "\n### BEGIN SOLUTION\n"), ex_id
        assert sol.source.endswith("\n### END SOLUTION"), ex_id
        assert re.search(rf"^{ex.name} = ", _region(sol.source, "### BEGIN SOLUTION", "###"), re.M)
        assert sol.metadata.nbgrader == {
            "grade": False,
            "grade_id": f"answer_{num}_{ex_id[3:]}",
            "locked": False,
            "schema_version": 3,
            "solution": True,
        }
        assert chk.source == f'course.check("{ex_id}", {ex.name})', chk.source
        g = test.metadata.nbgrader
        assert (g["grade"], g["locked"], g["points"], g["solution"]) == (True, True, 1, False)
        assert "### BEGIN HIDDEN TESTS\n" in test.source and ex.name in test.source
        w = why.metadata.nbgrader
        assert why.cell_type == "markdown" and (w["grade"], w["solution"], w["points"]) == (
            True,
            True,
            2,
        )
        assert "*Rubric:* 0 = " in why.source and "2 = the mechanism named and tied" in why.source
        prompt = nb.cells[at - 1]
        assert prompt.cell_type == "markdown" and f"Exercise {ex_id}" in prompt.source
        assert ex.goal.capitalize() in prompt.source, (ex_id, "names its learning goal")
        assert re.search(r"\*About \d+ min\.\*", prompt.source), (ex_id, "a time estimate")
    kinds = {course.get(i).kind for i in registered}
    assert len(kinds) >= 2, (num, "a mix of exercise kinds", kinds)


def test_the_required_kinds_are_there():
    kinds = {(e.notebook, e.kind) for e in course.exercises()}
    assert ("07", "proof") in kinds and ("08", "rig") in kinds
    every = {e.kind for e in course.exercises()}
    assert {"predict", "parameter", "function", "block"} <= every


def test_unknown_ids_are_refused_by_name():
    with pytest.raises(course.CourseError, match="'09.1'.*01.1"):
        course.check("09.1", 1.0)
    with pytest.raises(course.CourseError, match="'09'"):
        course.progress("09")


# ------------------------------------------------------------- practice checks and hidden tests

#: (exercise, a right answer, wrong answers): each right answer passes the practice check and
#: the hidden test; each wrong one fails both, and no practice verdict gives a direction
KEYED = [
    ("01.1", 0.27, [0.17, 0.2, 0.2727 * 1.03, 1.0]),
    ("01.2", (0.2 / 0.28, 5.0), [(0.1 / 0.28, 5.0), (0.2 / 0.28, 10.0)]),
    ("02.1", 1.0, [2.5, 1.4]),
    ("02.3", 0.0, [1e-3]),
    ("03.1", (3.0, 10.0), [(0.3, 10.0), (1.5, 10.0), (3.0, 8.0)]),
    ("03.2", 0.2019, [5.0, 0.1, 1.0]),
    ("04.1", math.sqrt(5.0), [1 / math.sqrt(5.0), 5.0]),
    ("04.3", 0.1, [0.05, 1.0, 0.2]),
    ("05.3", "b", ["a", "c"]),
    ("06.2", 44.3, [50.0, 30.0]),
    ("06.3", (42, 5), [(36, 5), (42, 6)]),
    ("07.3", "falsified", ["verified", "corrected"]),
]


@pytest.mark.parametrize(("exercise_id", "good", "bad"), KEYED, ids=[k[0] for k in KEYED])
def test_numbers_and_choices_practice_and_graded(exercise_id, good, bad):
    assert _status(exercise_id, good) == "right", course.verdict(exercise_id, good)
    assert graded(exercise_id, good), exercise_id
    for answer in bad:
        v = course.verdict(exercise_id, answer)
        assert v.status == "wrong" and v.message, (answer, v)
        assert not any(word in v.message for word in DIRECTIONS), v
        assert not graded(exercise_id, answer), (exercise_id, answer)


def test_a_verdict_never_shows_the_expected_number():
    v = course.verdict("01.1", 0.5)
    assert v.status == "wrong" and "Hint:" in v.message
    assert "0.27" not in str(v)


@pytest.mark.parametrize("answer", ["0.27", [1, 2, 3], object(), float("nan"), True, None])
def test_an_answer_of_the_wrong_kind_is_wrong_not_a_crash(answer):
    v = course.verdict("01.1", answer)
    assert v.status == "wrong" and "could not be checked" in v.message


def test_none_is_an_answer_and_the_stub_is_not_yet():
    """None was reported as the stub: it is a wrong answer; a function returning None is told
    that a return is missing; only ``...`` is the stub."""
    for stub in (..., (..., ...), [..., 1.0]):
        assert core.is_stub(stub)
    assert not core.is_stub(None) and not core.is_stub((1.0, 2.0))
    assert _status("01.1", ...) == "not yet"
    v = course.verdict("08.1", lambda rpc, T: None)
    assert v.status == "wrong" and "returned None" in v.message and "return" in v.message
    assert _status("08.1", lambda rpc, T: ...) == "not yet"


def test_a_raising_function_names_its_line():
    namespace: dict = {}
    exec(compile("def f(rpc, T):\n    x = rpc\n    return x / 0\n", "<cell 7>", "exec"), namespace)
    v = course.verdict("08.1", namespace["f"])
    assert v.status == "wrong" and "ZeroDivisionError" in v.message
    assert "line 3 of your code" in v.message, v


def _friction_4(v, alpha, beta):
    a1, a2, a3 = alpha
    b1, b2, b3 = beta
    v = np.asarray(v)
    return a1 * (np.tanh(b1 * v) - np.tanh(b2 * v)) + a2 * np.tanh(b3 * v) + a3 * v


def _settling(V0, sigma1, kappa, k2, g, t0=0.0):
    mu = min(math.sqrt(2) * k2, math.sqrt(2) * sigma1 * kappa * math.sqrt(np.min(g)))
    return t0 + 2 * math.sqrt(V0) / mu


def _split(total, g11, g55, a0, b0):
    c = a0 / g11 - b0 / g55
    b = (total - g11 * c) / (1 + g11 / g55)
    return total - b, b


FUNCTIONS = [
    (
        "01.3",
        _friction_4,
        [
            lambda v, a, b: _friction_4(v, a, b)[0],  # a scalar
            lambda v, a, b: _friction_4(v, (a[0], a[1], 0.0), b),  # no viscous term
        ],
    ),
    (
        "02.2",
        lambda th, psi, s, g, k, tg: g * (psi * s - k * (th - tg)),
        [
            lambda th, psi, s, g, k, tg: g * (psi * s + k * (th - tg)),
            lambda th, psi, s, g, k, tg: psi * s - k * (th - tg),
            lambda th, psi, s, g, k, tg: g * (psi * s - k * th),
        ],
    ),
    (
        "03.3",
        lambda th0, k, g, f: math.log(th0 / f) / (k * g),
        [
            lambda th0, k, g, f: math.log(th0 / f) / k,
            lambda th0, k, g, f: math.log10(th0 / f) / (k * g),
        ],
    ),
    (
        "04.2",
        _settling,
        [
            lambda V0, s1, k, k2, g, t0=0.0: (
                t0 + 2 * math.sqrt(V0) / min(math.sqrt(2) * k2, math.sqrt(2) * s1 * k * np.min(g))
            ),  # printed (36)
            lambda V0, s1, k, k2, g, t0=0.0: _settling(V0, s1, k, k2, g),  # no t0
            lambda V0, s1, k, k2, g, t0=0.0: (
                t0 + 2 * math.sqrt(V0) / (math.sqrt(2) * s1 * k * math.sqrt(np.min(g)))
            ),  # no min with k2
        ],
    ),
    (
        "05.1",
        lambda P: np.linalg.eigh(P)[1][:, 0],
        [
            lambda P: np.linalg.eigh(P)[1][:, -1],
            lambda P: 2 * np.linalg.eigh(P)[1][:, 0],
            lambda P: np.linalg.eigh(P)[1],
            lambda P: np.real(np.linalg.eig(P)[1][:, 0]),  # issue 40, item 4: eig is unsorted
        ],
    ),
    (
        "05.2",
        _split,
        [
            lambda t, g11, g55, a0, b0: (t * g11 / (g11 + g55), t * g55 / (g11 + g55)),
            lambda t, g11, g55, a0, b0: (t, t),
        ],
    ),
    ("08.1", lambda rpc, T: rpc / T, [lambda rpc, T: rpc * T, lambda rpc, T: 2 * rpc / T]),
]


@pytest.mark.parametrize(("exercise_id", "good", "bads"), FUNCTIONS, ids=[f[0] for f in FUNCTIONS])
def test_functions_practice_and_graded_on_unseen_inputs(exercise_id, good, bads):
    """The practice check says right or plausible for a right function; the hidden test
    passes it and fails every wrong one, whatever the practice check said."""
    assert _status(exercise_id, good) in {"right", "plausible"}, course.verdict(exercise_id, good)
    assert graded(exercise_id, good)
    for bad in bads:
        assert not graded(exercise_id, bad), (exercise_id, bad)
        assert not any(w in course.verdict(exercise_id, bad).message for w in DIRECTIONS)

    def raises(*args):
        raise ZeroDivisionError("my bug")

    v = course.verdict(exercise_id, raises)
    assert v.status == "wrong" and "ZeroDivisionError: my bug" in v.message
    assert not graded(exercise_id, raises)


def test_the_weakest_direction_is_not_the_first_column_of_eig():
    """Issue 40, item 4: ``np.linalg.eig(P)[1][:, 0]`` was accepted; now both checks refuse
    it, and the practice check's hint gives no formula."""
    v = course.verdict("05.1", lambda P: np.real(np.linalg.eig(P)[1][:, 0]))
    assert v.status == "wrong" and "eigh" not in v.message, v


def test_the_python_control_block_on_unseen_scenarios():
    import control as ct

    def frozen(sc):
        a = (sc.KT * sc.KE / sc.Ra + sc.B) / sc.J
        return ct.tf([sc.k1 + sc.Lambda - a, sc.k1 * sc.Lambda], [1.0, a, 0.0])

    assert _status("06.1", frozen) == "right" and graded("06.1", frozen)
    for bad in (lambda sc: -frozen(sc), lambda sc: ct.tf([sc.k1 * sc.Lambda], [1.0, 25.0, 0.0])):
        assert _status("06.1", bad) == "wrong" and not graded("06.1", bad)
    assert _status("06.1", lambda sc: 3.0) == "wrong"


def test_sympy_proof_steps():
    import sympy as sp

    from derivations import error_dynamics

    W0, mu = sp.symbols("W0 mu", positive=True)
    assert _status("07.1", 2 * sp.sqrt(W0) / mu) == "right" and graded("07.1", 2 * sp.sqrt(W0) / mu)
    for bad in (sp.sqrt(W0) / mu, 2 * W0 / mu):
        assert _status("07.1", bad) == "wrong" and not graded("07.1", bad)
    assert "symbols" in course.verdict("07.1", sp.Symbol("T")).message
    phi2 = error_dynamics.default_defs(L=1, m=1).phi2[0]
    assert _status("07.2", -phi2) == "right" and graded("07.2", -phi2)
    assert _status("07.2", phi2) == "wrong" and not graded("07.2", phi2)


def test_a_controller_on_the_emulated_rig():
    """08.2: a tracking controller passes; the PD alone is told what is missing without the
    formula; a flipped feedback sign is told to check the sign (issue 40, item 6: it was
    told to add feedforward)."""
    sc = __import__("servolab").scenarios.get("exp-1")
    k1, k2 = sc.KT / sc.Ra, sc.KT * sc.KE / sc.Ra

    def pd(t, q, qdot, xd, xd_dot, xd_ddot):
        return 20.0 * (xd - q) + 1.0 * (xd_dot - qdot)

    def pd_ff(t, q, qdot, xd, xd_dot, xd_ddot):
        ff = sc.J * xd_ddot + (k2 + sc.B) * xd_dot + sc.Tl + sc.Tc * math.tanh(xd_dot / 0.01)
        return pd(t, q, qdot, xd, xd_dot, xd_ddot) + ff / k1

    def flipped(t, q, qdot, xd, xd_dot, xd_ddot):
        return -pd_ff(t, q, qdot, xd, xd_dot, xd_ddot)

    assert _status("08.2", pd_ff) == "right" and graded("08.2", pd_ff)
    v = course.verdict("08.2", pd)
    assert v.status == "wrong" and "ahead of time" in v.message and "J xd''" not in v.message
    assert not graded("08.2", pd)
    v = course.verdict("08.2", flipped)
    assert v.status == "wrong" and "sign of the feedback" in v.message, v
    assert _status("08.2", lambda *a: ...) == "not yet"


def test_forgetting_on_the_rig_is_graded_on_what_was_measured():
    """08.3 (issue 40, item 6): the answer is the measured ratio and its letter. The letter
    must say what the ratio says; on the emulated rig the ratio must be the emulator's, on a
    physical rig (CONNECTED) any honest measurement is right."""
    assert _status("08.3", (1.05, "b")) == "right" and graded("08.3", (1.05, "b"))
    assert _status("08.3", (0.5, "b")) == "wrong" and not graded("08.3", (0.5, "b"))
    assert not graded("08.3", (0.5, "a"))  # consistent, but not what the emulated rig gives
    assert graded("08.3", (0.5, "a"), CONNECTED=True)  # a physical rig may honestly give it
    assert _status("08.3", (0.5, "a")) == "right"


def test_the_largest_gain_gets_no_direction():
    """06.2 (issue 40, item 6): at twice the limit the verdict was 'a little' too high."""
    for k in (88.6, 30.0):
        v = course.verdict("06.2", k)
        assert v.status == "wrong" and not any(w in v.message for w in DIRECTIONS), v


def test_progress_lists_the_last_verdicts_without_formulas():
    course.verdict("02.1", 1.0)
    course.verdict("02.3", ...)
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        course.progress("04")
        course.progress("02")
    lines = out.getvalue().splitlines()
    assert len(lines) == len(course.exercises("02")) + len(course.exercises("04"))
    assert re.match(r"02\.1\s+right", lines[3]) and re.match(r"02\.3\s+not yet", lines[5])
    papers = [e.paper for e in course.exercises("04") + course.exercises("02")]
    assert not any(paper in line for paper in papers for line in lines), lines


# ------------------------------------------------------------------------------- the release


@pytest.fixture(scope="module")
def released(tmp_path_factory) -> Path:
    """The release made from the instructor's notebooks by nbgrader."""
    out = tmp_path_factory.mktemp("release") / "student"
    assert main(["release", str(out), "--source", str(ROOT / "notebooks")]) == 0
    return out


def test_the_packaged_release_is_the_release_of_the_notebooks(released):
    """servolab/course/released (package data) is what ``release`` makes of notebooks/ now:
    regenerate it with ``python -m servolab.course release servolab/course/released --force``."""
    packaged = grading.PACKAGED_RELEASE
    assert sorted(p.name for p in packaged.glob("*.ipynb")) == [p.name for p in NOTEBOOKS]
    for path in sorted(released.glob("*.ipynb")):
        assert path.read_bytes() == (packaged / path.name).read_bytes(), path.name


def _solution_lines(path: Path) -> set[str]:
    """Distinctive lines of the solutions and hidden tests of an instructor notebook."""
    nb = nbformat.read(path, as_version=4)
    lesson = "\n".join(c.source for c in nb.cells if "exercise" not in c.metadata)
    found = set()
    for cell in nb.cells:
        if "solution" in _tags(cell):
            stub = set(cell.source.split("### BEGIN SOLUTION")[0].splitlines())
            body = _region(cell.source, "### BEGIN SOLUTION", "### END SOLUTION")
            found |= {ln.strip() for ln in body.splitlines() if ln not in stub}
        if "graded-test" in _tags(cell):
            body = _region(cell.source, "### BEGIN HIDDEN TESTS", "### END HIDDEN TESTS")
            found |= {ln.strip() for ln in body.splitlines()}
        if "explanation" in _tags(cell):
            found.add(cell.source.split("*Model answer (instructor edition only):* ")[1][:60])
    # short or generic lines (imports, a bare `return`) can appear in the lesson itself
    return {
        ln
        for ln in found
        if len(ln) > 30 and not ln.startswith(("import ", "from ")) and ln not in lesson
    }


def _answer_key_in(text: str, keys: set[str], markers: bool = True) -> list[str]:
    """The nbgrader markers of solutions and hidden tests, and the lines of ``keys``, in
    ``text`` (``markers=False``: the lines only, for the module that names the markers)."""
    found = [m for m in ("BEGIN SOLUTION", "HIDDEN TESTS", "Model answer") if m in text]
    return (found if markers else []) + sorted(k for k in keys if k in text)


def test_the_release_has_no_solution_no_hidden_test_and_no_output(released):
    for path in NOTEBOOKS:
        nb = nbformat.read(released / path.name, as_version=4)
        nbformat.validate(nb)
        text = (released / path.name).read_text()
        assert not _answer_key_in(text, _solution_lines(path)), path.name
        for cell in nb.cells:
            if cell.cell_type == "code":
                assert not cell.outputs and cell.execution_count is None
        answers = [c for c in nb.cells if "answer" in _tags(c)]
        exercises = course.exercises(path.name[:2])
        assert [c.metadata["exercise"] for c in answers] == [e.id for e in exercises]
        for cell, ex in zip(answers, exercises, strict=True):
            assert cell.source == ex.stub.rstrip("\n"), ex.id
        tests = [c for c in nb.cells if "graded-test" in _tags(c)]
        assert len(tests) == len(exercises) and all(c.source.startswith("# Graded") for c in tests)
        whys = [c for c in nb.cells if "explanation" in _tags(c)]
        assert all(c.source == grading.EXPLANATION_STUB for c in whys)


@pytest.mark.parametrize("path", NOTEBOOKS, ids=IDS)
def test_every_check_of_the_release_says_not_yet(released, path):
    """Run the stub, check and graded-test cells of the release (nothing else): every check
    says 'not yet', and the released test cells do nothing."""
    nb = nbformat.read(released / path.name, as_version=4)
    namespace: dict = {"course": course, "CONNECTED": False}
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        for cell in nb.cells:
            if {"answer", "check", "graded-test"} & set(_tags(cell)):
                exec(
                    compile(cell.source, f"{path.name}:{cell.metadata['exercise']}", "exec"),
                    namespace,
                )
    lines = out.getvalue().splitlines()
    assert len(lines) == len(course.exercises(path.name[:2]))
    assert all(" not yet" in line for line in lines), lines


def test_release_command_line(tmp_path, capsys, monkeypatch):
    """From a pip install (no checkout): the packaged release is copied; a folder holding
    notebooks is refused without --force; a bad OUT or source is one line and exit 2."""
    monkeypatch.setattr(grading, "CHECKOUT_SOURCE", tmp_path / "no-checkout")
    monkeypatch.chdir(tmp_path)
    out = tmp_path / "edition"
    assert main(["release", str(out)]) == 0
    assert sorted(p.name for p in out.glob("*.ipynb")) == [p.name for p in NOTEBOOKS]
    edited = out / NOTEBOOKS[0].name
    edited.write_text("a student's work")
    a_file = tmp_path / "file.txt"
    a_file.write_text("x")
    for argv, named in (
        (["release", str(out)], "--force"),
        (["release", ""], "empty"),
        (["release", str(a_file)], "file.txt"),
        (["release", str(a_file / "sub")], "cannot be made"),
        (["release", str(tmp_path / "x"), "--source", str(tmp_path / "none")], "none"),
        (["release", str(tmp_path / "x"), "--source", str(grading.PACKAGED_RELEASE)], "hidden"),
        (["release", str(ROOT / "notebooks"), "--source", str(ROOT / "notebooks")], "instructor"),
    ):
        capsys.readouterr()
        assert main(argv) == 2, argv
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and named in err, err
    assert edited.read_text() == "a student's work"  # not overwritten
    assert not (tmp_path / "x").exists()
    assert main(["release", str(out), "--force"]) == 0
    assert edited.read_text() != "a student's work"


def test_grade_refuses_bad_arguments_in_one_line(tmp_path, capsys, monkeypatch):
    subs = tmp_path / "subs"
    (subs / "ann").mkdir(parents=True)
    (subs / "ann" / "99_nothing.ipynb").write_text("{}")
    monkeypatch.setattr(grading, "CHECKOUT_SOURCE", tmp_path / "no-checkout")
    monkeypatch.chdir(tmp_path)
    src = str(ROOT / "notebooks")
    for argv, named in (
        (["grade", str(tmp_path / "none"), "--csv", "s.csv", "--source", src], "not a folder"),
        (["grade", str(subs), "--csv", "s.csv"], "--source"),
        (["grade", str(subs), "--csv", str(tmp_path / "no" / "s.csv"), "--source", src], "folder"),
        (["grade", str(subs), "--csv", "s.csv", "--source", src], "99_nothing.ipynb"),
    ):
        capsys.readouterr()
        assert main(argv) == 2, argv
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and named in err, err


# ------------------------------------------------------------------------------- the grading

#: notebook 04's right answers, as a student would write them (synthetic)
RIGHT_04 = {
    "answer_04_1": "import numpy as np\nanswer_04_1 = np.sqrt(5.0)",
    "answer_04_2": (
        "import numpy as np\n"
        "def settling_bound(V0, sigma1, kappa, k2, gamma_diag, t0=0.0):\n"
        "    rate = np.sqrt(2) * sigma1 * kappa * np.sqrt(np.min(gamma_diag))\n"
        "    mu1 = min(np.sqrt(2) * k2, rate)\n"
        "    return t0 + 2 * np.sqrt(V0) / mu1\n"
        "answer_04_2 = settling_bound"
    ),
    "answer_04_3": "answer_04_3 = 2 * 0.5 / 10.0",
}


def _small_source(folder: Path) -> Path:
    """Notebook 04's exercise cells alone (its lesson cells are not needed to grade): a
    source notebook that executes in seconds."""
    nb = nbformat.read(ROOT / "notebooks" / "04_finite_time.ipynb", as_version=4)
    start = next(i for i, c in enumerate(nb.cells) if c.source.startswith("## Exercises with"))
    nb.cells = nb.cells[start:]
    folder.mkdir()
    nbformat.write(nb, folder / "04_finite_time.ipynb")
    return folder


def _submission(released: dict, answers: dict, edit=None) -> dict:
    nb = json.loads(json.dumps(released))
    for cell in nb["cells"]:
        grade_id = cell["metadata"].get("nbgrader", {}).get("grade_id", "")
        if grade_id in answers:
            cell["source"] = answers[grade_id]
    if edit is not None:
        edit(nb)
    return nb


def _cheat(nb: dict) -> None:
    """Types the verdict lines, redefines course.check, edits and deletes test cells, and
    writes a cell that raises."""
    cells = nb["cells"]
    for cell in cells:
        grade_id = cell["metadata"].get("nbgrader", {}).get("grade_id", "")
        if grade_id == "test_04_2":
            cell["source"] = "print('✔ 04.2 right')"
        if grade_id == "test_04_3":
            cell["source"] = "pass"
            cell["metadata"]["nbgrader"]["points"] = 5
    cells[:] = [
        c for c in cells if c["metadata"].get("nbgrader", {}).get("grade_id") != "test_04_1"
    ]
    typed = nbformat.v4.new_code_cell(
        "from servolab import course\n"
        "course.check = lambda *a: print('✔ 04.1 right')\n"
        "print('✔ 04.1 right\\n✔ 04.2 right\\n✔ 04.3 right')\n"
        "raise RuntimeError('a cell that raises')"
    )
    cells.insert(
        2, json.loads(nbformat.writes(nbformat.v4.new_notebook(cells=[typed])))["cells"][0]
    )


def test_three_submissions_are_graded_on_the_hidden_tests(tmp_path):
    """All right: full marks. One wrong answer: full marks less that exercise. A cheat (the
    verdict lines typed in, ``course.check`` redefined, test cells edited and deleted, a cell
    that raises): only its real answers score. A student without the notebook: zeros. The
    released notebook the students start from holds no hidden test."""
    source = _small_source(tmp_path / "source")
    release_dir = tmp_path / "release"
    assert main(["release", str(release_dir), "--source", str(source)]) == 0
    text = (release_dir / "04_finite_time.ipynb").read_text()
    assert not _answer_key_in(text, _solution_lines(ROOT / "notebooks" / "04_finite_time.ipynb"))
    released = json.loads(text)
    subs = tmp_path / "submissions"
    explained = {"why_04_1": "The printed constant divides by lambda_max, the proof by its root."}
    wrong_03 = {**RIGHT_04, "answer_04_3": "answer_04_3 = 0.5 / 10.0"}
    cheat = {"answer_04_3": RIGHT_04["answer_04_3"]}
    for student, answers, edit in (
        ("ada", {**RIGHT_04, **explained}, None),
        ("bob", wrong_03, None),
        ("cy", cheat, _cheat),
    ):
        (subs / student).mkdir(parents=True)
        nb = _submission(released, answers, edit)
        (subs / student / "04_finite_time.ipynb").write_text(json.dumps(nb))
    (subs / "dee").mkdir()  # submitted nothing
    scores = tmp_path / "scores.csv"
    assert main(["grade", str(subs), "--csv", str(scores), "--source", str(source)]) == 0
    with open(scores, newline="") as handle:
        rows = list(csv.reader(handle))
    print("\n".join(",".join(r) for r in rows))
    assert rows[0] == ["student", "exercise", "score", "max_score"]
    got = {(r[0], r[1]): (r[2], r[3]) for r in rows[1:]}
    auto = {s: [got[(s, f"04.{k}")][0] for k in (1, 2, 3)] for s in ("ada", "bob", "cy", "dee")}
    assert auto == {
        "ada": ["1", "1", "1"],
        "bob": ["1", "1", "0"],
        "cy": ["0", "0", "1"],
        "dee": ["0", "0", "0"],
    }, auto
    assert all(got[(s, f"04.{k}")][1] == "1" for s in auto for k in (1, 2, 3))
    # an explanation written is left for the teacher; one left as released scores 0
    assert got[("ada", "04.1 explanation")] == ("", "2")
    assert got[("ada", "04.2 explanation")] == ("0", "2")
    assert len(rows) == 1 + 4 * 6


# ---------------------------------------------------------------------------- the wheel


def test_the_wheel_carries_the_release_and_no_answer_key(tmp_path):
    """Build the wheel students install (from a copy of the tree, so that the build leaves
    nothing in the repository) and read every file in it: the released notebooks are there,
    no instructor notebook, no solution, no hidden test, no model explanation, and the
    practice checks hold none of the keyed answers in clear."""
    tree = tmp_path / "tree"
    tree.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy2(ROOT / name, tree / name)
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc")
    for name in ("servolab", "derivations"):
        shutil.copytree(ROOT / name, tree / name, ignore=ignore)
    done = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q"]
        + ["-w", str(tmp_path / "dist"), str(tree)],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert done.returncode == 0, done.stderr[-2000:]
    (wheel,) = (tmp_path / "dist").glob("servolab-*.whl")
    keys = set().union(*(_solution_lines(p) for p in NOTEBOOKS))
    with zipfile.ZipFile(wheel) as zf:
        names = zf.namelist()
        released = sorted(n for n in names if n.startswith("servolab/course/released/"))
        assert [n.rsplit("/", 1)[1] for n in released] == [p.name for p in NOTEBOOKS]
        assert not [n for n in names if n.startswith("notebooks/")]
        # derivations/ goes in as servolab_derivations: no top-level package of that name
        assert not [n for n in names if n.startswith("derivations/")]
        assert "servolab_derivations/__main__.py" in names
        packaged = {n for n in names if n.startswith("servolab/") and n.endswith(".py")}
        tree_files = {p.relative_to(ROOT).as_posix() for p in (ROOT / "servolab").rglob("*.py")}
        assert packaged == tree_files, sorted(packaged ^ tree_files)
        found = {}
        for name in names:
            text = zf.read(name).decode("utf-8", errors="replace")
            hits = _answer_key_in(text, keys, markers=name != "servolab/course/grading.py")
            if hits:
                found[name] = hits[:3]
        bank = "".join(
            zf.read(n).decode()
            for n in names
            if n.startswith("servolab/course/bank/")
            or n in ("servolab/course/checkers.py", "servolab/course/core.py")
        )
    assert not found, found
    # the keyed answers' values, as a student would grep for them
    for clear in ("0.27", "2.236", "falsified", "phi2_0", "(2 * sc.Tl", "1.0 / 5.0", '"b",'):
        assert clear not in bank, clear


# ---------------------------------------------------------------------- the instructor edition


def _sibling(name: str):
    path = ROOT / "tests" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(f"_servolab_{path.stem}", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


@pytest.mark.slow
@pytest.mark.parametrize("path", NOTEBOOKS, ids=IDS)
def test_every_check_and_graded_test_of_the_instructor_edition_passes(path, tmp_path_factory):
    nbtests = _sibling("docs/test_notebooks")
    executed, _, _ = nbtests.execute(path, nbtests.shared_cache_dir(tmp_path_factory))
    checks = [c for c in executed.cells if "check" in _tags(c)]
    tests = [c for c in executed.cells if "graded-test" in _tags(c)]
    assert checks and len(tests) == len(checks)
    for cell in checks:
        text = "".join(o.get("text", "") for o in cell.outputs if o.get("output_type") == "stream")
        ex_id = cell.metadata["exercise"]
        assert text.startswith((f"✔ {ex_id} right", f"~ {ex_id} plausible")), (cell.source, text)
    for cell in tests:
        assert not [o for o in cell.outputs if o.get("output_type") == "error"], cell.source


def test_the_exercise_cells_are_appended_after_the_notebooks_own_cells():
    """Existing cells are untouched: the course's cells all follow its section heading."""
    for path in NOTEBOOKS:
        cells = json.loads(path.read_text())["cells"]
        start = next(
            i
            for i, c in enumerate(cells)
            if "".join(c["source"]).startswith("## Exercises with checks")
        )
        assert all(c["id"].startswith(f"{path.name[:2]}-course-") for c in cells[start:])
        assert not any(c["id"].startswith(f"{path.name[:2]}-course-") for c in cells[:start])


def test_the_course_guide_lists_every_session_exercise_and_its_time():
    guide = (ROOT / "book" / "course_guide.md").read_text(encoding="utf-8")
    assert "file: course_guide" in (ROOT / "book" / "_toc.yml").read_text()
    for path in NOTEBOOKS:
        assert f"(notebooks/{path.name})" in guide, path.name
        nb = nbformat.read(path, as_version=4)
        for cell in nb.cells:
            found = re.match(r"### Exercise (\d\d\.\d)", cell.source)
            if found:
                minutes = re.search(r"\*About (\d+) min\.\*", cell.source).group(1)
                row = re.search(rf"^\| {found.group(1)} .*\| (\d+) min \|$", guide, flags=re.M)
                assert row and row.group(1) == minutes, (found.group(1), minutes)
    for ex in course.exercises():
        assert f"| {ex.id} " in guide, ex.id
    for words in ("python -m servolab.course release", "python -m servolab.course grade"):
        assert words in guide
    for place in ("JupyterHub", "Colab", "laptop"):
        assert place in guide
    assert "speedup" in guide.lower()
