"""Which code made a summary (issue 43): version and a hash of the sources, in a checkout and
in an installed copy (``pip install .``), where there is no git commit to name."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import servolab as sl
from servolab import _jit
from servolab.reproduction import provenance

ROOT = Path(__file__).resolve().parents[2]
RUN_INFO = (
    "import json, servolab; from servolab.reproduction import provenance; "
    "print(json.dumps(provenance.run_info('x') | {'file': servolab.__file__}))"
)


def _run_info(site: Path, cwd: Path) -> dict:
    env = {k: v for k, v in os.environ.items() if not k.startswith("GIT_")}
    env["PYTHONPATH"] = str(site)
    proc = subprocess.run(
        [sys.executable, "-c", RUN_INFO], cwd=cwd, env=env, capture_output=True, text=True
    )
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout)


def test_the_hash_covers_every_source_file_and_changes_with_one(tmp_path):
    digest, files = provenance.source_hash()
    assert len(digest) == 64 and files == len(list((ROOT / "servolab").rglob("*.py")))
    copy = tmp_path / "servolab"
    shutil.copytree(ROOT / "servolab", copy, ignore=shutil.ignore_patterns("__pycache__"))
    assert _jit.hash_sources(copy) == (digest, files)  # the files, not where they are
    (copy / "errors.py").write_text((copy / "errors.py").read_text() + "# edited\n")
    assert _jit.hash_sources(copy)[0] != digest


def test_a_checkout_names_its_commit_and_its_sources():
    info = provenance.run_info("servolab simulate sim-a")
    assert info["version"] == sl.__version__
    assert (info["source_sha256"], info["source_files"]) == provenance.source_hash()
    if shutil.which("git") is None:
        pytest.skip("no git: the checkout's commit cannot be read")
    assert len(info["commit"]) == 40 and isinstance(info["dirty"], bool)


def test_an_edit_anywhere_in_the_package_makes_the_checkout_dirty(tmp_path):
    """``dirty`` covers every file of servolab, not only provenance's own folder
    (servolab/reproduction/ since issue 44): an edit of the fast engine counts."""
    if shutil.which("git") is None:
        pytest.skip("no git: the checkout's commit cannot be read")
    shutil.copytree(ROOT / "servolab", tmp_path / "servolab",
                    ignore=shutil.ignore_patterns("__pycache__", "released"))  # fmt: skip
    git = ["git", "-C", str(tmp_path), "-c", "user.name=t", "-c", "user.email=t@t"]
    subprocess.run([*git, "init", "-q"], check=True)
    subprocess.run([*git, "add", "servolab"], check=True)
    subprocess.run([*git, "commit", "-q", "-m", "copy"], check=True)
    engine = tmp_path / "servolab" / "engines" / "fast.py"
    engine.write_text(engine.read_text() + "# edited\n")
    env = {k: v for k, v in os.environ.items() if not k.startswith("GIT_")}
    env["PYTHONPATH"] = str(tmp_path)
    code = "from servolab.reproduction import provenance; print(provenance.git_commit()[1])"
    proc = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=120)  # fmt: skip
    assert proc.stdout.strip() == "True", proc.stdout + proc.stderr


def test_an_installed_copy_names_its_sources_and_no_commit(tmp_path):
    """``pip install`` into a folder inside an unrelated git repository (a virtual
    environment inside some checkout): no commit, and the checkout's version and hash."""
    src = tmp_path / "src"
    src.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(ROOT / name, src / name)
    for name in ("servolab", "derivations"):
        shutil.copytree(ROOT / name, src / name, ignore=shutil.ignore_patterns("__pycache__"))
    repo = tmp_path / "other-checkout"
    site = repo / "site-packages"
    if shutil.which("git"):
        git = ["git", "-C", str(repo), "-c", "user.name=t", "-c", "user.email=t@t"]
        repo.mkdir()
        subprocess.run([*git, "init", "-q"], check=True)
        (repo / "notes.txt").write_text("not servolab\n")
        subprocess.run([*git, "add", "notes.txt"], check=True)
        subprocess.run([*git, "commit", "-q", "-m", "other"], check=True)
    pip = [sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--no-compile"]
    proc = subprocess.run(
        [*pip, "--target", str(site), str(src)], capture_output=True, text=True, timeout=300
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    info = _run_info(site, cwd=tmp_path)
    assert Path(info["file"]).is_relative_to(site), info["file"]
    assert info["commit"] is None and info["dirty"] is None, info
    assert info["version"] == sl.__version__
    assert (info["source_sha256"], info["source_files"]) == provenance.source_hash()
    init = site / "servolab" / "errors.py"
    init.write_text(init.read_text() + "# edited after the install\n")
    assert _run_info(site, cwd=tmp_path)["source_sha256"] != info["source_sha256"]
    # derivations/ is installed as servolab_derivations, no top-level derivations package
    # (docs/derivations.md: python -m servolab_derivations from an install)
    assert not (site / "derivations").exists()
    env = {**os.environ, "PYTHONPATH": str(site)}
    proc = subprocess.run(
        [sys.executable, "-m", "servolab_derivations", "--help"],
        cwd=tmp_path, env=env, capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert proc.returncode == 0 and "usage: python -m servolab_derivations" in proc.stdout, (
        proc.stdout + proc.stderr
    )
