"""What a summary needs to stand alone: versions, the full scenario, timing.

``servolab simulate --json`` and ``servolab reproduce``'s ``summary.json`` use these, so
that a summary read months later says which code, which dependencies and which settings
made it, and how long the numba compilation (or its cache load) took apart from the run.
The code is named by servolab's version and a hash of its sources (:func:`source_hash`),
in a git checkout and in an installed copy alike, and in a checkout by the commit too.
"""

from __future__ import annotations

import dataclasses
import datetime
import importlib.metadata
import math
import platform
import subprocess
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from servolab._jit import package_sources
from servolab.data.scenario import Scenario

#: The dependencies whose versions can change a result.
DEPENDENCIES = ("numpy", "numba", "scipy", "control", "matplotlib", "pandas")

#: What ``null`` means in a summary (JSON has no infinity, and servolab writes no strings
#: for numbers).
NULL_MEANS = "an infinite value (u_limit: no limit, jump_time: no jump), or not a number"
#: Units of the numbers in a summary (the estimates: those of ``param_names``).
UNITS = {
    "t_final": "s",
    "e1_rms_after_1s": "rad",
    "e1_max_abs_after_1s": "rad",
    "u_max_abs": "V",
    "u_max_abs_after_1s": "V",
    "theta_hat_final": "per param_names: docs/scenarios.md",
    "theta_true_final": "per param_names: docs/scenarios.md",
    "lambda_min_P1_final": "1 (P1 of (14) is dimensionless)",
    "seconds": "s (wall clock)",
    "run_seconds": "s (wall clock)",
    "compile_seconds": "s (wall clock)",
    "settings": "SI, as docs/scenarios.md",
}

#: SI units of the entries of Theta, by parameter name (the RBF weights ``w1``, ``w2``, ...
#: are those of Tl/J: each multiplies a dimensionless Gaussian of the regressor).
PARAM_UNITS = {
    "K2/J": "1/s",
    "Tl/J": "rad/s²",
    "a1/J": "rad/s²",
    "a2/J": "rad/s²",
    "a3/J": "1/s",
    "(K2+a3)/J": "1/s",
    "theta": "rad/(V s²)",
}

_warmed: set[str] = set()
#: servolab's package folder (this module's grandparent): whose files :func:`git_commit`
#: asks git about.
PACKAGE_DIR = Path(__file__).resolve().parents[1]


def param_unit(name: str) -> str:
    """The SI unit of the entry ``name`` of Theta (:data:`PARAM_UNITS`; ``w<i>``: rad/s²)."""
    if name not in PARAM_UNITS and name[:1] == "w" and name[1:].isdigit():
        return PARAM_UNITS["Tl/J"]
    return PARAM_UNITS[name]


def source_hash() -> tuple[str, int]:
    """``servolab._jit.hash_sources`` of this servolab and its number of files,
    computed once per process (the hash that names numba's cache folder, in full).

    To print it::

        python -c "from servolab.reproduction import provenance; print(provenance.source_hash())"
    """
    return package_sources()


def _git(*args: str) -> str:
    return subprocess.run(["git", "-C", str(PACKAGE_DIR), *args], capture_output=True,
                          text=True, timeout=10, check=True).stdout  # fmt: skip


def git_commit() -> tuple[str | None, bool | None]:
    """The checkout's ``HEAD`` and whether servolab's files differ from it.

    (None, None) where servolab's own files are not tracked by a git repository (an
    installed copy, also one in a virtual environment inside some other checkout).
    """
    try:
        if not _git("ls-files", "--", "__init__.py").strip():
            return None, None
        commit = _git("rev-parse", "HEAD").strip() or None
        return commit, bool(_git("status", "--porcelain", "--", ".").strip())
    except (OSError, subprocess.SubprocessError):
        return None, None


def run_info(command: str) -> dict[str, Any]:
    """Who made a summary: ``command``, UTC ``timestamp``, and the code that ran.

    ``version`` is servolab's, ``source_sha256`` the hash of its sources
    (``servolab._jit.hash_sources``, over ``source_files`` files): these name the code
    wherever it runs.
    ``commit`` is the git checkout's ``HEAD`` (with ``dirty`` true when servolab's files
    have uncommitted changes), or None for an installed copy.
    """
    import servolab

    commit, dirty = git_commit()
    digest, files = source_hash()
    now = datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds")
    return {
        "command": command,
        "timestamp": now,
        "version": servolab.__version__,
        "source_sha256": digest,
        "source_files": files,
        "commit": commit,
        "dirty": dirty,
    }


def finite_json(value: Any) -> Any:
    """``value`` with every non-finite float as None (``json.dumps(allow_nan=False)`` safe)."""
    if isinstance(value, dict):
        return {k: finite_json(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [finite_json(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def versions() -> dict[str, str]:
    """servolab's, Python's and the main dependencies' versions."""
    import servolab

    out = {"servolab": servolab.__version__, "python": platform.python_version()}
    for name in DEPENDENCIES:
        try:
            out[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out


def _plain(value: Any) -> Any:
    """A scenario value as JSON: tuples as lists, inf/nan as None (JSON has neither)."""
    if isinstance(value, tuple | list):
        return [_plain(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def scenario_fields(scenario: Scenario) -> dict[str, Any]:
    """Every field of ``scenario`` as JSON-able values (``inf`` as None: :data:`NULL_MEANS`)."""
    return {f.name: _plain(getattr(scenario, f.name)) for f in dataclasses.fields(scenario)}


def overrides(scenario: Scenario) -> dict[str, Any]:
    """The fields that differ from the preset of the same name, with ``base`` naming it."""
    from servolab import scenarios

    base, changed = scenarios.overrides_of(scenario)
    return {"base": base, "fields": {k: _plain(v) for k, v in changed.items()}}


def warm_up(kind: str, run: Callable[[], Any]) -> float:
    """Seconds of a first short call of ``run`` (numba compile or cache load), once per kind.

    The first call of a compiled kernel in a process compiles it, or loads it from numba's
    cache; timing a short run first keeps that out of the run times. Returns 0.0 when
    ``kind`` was warmed up before in this process.
    """
    if kind in _warmed:
        return 0.0
    t0 = time.perf_counter()
    run()
    _warmed.add(kind)
    return time.perf_counter() - t0


def compiled_kind(engine: str, scenario: Scenario) -> str:
    """What a run of ``scenario`` compiles, as a :func:`warm_up` kind.

    Each engine is compiled once for every configuration (its configuration is read
    as the compiled code runs: ``servolab._jit``).
    """
    return engine


def short(scenario: Scenario, samples: int = 10) -> Scenario:
    """``scenario`` cut to a few output samples (for :func:`warm_up`)."""
    return scenario.replace(t_final=min(scenario.t_final, samples * scenario.sample_dt))
