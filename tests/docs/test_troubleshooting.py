"""Every statement of docs/troubleshooting.md: the numba cache (where it lives, that a second
process loads it, clearing and moving it, one compiled fast loop for every configuration,
``loop="own"`` with the same numbers), running without a display, the emulator's ports.

The cache tests run a small kernel (``friction.stribeck``) in fresh processes with their own
home and cache folders, so they neither use nor disturb the user's cache.
"""

from __future__ import annotations

import json
import os
import re
import signal
import socket
import subprocess
import sys
from pathlib import Path

import numba

from servolab import _jit

ROOT = Path(__file__).resolve().parents[2]
PAGE = ROOT / "docs" / "troubleshooting.md"

#: compile (or load) one kernel; report numba's cache folder and this kernel's cache hits
KERNEL_RUN = """
import json, numba, servolab
from servolab.kernels import friction
friction.stribeck(0.1, 0.07, 0.1, 0.05, 0.08, 0.0)
stats = friction.stribeck.stats
print(json.dumps({"dir": numba.config.CACHE_DIR,
                  "hits": sum(stats.cache_hits.values()),
                  "misses": sum(stats.cache_misses.values())}))
"""


def _env(tmp_path: Path, **set_vars: str) -> dict[str, str]:
    """The test's environment with a fresh home folder and no cache settings but ``set_vars``."""
    env = {k: v for k, v in os.environ.items() if k not in ("NUMBA_CACHE_DIR", "XDG_CACHE_HOME")}
    env["HOME"] = str(tmp_path / "home")
    env.pop("NUMBA_DISABLE_JIT", None)
    env.update(set_vars)
    return env


