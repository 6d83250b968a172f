"""The course (servolab.course): exercises, their checks, the student edition.

Most tests call the checkers in-process with right and wrong answers (cheap). The student
edition's checks are run by executing only its stub and check cells (no notebook run). That
the instructor edition passes every check is read from the executed notebooks that
``tests/test_notebooks.py`` and the book build share (jupyter-cache): no extra run when one of
them has executed the notebook in this session.
"""

from __future__ import annotations

import contextlib
import importlib.util
import io
import json
import math
import re
import subprocess
import sys
from pathlib import Path

import nbformat
import numpy as np
import pytest

from servolab import course
from servolab.course import core
from servolab.course.__main__ import main

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = sorted((ROOT / "notebooks").glob("*.ipynb"))
IDS = [p.stem for p in NOTEBOOKS]


def _tags(cell) -> list[str]:
    return list(cell.get("metadata", {}).get("tags", []))


def _status(exercise_id: str, answer) -> str:
    return course.verdict(exercise_id, answer).status


# ----------------------------------------------------------------------- notebooks' structure


@pytest.mark.parametrize("path", NOTEBOOKS, ids=IDS)
def test_each_notebook_has_three_exercises_each_with_a_solution_and_a_check(path):
    nb = nbformat.read(path, as_version=4)
    num = path.name[:2]
    registered = [e.id for e in course.exercises(num)]
    assert len(registered) >= 3, registered
    solutions = [c for c in nb.cells if "solution" in _tags(c)]
    checks = [c for c in nb.cells if "check" in _tags(c)]
    assert [c.metadata["exercise"] for c in solutions] == registered
    assert [c.metadata["exercise"] for c in checks] == registered
    start = next(i for i, c in enumerate(nb.cells) if c.source.startswith("## Exercises with"))
    for ex_id, sol, chk in zip(registered, solutions, checks, strict=True):
        ex = course.get(ex_id)
        assert sol.cell_type == "code" and "hide-cell" in _tags(sol), ex_id  # folded in the book
        assert nb.cells.index(sol) > start and nb.cells.index(chk) == nb.cells.index(sol) + 1
        assert re.search(rf"^{ex.name} = ", sol.source, flags=re.M), (ex_id, "defines the name")
        assert chk.source == f'course.check("{ex_id}", {ex.name})', chk.source
        prompt = nb.cells[nb.cells.index(sol) - 1]
        assert prompt.cell_type == "markdown" and f"Exercise {ex_id}" in prompt.source
        assert ex.goal.capitalize() in prompt.source, (ex_id, "names its learning goal")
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


# ------------------------------------------------------------------------- checks in-process


def test_a_verdict_never_shows_the_expected_number():
    v = course.verdict("01.1", 0.5)
    assert v.status == "wrong" and "Hint:" in v.message
    assert "0.27" not in str(v)


@pytest.mark.parametrize(
    ("exercise_id", "good", "bad"),
    [
        ("01.1", 0.27, [0.17, 0.2, 1.0]),
        ("01.2", (0.2 / 0.28, 5.0), [(0.1 / 0.28, 5.0), (0.2 / 0.28, 10.0)]),
        ("02.1", 1.0, [2.5, 1.4]),
        ("02.3", 0.0, [1e-3, -1.0]),
        ("03.1", (3.0, 10.0), [(0.3, 10.0), (1.5, 10.0), (3.0, 8.0)]),
        ("03.2", 0.2019, [5.0, 0.1, 1.0]),
        ("04.1", math.sqrt(5.0), [1 / math.sqrt(5.0), 5.0]),
        ("04.3", 0.1, [0.05, 1.0, 0.2]),
        ("05.3", "b", ["a", "c"]),
        ("06.2", 44.3, [50.0, 30.0]),
        ("06.3", (42, 5), [(36, 5), (42, 6)]),
        ("07.3", "falsified", ["verified", "corrected"]),
        ("08.3", "B", ["a", "c"]),
    ],
)
def test_numbers_and_choices(exercise_id, good, bad):
    assert _status(exercise_id, good) == "right", course.verdict(exercise_id, good)
    for answer in bad:
        v = course.verdict(exercise_id, answer)
        assert v.status == "wrong" and v.message, (answer, v)


