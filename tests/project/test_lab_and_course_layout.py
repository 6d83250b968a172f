"""The course's exercises gathered explicitly, one module per notebook, and the lab's
public names (issue 44). Circles, clashing names and module lengths of the whole package,
the lab and the course included, are ``test_layout.py``'s."""

from __future__ import annotations

import importlib
from pathlib import Path

import pytest

#: the repository (found upwards: the file may move into a subfolder of tests/)
ROOT = next(p for p in Path(__file__).resolve().parents if (p / "pyproject.toml").is_file())


def test_the_exercises_are_gathered_explicitly_one_module_per_notebook():
    from servolab import course
    from servolab.course import bank

    assert [e.id for e in course.exercises()] == [e.id for e in bank.EXERCISES]
    assert [e.id for m in bank.MODULES for e in m.EXERCISES] == [e.id for e in bank.EXERCISES]
    notebooks = sorted(p.stem for p in (ROOT / "notebooks").glob("[0-9][0-9]_*.ipynb"))
    assert [m.__name__.rpartition(".")[2] for m in bank.MODULES] == [f"nb{n}" for n in notebooks]
    for m in bank.MODULES:  # each module holds the exercises of its notebook only
        assert {e.notebook for e in m.EXERCISES} == {m.__name__.rpartition(".nb")[2][:2]}


def test_importing_an_exercise_module_registers_nothing():
    """A module's exercises exist in its ``EXERCISES`` only: importing it again (a fresh
    copy) changes neither the course's list nor raises a duplicate."""
    from servolab import course
    from servolab.course.bank import nb01_servo_and_friction as nb01

    before = [e.id for e in course.exercises()]
    spec = importlib.util.find_spec(nb01.__name__)
    again = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(again)
    assert [e.id for e in again.EXERCISES] == [e.id for e in nb01.EXERCISES]
    assert [e.id for e in course.exercises()] == before


@pytest.mark.parametrize(
    "name",
    ["Rig", "Emulator", "Faults", "VirtualPort", "Sample", "LoopStats", "read_log", "run", "setup"],
)
def test_the_lab_keeps_its_public_names(name):
    from servolab import hardware

    assert name in hardware.__all__ and getattr(hardware, name)
