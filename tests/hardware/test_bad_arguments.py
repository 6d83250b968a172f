"""Every bad argument of ``servolab run`` and ``servolab emulate`` (issue 13): exit 2, one
line naming the value and what is allowed, before anything connects."""

from __future__ import annotations

import math
import socket
import subprocess
import sys

import pytest

from servolab import cli
from servolab.hardware import arg_checks as checks
from servolab.hardware import commands, run


@pytest.fixture
def listener():
    """A TCP port that notes whether anybody connected to it."""
    ls = socket.socket()
    ls.bind(("127.0.0.1", 0))
    ls.listen(1)
    ls.setblocking(False)
    yield f"socket://127.0.0.1:{ls.getsockname()[1]}", ls
    ls.close()


def _nobody_connected(ls: socket.socket) -> bool:
    try:
        ls.accept()[0].close()
    except BlockingIOError:
        return True
    return False


RUN_CASES = [
    (["--duration", "0"], "duration='0'", "> 0"),
    (["--duration", "-1"], "duration='-1'", "> 0"),
    (["--duration", "nan"], "duration='nan'", "> 0"),
    (["--duration", "soon"], "duration='soon'", "not a number"),
    (["--watchdog-ms", "-5"], "watchdog_ms='-5'", "20..10000"),
    (["--watchdog-ms", "70000"], "watchdog_ms='70000'", "20..10000"),
    (["--watchdog-ms", "0"], "watchdog_ms='0'", "20..10000"),
    (["--watchdog-ms", "2.5"], "watchdog_ms='2.5'", "20..10000"),
    # issue 41: over the cap unless --allow-long-watchdog, the risk named
    (["--watchdog-ms", "5000"], "watchdog_ms=5000", "--allow-long-watchdog"),
    (["--watchdog-ms", "1001"], "last command for the whole watchdog time", "at most 1000"),
    (["--baud", "12"], "baud='12'", "300..4000000"),
    (["--boot-wait", "-1"], "boot_wait='-1'", "0..60"),
    (["--log", "/nonexistent/dir/x.csv"], "/nonexistent/dir", "does not exist"),
    (["--log", "/tmp"], "'/tmp' is a directory", "file name"),
    (["--law", "nosuch"], "law='nosuch'", "pid"),
    (["--link-timeout", "0"], "link_timeout='0'", "> 0"),
    (["--link-timeout", "1e-9"], "link_timeout='1e-9'", "0.002..3600"),  # issue 23
    (["--max-e1", "0"], "max_e1='0'", "> 0"),
    (["--max-saturated", "1.5"], "max_saturated='1.5'", "(0, 1]"),
    (["--plot"], "--plot", "--log"),
]


@pytest.mark.parametrize("extra, named, allowed", RUN_CASES)
def test_bad_run_arguments(extra, named, allowed, listener, capsys):
    url, ls = listener
    argv = ["run", "exp-1", "--device", url, "--duration", "1", "--quiet", *extra]
    assert _exit_code(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert named in err[0] and allowed in err[0], err[0]
    assert _nobody_connected(ls)


def _exit_code(argv: list[str]) -> int:
    """``servolab ARGV`` in-process (the console script's parser, with ours registered)."""
    try:
        return cli.main(argv)
    except SystemExit as exc:
        return int(exc.code)


def test_a_socket_url_without_a_port(capsys):
    assert _exit_code(["run", "exp-1", "--device", "socket://127.0.0.1", "--quiet"]) == 2
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert "socket://127.0.0.1" in line and "port in 1..65535" in line


def test_the_law_list_is_one_and_has_pid(capsys):
    assert "pid" in commands.LAWS and set(commands.LAWS) >= {"proposed", "sigma", "gradient"}
    assert _exit_code(["run", "exp-1", "--device", "x", "--law", "nosuch"]) == 2
    line = capsys.readouterr().err
    assert all(law in line for law in commands.LAWS)
    assert checks.law("pid") == "pid"


@pytest.mark.parametrize(
    "extra, named, allowed",
    [
        (["--rate-hz", "0"], "rate_hz='0'", "1..1000"),
        (["--rate-hz", "5000"], "rate_hz='5000'", "1..1000"),
        (["--watchdog-ms", "5"], "watchdog_ms='5'", "20..10000"),
        (["--seq-start", "-1"], "seq_start='-1'", "4294967295"),
        (["--seq-start", "4294967296"], "seq_start='4294967296'", "4294967295"),
        (["--scenario", "nosuch"], "'nosuch'", "exp-1"),
        (["--rate-hz", "1", "--watchdog-ms", "50"], "watchdog_ms=50", "2000..10000"),
        # two periods of 33.333 ms rounded up (issue 23, defect 3)
        (["--rate-hz", "30", "--watchdog-ms", "66"], "watchdog_ms=66", "67..10000"),
    ],
)
def test_bad_emulate_arguments(extra, named, allowed, capsys):
    assert _exit_code(["emulate", "--listen", "127.0.0.1:0", *extra]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert named in err[0] and allowed in err[0], err[0]


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"duration": 0}, "duration=0"),
        ({"duration": math.inf}, "duration=inf"),
        ({"watchdog_ms": 70000}, "watchdog_ms=70000"),
        ({"log": "/nonexistent/x.csv"}, "does not exist"),
        ({"link_timeout": -1}, "link_timeout=-1"),
    ],
)
def test_the_api_raises_the_same_one_line_errors(kwargs, match, listener):
    url, ls = listener
    with pytest.raises(ValueError, match=match):
        run("exp-1", "pid", url, **{"duration": 1.0, **kwargs})
    with pytest.raises(ValueError, match="law='nosuch'.*pid"):
        run("exp-1", "nosuch", url, 1.0)
    assert _nobody_connected(ls)


def test_from_a_shell_no_traceback():
    proc = subprocess.run(
        [sys.executable, "-m", "servolab.hardware", "run", "exp-1", "--device", "x"]
        + ["--duration", "-1"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2
    assert proc.stderr.strip() == (
        "servolab run: error: argument --duration: duration='-1': seconds, a finite number > 0"
    )


def test_a_url_pyserial_does_not_open_is_a_bad_argument(capsys):
    """``--device http://...`` exited 5 after compiling (issue 23, defect 6)."""
    assert _exit_code(["run", "exp-1", "--device", "http://127.0.0.1:80", "--quiet"]) == 2
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert "http://" in line and "socket://" in line and "/dev/ttyUSB0" in line


def test_a_taken_port_is_one_line_and_exit_2(listener, capsys):
    url, _ = listener
    port = url.rsplit(":", 1)[1]
    assert _exit_code(["emulate", "--listen", f"127.0.0.1:{port}"]) == 2
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert f"cannot listen on 127.0.0.1:{port}" in line


def test_a_closed_port_is_one_clear_error_and_no_statistics(capsys):
    """Nothing listening: exit 5 with one line, no statistics block of NaNs (it used to
    print one, and the error twice)."""
    ls = socket.socket()
    ls.bind(("127.0.0.1", 0))
    port = ls.getsockname()[1]
    ls.close()
    argv = ["run", "exp-1", "--law", "pid", "--device", f"socket://127.0.0.1:{port}"]
    assert _exit_code([*argv, "--quiet"]) == commands.EXIT_DEVICE
    out, err = capsys.readouterr()
    assert "nan" not in out and "samples" not in out
    (line,) = err.strip().splitlines()
    assert "cannot open" in line and "exit 5" in line