@pytest.mark.parametrize("answer", ["0.27", [1, 2, 3], object(), float("nan"), True])
def test_an_answer_of_the_wrong_kind_is_wrong_not_a_crash(answer):
    v = course.verdict("01.1", answer)
    assert v.status == "wrong" and "could not be checked" in v.message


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


@pytest.mark.parametrize(
    ("exercise_id", "good", "bads"),
    [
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
                    t0
                    + 2 * math.sqrt(V0) / min(math.sqrt(2) * k2, math.sqrt(2) * s1 * k * np.min(g))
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
    ],
)
def test_functions_on_hidden_inputs(exercise_id, good, bads):
    assert _status(exercise_id, good) == "right", course.verdict(exercise_id, good)
    for bad in bads:
        assert _status(exercise_id, bad) == "wrong", course.verdict(exercise_id, bad)

    def raises(*args):
        raise ZeroDivisionError("my bug")

    v = course.verdict(exercise_id, raises)
    assert v.status == "wrong" and "ZeroDivisionError: my bug" in v.message


def test_the_python_control_block_on_unseen_scenarios():
    import control as ct

    def frozen(sc):
        a = (sc.KT * sc.KE / sc.Ra + sc.B) / sc.J
        return ct.tf([sc.k1 + sc.Lambda - a, sc.k1 * sc.Lambda], [1.0, a, 0.0])

    assert _status("06.1", frozen) == "right"
    assert _status("06.1", lambda sc: -frozen(sc)) == "wrong"
    assert _status("06.1", lambda sc: ct.tf([sc.k1 * sc.Lambda], [1.0, 25.0, 0.0])) == "wrong"
    assert _status("06.1", lambda sc: 3.0) == "wrong"


def test_the_frozen_loop_key_is_servolabs_loop_transfer():
    """06.1's checker states L(s) in closed form; it is what analysis.loop_transfer gives."""
    from servolab import analysis, scenarios

    sc = scenarios.get("sim-a", k1=20.0, Lambda=7.0)
    a = (sc.KT * sc.KE / sc.Ra + sc.B) / sc.J
    w = np.array([0.07, 13.0, 2300.0])
    want = (sc.k1 * sc.Lambda + (sc.k1 + sc.Lambda - a) * 1j * w) / (1j * w * (1j * w + a))
    got = np.asarray(analysis.loop_transfer(sc)(1j * w)).ravel()
    assert np.allclose(got, want, rtol=1e-6)


def test_sympy_proof_steps():
    import sympy as sp

    from derivations import error_dynamics

    W0, mu = sp.symbols("W0 mu", positive=True)
    assert _status("07.1", 2 * sp.sqrt(W0) / mu) == "right"
    assert _status("07.1", sp.sqrt(W0) / mu) == "wrong"
    assert _status("07.1", 2 * W0 / mu) == "wrong"
    assert "symbols" in course.verdict("07.1", sp.Symbol("T")).message
    phi2 = error_dynamics.default_defs(L=1, m=1).phi2[0]
    assert _status("07.2", -phi2) == "right"
    v = course.verdict("07.2", phi2)
    assert v.status == "wrong" and "printed" in v.message


def test_a_controller_on_the_emulated_rig():
    sc = __import__("servolab").scenarios.get("exp-1")
    k1, k2 = sc.KT / sc.Ra, sc.KT * sc.KE / sc.Ra

    def pd(t, q, qdot, xd, xd_dot, xd_ddot):
        return 20.0 * (xd - q) + 1.0 * (xd_dot - qdot)

    def pd_ff(t, q, qdot, xd, xd_dot, xd_ddot):
        ff = sc.J * xd_ddot + (k2 + sc.B) * xd_dot + sc.Tl + sc.Tc * math.tanh(xd_dot / 0.01)
        return pd(t, q, qdot, xd, xd_dot, xd_ddot) + ff / k1

    assert _status("08.2", pd_ff) == "right"
    v = course.verdict("08.2", pd)
    assert v.status == "wrong" and "feedforward" in v.message
    assert _status("08.2", lambda *a: None) == "not yet"


def test_progress_lists_the_last_verdicts():
    course.verdict("02.1", 1.0)
    course.verdict("02.3", ...)
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        course.progress("02")
    lines = out.getvalue().splitlines()
    assert len(lines) == len(course.exercises("02"))
    assert re.match(r"02\.1\s+right", lines[0]) and re.match(r"02\.3\s+not yet", lines[2])


