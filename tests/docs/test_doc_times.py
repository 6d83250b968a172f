"""The times the user docs quote come from one benchmark's output (issue 43).

``python benchmarks/doc_times.py --write`` measures them and rewrites the docs' measured
blocks (``<!-- measured: NAME -->`` ... ``<!-- /measured -->``), each with the machine's C
reference time beside it. These tests check that no wall-clock time in those docs sits
outside such a block, that each block is the writer's text of the measurement kept in
``benchmarks/doc_times.json``, and that the writer round-trips a measurement. They measure
nothing.
"""

from __future__ import annotations

import copy
import importlib.util
import json
import re
import shutil
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
_spec = importlib.util.spec_from_file_location("doc_times", ROOT / "benchmarks" / "doc_times.py")
doc_times = importlib.util.module_from_spec(_spec)
sys.modules[_spec.name] = doc_times
_spec.loader.exec_module(doc_times)

#: A time: a number with s, ms, min (a range too), or words such as "a few seconds".
TIME = re.compile(
    r"(?<![\w.=/-])\d+(?:\.\d+)?(?:e-?\d+)?(?:\s?[–-]\s?\d+(?:\.\d+)?)?\s?"
    r"(?:s|ms|min|minutes?|seconds?)\b"
    r"|\b(?:a few|several|under a|half a|a) seconds?\b|\bminutes?\b"
)
#: Times of the simulated model (not of the machine) that the docs may quote anywhere,
#: each in the phrase that shows it is one.
SIMULATED = {
    "docs/quickstart.md": ["after 1 s", "t ≥ 1 s"],
    "README.md": [
        "at 15 s",
        "by t = 2 s",
        "after 0.5 s",
        "at t = 3 s",
        "the step 1e-4 s",
        "at 0.5 s and 1 s",
        "within 50 ms",
        "h = 2e-4 s",
        "the 1 ms hold",
        "max_step 1 ms",
        "At t = 15 s",
    ],
}


def checked_text(file: str) -> str:
    """The part of ``file`` whose times must be measured: the whole quick start; the
    README up to its Development section (whose suite and book times
    ``benchmarks/budget.py`` prints); the troubleshooting page's headings and the block
    under the first one."""
    text = (ROOT / file).read_text()
    if file == "README.md":
        return text[: text.index("\n## Development")]
    if file == "docs/troubleshooting.md":
        block = doc_times.BLOCK.search(text)
        headings = [line for line in text.splitlines() if line.startswith("#")]
        return "\n".join(headings) + "\n" + (block.group(0) if block else "")
    return text


def unmeasured_times(file: str, text: str) -> list[str]:
    """The times in ``text`` outside measured blocks and outside :data:`SIMULATED`."""
    spans = [m.span() for m in doc_times.BLOCK.finditer(text)]
    for phrase in SIMULATED.get(file, []):
        spans += [m.span() for m in re.finditer(re.escape(phrase), text)]
    return [
        f"{file}: {m.group(0)!r} in {text[max(0, m.start() - 50) : m.end() + 20]!r}"
        for m in TIME.finditer(text)
        if not any(a <= m.start() and m.end() <= b for a, b in spans)
    ]


@pytest.mark.parametrize("file", ["docs/quickstart.md", "docs/troubleshooting.md", "README.md"])
def test_every_time_the_docs_quote_is_measured(file):
    text = checked_text(file)
    assert not unmeasured_times(file, text)
    blocks = list(doc_times.BLOCK.finditer(text))
    assert blocks, f"{file} has no measured block"
    for block in blocks:
        name, body = block.group(2), " ".join(block.group(3).split())
        assert doc_times.BLOCKS[name][0] == file, name
        assert "benchmarks/doc_times.py" in body and "C reference" in body, name
        assert TIME.search(body), name


def test_the_checker_finds_an_unmeasured_time():
    text = "Compiles in 6–8 s each; a run takes under a second; after 1 s the error is small."
    found = unmeasured_times("docs/quickstart.md", text)
    assert [f.split("'")[1] for f in found] == ["6–8 s", "under a second"]


def test_the_blocks_are_the_kept_measurement():
    """Each block is the writer's text of benchmarks/doc_times.json (not edited by hand)."""
    values = json.loads((ROOT / "benchmarks" / "doc_times.json").read_text())
    for file in {f for f, _ in doc_times.BLOCKS.values()}:
        text = (ROOT / file).read_text()
        assert doc_times.rewrite(text, values) == text, f"{file}: run doc_times.py --write"


def test_the_writer_round_trips_a_measurement(tmp_path):
    values = json.loads((ROOT / "benchmarks" / "doc_times.json").read_text())
    fake = copy.deepcopy(values)
    fake |= {"compile": 123.4, "warm": [7.77, 8.88], "c_reference": [0.0999, 0.1111]}
    for file in {f for f, _ in doc_times.BLOCKS.values()}:
        (tmp_path / file).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(ROOT / file, tmp_path / file)
    before = {f: (tmp_path / f).read_text() for f, _ in doc_times.BLOCKS.values()}
    changed = doc_times.write(fake, root=tmp_path)
    assert sorted(changed) == sorted(before)
    for file, old in before.items():
        new = (tmp_path / file).read_text()
        outside = doc_times.BLOCK.sub("", new)
        assert outside == doc_times.BLOCK.sub("", old), file  # nothing else changed
        body = " ".join(" ".join(m.group(3).split()) for m in doc_times.BLOCK.finditer(new))
        assert "123.4 s" in body and "7.77-8.88 s" in body and "0.100-0.111 s" in body, file
    assert doc_times.write(fake, root=tmp_path) == []  # the same measurement: no change
    doc_times.write(values, root=tmp_path)  # and back
    assert {f: (tmp_path / f).read_text() for f in before} == {
        f: (ROOT / f).read_text() for f in before
    }
