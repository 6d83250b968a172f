"""The reference firmware (``firmware/``): its unit tests, the AVR build, the host plant,
and ``servolab run exp-1`` against the C host device and the AVR binary in simavr.

The protocol conformance of the devices is ``test_device_conformance.py``.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys

import numpy as np
import pytest
from tests.support import firmware_devices
from tests.support.firmware_devices import DEVICE, ENV, ROOT, make, start
from tests.support.hardware_timing import CALM_WATCHDOG_MS

from servolab import scenarios
from servolab.data import layout as model
from servolab.hardware import protocol as pr
from servolab.hardware.emulated_plant import EmulatedPlant

FLASH_BYTES, BOOTLOADER_BYTES, RAM_BYTES = 262144, 8192, 8192


def test_core_unit_tests_pass():
    """``make -C firmware test``: framing, vectors, session, watchdog timing, corruption."""
    out = make("test")
    m = re.search(r"ok: (\d+) checks, 0 failed", out)
    assert m, out[-2000:]
    assert int(m.group(1)) > 9000  # the bit-flip sweep alone is thousands


def test_avr_build_reports_flash_and_ram_within_the_chip():
    out = make("avr")
    m = re.search(r"flash (\d+) of (\d+) bytes \([\d.]+%\), RAM (\d+) of (\d+) bytes", out)
    assert m, out[-2000:]
    flash, flash_total, ram, ram_total = map(int, m.groups())
    assert (flash_total, ram_total) == (FLASH_BYTES, RAM_BYTES)
    assert 1000 < flash < FLASH_BYTES - BOOTLOADER_BYTES
    assert 100 < ram < RAM_BYTES // 4  # the rest is stack, far more than the core needs
    hex_file = ROOT / "firmware" / "build" / "servolab-avr.hex"
    assert hex_file.read_text().startswith(":")


def _plant_args(name: str) -> list[str]:
    """The command line that gives servolab-device the plant of scenario ``name``."""
    sc = scenarios.get(name)
    pk = model.pack(sc)
    code = int(pk.ints[model.I_FRICTION])
    n_fp = {0: 3, 1: 6, 2: 5}[code]
    res = sc.encoder_resolution or 2 * np.pi / 2**20
    return [
        "--plant",
        ",".join(repr(float(v)) for v in pk.pp0),
        "--friction",
        f"{code}:" + ",".join(repr(float(v)) for v in pk.fp0[:n_fp]),
        "--armature",
        str(int(sc.has_armature)),
        "--u-limit",
        repr(float(sc.u_limit)),
        "--counts-per-rev",
        str(round(2 * np.pi / res)),
        "--q0",
        repr(float(sc.q0)),
        "--qdot0",
        repr(float(sc.qdot0)),
    ]


@pytest.mark.parametrize("name", ["exp-1", "exp-2"])
def test_host_plant_is_the_emulators_plant(name):
    """The C plant of the host build steps like ``EmulatedPlant`` (same equations, same
    RK4, no fused multiply-add): the same encoder counts, states within rounding."""
    make("host")
    rng = np.random.default_rng(7)
    volts = np.concatenate([rng.uniform(-12, 12, 150), np.full(100, 3.0), np.zeros(50)])
    r = subprocess.run(
        [str(DEVICE), "--plant-steps", *_plant_args(name)],
        input="".join(f"{float(v)!r}\n" for v in volts),
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 0, r.stderr
    c = np.array([line.split() for line in r.stdout.splitlines()], dtype=float)
    plant = EmulatedPlant(scenarios.get(name))
    py = []
    for v in volts:
        plant.step(float(v), 0.01)
        py.append((plant.x[0], plant.x[1], plant.count()))
    py = np.array(py)
    assert c.shape == py.shape == (300, 3)
    assert np.abs(py[:, 0]).max() > 1.0  # it moved: a real comparison
    np.testing.assert_allclose(c[:, :2], py[:, :2], rtol=1e-12, atol=1e-12)
    assert np.array_equal(c[:, 2], py[:, 2])


@pytest.mark.parametrize(
    "args,named",
    [
        (["--listen", "127.0.0.1"], "--listen"),
        (["--listen", "127.0.0.1:70000"], "--listen"),
        (["--pty", "--rate-hz", "0"], "--rate-hz"),
        (["--pty", "--rate-hz", "nan"], "--rate-hz"),
        (["--pty", "--watchdog-ms", "5"], "--watchdog-ms"),
        (["--pty", "--rate-hz", "100", "--watchdog-ms", "20", "--rate-hz", "40"], "--watchdog-ms"),
        (["--pty", "--seq-start", "-1"], "--seq-start"),
        (["--pty", "--friction", "2:1,2"], "--friction"),
        (["--pty", "--name", "x" * 17], "--name"),
        (["--bogus"], "--bogus"),
        ([], "mode"),
    ],
)
def test_device_bad_arguments_exit_2_with_one_line(args, named):
    make("host")
    r = subprocess.run([str(DEVICE), *args], capture_output=True, text=True, timeout=10)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and named in lines[0], r.stderr
    assert r.stdout == ""


@pytest.mark.parametrize("name", ["c-host", "avr-sim"])
def test_servolab_run_exp1_against_the_firmware(tmp_path, name):
    """``servolab run exp-1`` on the C device and on the AVR binary: a whole loop, logged,
    every sample answered, no bad frame either way."""
    if pr.PROTOCOL_VERSION < 2:  # this branch before issue 13's host
        pytest.skip("servolab's host still speaks protocol 1 (issue 13 not merged)")
    dev = start(name)
    try:
        stats_file, log = tmp_path / "stats.json", tmp_path / "run.csv"
        r = subprocess.run(
            [sys.executable, "-m", "servolab.hardware", "run", "exp-1", "--law", "proposed"]
            + ["--device", dev.url, "--duration", "1", "--watchdog-ms", str(CALM_WATCHDOG_MS)]
            + ["--log", str(log), "--json", str(stats_file), "--quiet"],
            capture_output=True,
            text=True,
            timeout=240,
            env=ENV,
            cwd=ROOT,
        )
    finally:
        report = dev.stop()
    assert r.returncode == 0, r.stdout + r.stderr + report
    stats = json.loads(stats_file.read_text())
    assert stats["samples"] == 101  # 1 s at 100 Hz, from the armed start
    assert stats["duration_s"] == pytest.approx(1.0, abs=0.005)
    assert sum(stats["host_bad_frames"].values()) == 0
    assert sum(stats["device_bad_frames"].values()) == 0
    assert stats["missed_samples"] == 0
    assert stats["late_commands"] <= stats["samples"] // 10  # this machine's stalls
    assert len(log.read_text().splitlines()) >= stats["samples"]
    assert np.isfinite(stats["rms_e1_last_3s"]) and stats["rms_e1_last_3s"] < 0.05
    assert stats["exit_code"] == 0 and stats["compile_s"] > 0


@pytest.mark.parametrize("ci", ["true", None])
def test_a_missing_tool_fails_in_ci_and_skips_elsewhere(monkeypatch, ci):
    real = firmware_devices.shutil.which
    monkeypatch.setattr(
        firmware_devices.shutil, "which", lambda tool: None if tool == "avr-gcc" else real(tool)
    )
    if ci is None:
        monkeypatch.delenv("CI", raising=False)
    else:
        monkeypatch.setenv("CI", ci)
    outcome = pytest.fail.Exception if ci else pytest.skip.Exception
    with pytest.raises(outcome, match="avr-gcc is not installed"):
        firmware_devices.require("avr")