def _kernel_run(
    env: dict[str, str], script: str = KERNEL_RUN, *args: str, timeout: float = 300
) -> dict:
    """Run ``script`` (default :data:`KERNEL_RUN`) in a fresh process; its last line's JSON."""
    proc = subprocess.run(
        [sys.executable, "-c", script, *args], env=env, capture_output=True, text=True,
        timeout=timeout,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


def _cache_files(folder: Path) -> list[Path]:
    return sorted(folder.rglob("*.nbi")) if folder.exists() else []


def test_default_cache_folder_is_named_by_numba_version_and_sources(tmp_path):
    home = tmp_path / "home"
    first = _kernel_run(_env(tmp_path))
    expected = home / ".cache" / "servolab" / f"numba-{numba.__version__}-{_jit.source_hash()}"
    assert Path(first["dir"]) == expected
    assert _cache_files(expected), "the compiled kernel was not written to the cache"
    xdg = _kernel_run(_env(tmp_path, XDG_CACHE_HOME=str(tmp_path / "xdg")))
    assert Path(xdg["dir"]).parent == tmp_path / "xdg" / "servolab"
    assert Path(xdg["dir"]).name == expected.name


def test_the_documented_command_prints_the_cache_folder(tmp_path):
    command = re.search(r'^python -c "(.+)"$', PAGE.read_text(), flags=re.M).group(1)
    env = _env(tmp_path)
    proc = subprocess.run([sys.executable, "-c", command], env=env, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == _kernel_run(env)["dir"]


def test_compiled_once_loaded_by_the_next_process_and_again_after_clearing(tmp_path):
    env = _env(tmp_path)
    first = _kernel_run(env)
    assert first["misses"] >= 1 and first["hits"] == 0  # compiled
    second = _kernel_run(env)
    assert second["hits"] >= 1 and second["misses"] == 0  # loaded from the cache
    subprocess.run(["rm", "-rf", str(tmp_path / "home" / ".cache" / "servolab")], check=True)
    third = _kernel_run(env)
    assert third["misses"] >= 1 and third["hits"] == 0  # cleared: compiled again
    assert _cache_files(Path(third["dir"]))


def test_numba_cache_dir_moves_the_cache_as_it_is(tmp_path):
    moved = tmp_path / "moved"
    env = _env(tmp_path, NUMBA_CACHE_DIR=str(moved))
    run = _kernel_run(env)
    assert Path(run["dir"]) == moved  # no hash folder added
    assert _cache_files(moved)
    assert not (tmp_path / "home" / ".cache" / "servolab").exists()
    assert _kernel_run(env)["hits"] >= 1


PLOT_SCRIPT = """
import matplotlib, matplotlib.pyplot as plt
fig, ax = plt.subplots()
ax.plot([0, 1], [1, 0])
plt.show()  # a window would block here until closed (the run's timeout would end it)
fig.savefig({png!r})
print(matplotlib.get_backend().lower())
"""


def _plot(tmp_path: Path, **env_vars: str | None) -> tuple[str, Path]:
    png = tmp_path / "figure.png"
    env = dict(os.environ)
    for name, value in env_vars.items():
        if value is None:
            env.pop(name, None)
        else:
            env[name] = value
    script = PLOT_SCRIPT.format(png=str(png))
    proc = subprocess.run(
        [sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=60
    )
    assert proc.returncode == 0, proc.stderr
    return proc.stdout.strip(), png


def test_one_fast_loop_serves_the_projection_on_and_off():
    """docs/troubleshooting.md: the fast engine reads the projection as the loop runs. One
    compiled loop serves both settings, and each run obeys its own: sim-b's gradient law
    with theta_min = 2 slides on the bound with the projection and ends well below it
    without."""
    import numpy as np

    import servolab as sl
    from servolab.engines import fast as engine

    on = sl.scenarios.get("sim-b", law="gradient", theta_min=2.0, t_final=0.3)
    off = on.replace(projection=False)
    low = [float(np.min(sl.simulate(sc).theta_hat[:, -1])) for sc in (on, off)]
    assert low[0] == on.theta_min and low[1] < on.theta_min - 1.0, low
    assert len(engine.march.signatures) == 1


def test_one_fast_loop_serves_every_law_and_controller():
    """docs/troubleshooting.md: every law and controller runs on one compiled loop, which
    picks them as it runs, and each run follows its own law and controller: over the
    same 50 ms of sim-a the final estimates or the inputs u differ, by 0.05 or more (DREM's
    two laws alike: neither moves before the regressor is excited; each
    law's agreement with the blocks engine or the independent reference is
    tests/engines/test_engines_agree.py's and tests/engines/test_independent_reference.py's)."""
    import numpy as np

    import servolab as sl
    from servolab.engines import fast as engine
    from servolab.kernels import laws as lk

    base = sl.scenarios.get("sim-a", t_final=0.05)
    laws = [n for n, c in lk.CODES.items() if c in lk.GRADIENT_TYPE_LAWS] + ["composite", "drem"]
    runs = [base.replace(law=n) for n in laws]
    runs.append(base.replace(law="finite-time", controller="adaptive"))
    runs.append(base.replace(controller="pid"))
    ends = [np.concatenate([r.theta_hat[-1], r.u]) for r in map(sl.simulate, runs)]
    gaps = [np.max(np.abs(a - b)) for i, a in enumerate(ends) for b in ends[i + 1 :]]
    assert min(gaps) > 0.05, gaps
    assert len(engine.march.signatures) == 1


def test_a_loop_of_its_own_gives_the_shared_loops_numbers_to_the_bit():
    """docs/troubleshooting.md: ``simulate(sc, loop="own")`` (kept from servolab 0.1) runs
    the one compiled loop too, with the same numbers to the bit; another value, or
    ``loop`` for another engine, is refused in one line before anything compiles."""
    import numpy as np
    import pytest

    import servolab as sl
    from derivations import probes
    from servolab.errors import ScenarioError

    sc = sl.scenarios.get("sim-a", **probes.REDUCED, law="finite-time", t_final=0.2)
    runs = [sl.simulate(sc, loop=loop) for loop in ("shared", "own")]
    for name in ("theta_hat", "P1", "H1", "psi", "s", "u", "qdot"):
        a, b = (getattr(r, name) for r in runs)
        assert a.shape == b.shape and np.array_equal(a, b), name
    assert np.ptp(runs[0].u) > 1.0  # a run that moves: the comparison is not of zeros
    with pytest.raises(ScenarioError, match=r"^loop='both' is not known; choose one of"):
        sl.simulate(sc, loop="both")
    with pytest.raises(ScenarioError, match=r"^engine='blocks' does not take options \['loop'\]"):
        sl.simulate(sc, engine="blocks", loop="own")


def test_reproduce_draws_with_agg_whatever_the_environment_says():
    env = dict(os.environ, MPLBACKEND="TkAgg", DISPLAY=":99")
    code = "import servolab.reproduction.reproduce, matplotlib; print(matplotlib.get_backend())"
    proc = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip().lower() == "agg"


def test_matplotlib_chooses_agg_without_a_display(tmp_path):
    backend, png = _plot(tmp_path, DISPLAY=None, WAYLAND_DISPLAY=None, MPLBACKEND=None)
    assert backend == "agg" and png.stat().st_size > 0


def test_mplbackend_agg_shows_nothing_and_overrides_matplotlibrc(tmp_path):
    rc = tmp_path / "matplotlibrc"
    rc.write_text("backend: TkAgg\n")
    # a display that names nothing: with Agg, nothing tries to reach it
    backend, png = _plot(tmp_path, MPLBACKEND="Agg", MATPLOTLIBRC=str(rc), DISPLAY=":99")
    assert backend == "agg" and png.stat().st_size > 0  # and plt.show() returned


def _emulate(*args: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "servolab.hardware", "emulate", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def test_emulator_port_zero_prints_the_port_and_sigterm_stops_it():
    emu = _emulate("--listen", "127.0.0.1:0")
    try:
        line = emu.stdout.readline()
        found = re.search(
            r"listening on 127\.0\.0\.1:(\d+) .*device URL socket://127\.0\.0\.1:(\d+)", line
        )
        assert found and found.group(1) == found.group(2) and int(found.group(1)) > 0, line
        with socket.create_connection(("127.0.0.1", int(found.group(1))), timeout=5):
            pass  # something listens there
    finally:
        emu.send_signal(signal.SIGTERM)
        out, err = emu.communicate(timeout=30)
    assert emu.returncode == 0, err
    assert re.search(r"stopped after \d+ session\(s\)", out), out


def test_emulator_on_a_port_in_use_exits_2_with_one_line():
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        emu = _emulate("--listen", f"127.0.0.1:{port}")
        out, err = emu.communicate(timeout=120)
    assert emu.returncode == 2
    assert f"servolab emulate: error: cannot listen on 127.0.0.1:{port}" in err
    assert "Address already in use" in err and "Traceback" not in err


def test_emulator_refuses_a_malformed_address():
    emu = _emulate("--listen", "5555")
    _, err = emu.communicate(timeout=60)
    assert emu.returncode == 2
    assert "expected HOST:PORT, e.g. 127.0.0.1:5555" in err and "Traceback" not in err


def test_emulator_pty_prints_a_device_path():
    emu = _emulate("--pty")
    try:
        line = emu.stdout.readline()
        found = re.search(r"device at (\S+) ", line)
        assert found and Path(found.group(1)).exists(), line
    finally:
        emu.send_signal(signal.SIGTERM)
        emu.communicate(timeout=30)
    assert emu.returncode == 0


def test_two_emulated_rigs_at_once_get_their_own_free_ports():
    from servolab import hardware

    with hardware.setup(connected=False) as one, hardware.setup(connected=False) as two:
        ports = {one.emulator.address[1], two.emulator.address[1]}
        assert len(ports) == 2 and 0 not in ports
        assert one.url != two.url
