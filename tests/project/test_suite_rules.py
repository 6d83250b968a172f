"""The suite's own rules (tests/support/suite_rules.py): in CI nothing skips; long files go
first."""

from __future__ import annotations

import subprocess
import sys

import pytest

#: a conftest with the suite's rules only (the repository is on the path: tests/ is a package)
CONFTEST = (
    "from tests.support.suite_rules import pytest_collection_modifyitems,"
    " pytest_runtest_makereport\n"
)


@pytest.mark.parametrize("ci", [True, False])
def test_a_skip_fails_in_ci_and_skips_elsewhere(pytester, monkeypatch, ci):
    pytester.makeconftest(CONFTEST)
    pytester.makepyfile(
        test_tool="import pytest\n\ndef test_needs_a_tool():\n    pytest.skip('no tool here')\n"
    )
    if ci:
        monkeypatch.setenv("CI", "true")
    else:
        monkeypatch.delenv("CI", raising=False)
    result = pytester.runpytest("-p", "no:xdist", "-p", "no:cacheprovider")
    if ci:
        result.assert_outcomes(failed=1)
        result.stdout.fnmatch_lines(["*skipped with CI set*no tool here*nothing may skip*"])
    else:
        result.assert_outcomes(skipped=1)


def test_long_files_are_handed_out_first(pytester, monkeypatch):
    from tests.support import suite_rules

    # names of its own (a file named as one of the suite's would clash with its module)
    monkeypatch.setattr(suite_rules, "SLOW_FILES", {"test_zz_long.py": 60, "test_yy.py": 5})
    pytester.makeconftest(CONFTEST)
    pytester.makepyfile(
        test_aa="def test_a():\n    pass\n",
        test_yy="def test_y():\n    pass\n",
        test_zz_long="def test_z():\n    pass\n",
    )
    result = pytester.runpytest("-p", "no:xdist", "-p", "no:cacheprovider", "--co", "-q")
    lines = [line for line in result.stdout.lines if "::" in line]
    assert [line.split("::")[0] for line in lines] == [
        "test_zz_long.py",
        "test_yy.py",
        "test_aa.py",
    ]


def test_started_processes_import_the_tests_package(tmp_path, monkeypatch):
    """An installed copy on the path (as after ``pip install .``) does not win over the
    package the tests import, in a process started in another folder."""
    from tests.support import suite_rules

    import servolab

    installed = tmp_path / "site" / "servolab"
    installed.mkdir(parents=True)
    (installed / "__init__.py").write_text("")
    monkeypatch.setenv("PYTHONPATH", str(tmp_path / "site"))
    suite_rules.same_package_path(servolab.__file__)
    found = subprocess.run(
        [sys.executable, "-c", "import servolab; print(servolab.__file__)"],
        cwd=tmp_path, capture_output=True, text=True, check=True,
    ).stdout.strip()  # fmt: skip
    assert found == servolab.__file__