# ------------------------------------------------------------------------ the student edition


@pytest.fixture(scope="module")
def student(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("student")
    assert main(["student", str(out)]) == 0
    return out


def test_student_edition_has_no_solution_and_no_output(student):
    written = sorted(student.glob("*.ipynb"))
    assert [p.name for p in written] == [p.name for p in NOTEBOOKS]
    for path in written:
        nb = nbformat.read(path, as_version=4)
        nbformat.validate(nb)
        text = path.read_text()
        assert '"solution"' not in text
        for cell in nb.cells:
            if cell.cell_type == "code":
                assert not cell.outputs and cell.execution_count is None
        stubs = [c for c in nb.cells if "stub" in _tags(c)]
        checks = [c for c in nb.cells if "check" in _tags(c)]
        assert [c.metadata["exercise"] for c in stubs] == [
            e.id for e in course.exercises(path.name[:2])
        ]
        assert len(checks) == len(stubs)
    # a solution's distinctive line is gone from the student's notebook 2
    assert "np.max(np.abs(prop0.theta_hat" not in (student / NOTEBOOKS[1].name).read_text()


@pytest.mark.parametrize("path", NOTEBOOKS, ids=IDS)
def test_every_check_of_the_student_edition_says_not_yet(student, path):
    """Run the stub and check cells of the student edition (nothing else): all 'not yet'."""
    nb = nbformat.read(student / path.name, as_version=4)
    namespace: dict = {"course": course}
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        for cell in nb.cells:
            if {"stub", "check"} & set(_tags(cell)):
                exec(
                    compile(cell.source, f"{path.name}:{cell.metadata['exercise']}", "exec"),
                    namespace,
                )
    lines = out.getvalue().splitlines()
    assert len(lines) == len(course.exercises(path.name[:2]))
    assert all(" not yet" in line for line in lines), lines


def test_student_command_line(tmp_path, capsys):
    """python -m servolab.course student OUT; one line and exit 2 for a bad OUT or source."""
    import os

    out = tmp_path / "edition"
    done = subprocess.run(
        [sys.executable, "-m", "servolab.course", "student", str(out)],
        capture_output=True,
        text=True,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
        timeout=120,
    )
    assert done.returncode == 0 and "wrote 8 notebooks" in done.stdout, done.stderr
    assert len(list(out.glob("*.ipynb"))) == 8
    a_file = tmp_path / "file.txt"
    a_file.write_text("x")
    for argv, named in (
        (["student", str(a_file)], "file.txt"),
        (["student", str(tmp_path / "x"), "--notebooks", str(tmp_path / "none")], "none"),
        (["student", str(ROOT / "notebooks")], "instructor"),
    ):
        capsys.readouterr()
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and named in err, err
    assert not (tmp_path / "x").exists()


def test_stub_values_are_not_yet():
    for stub in (..., None, (..., ...), [..., 1.0]):
        assert core.is_stub(stub)
    assert not core.is_stub((1.0, 2.0))


# ---------------------------------------------------------------------- the instructor edition


def _sibling(name: str):
    path = ROOT / "tests" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(f"_servolab_{name}", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


@pytest.mark.slow
@pytest.mark.parametrize("path", NOTEBOOKS, ids=IDS)
def test_every_check_of_the_instructor_edition_passes(path, tmp_path_factory):
    nbtests = _sibling("test_notebooks")
    executed, _, _ = nbtests.execute(path, nbtests.shared_cache_dir(tmp_path_factory))
    checks = [c for c in executed.cells if "check" in _tags(c)]
    assert checks
    for cell in checks:
        text = "".join(o.get("text", "") for o in cell.outputs if o.get("output_type") == "stream")
        assert text.startswith(f"✔ {cell.metadata['exercise']} right"), (cell.source, text)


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


def test_the_course_guide_lists_every_session_and_exercise():
    guide = (ROOT / "book" / "course_guide.md").read_text(encoding="utf-8")
    assert "file: course_guide" in (ROOT / "book" / "_toc.yml").read_text()
    for path in NOTEBOOKS:
        assert f"(notebooks/{path.name})" in guide, path.name
    for ex in course.exercises():
        assert f"| {ex.id} " in guide, ex.id
    assert "python -m servolab.course student" in guide and "speedup" in guide.lower()
