"""The live view of a run: a plot of q, q_ref, e1 and u that follows the run log.

The runner writes its CSV log one flushed row a sample; the view only *reads* that file
(TCLab's ``Historian``/``Plotter`` idea, with the log as the historian), so the run loop
never waits for drawing: ``servolab run --plot`` draws in a separate process
(``servolab monitor LOG``), a notebook draws from its own cell while the run goes on in
a thread (``notebooks/08_turntable_lab.ipynb``).

* :class:`LogTail` reads the rows appended since its last call (a row still being
  written is kept for the next call);
* :class:`LivePlot` holds the figure and redraws it from everything read so far.
"""

from __future__ import annotations

import math
import os
import select
import signal
import sys
import time
from pathlib import Path

import numpy as np

#: The signals drawn, by log column.
PLOTTED = ("q", "q_ref", "e1", "u", "u_applied")
#: The first columns of a run log (``servolab.hardware.run_log.LOG_COLUMNS``).
LOG_START = ("t", "seq")
#: Without ``--pid`` (or ``--until-eof``) the monitor stops when the log has not grown
#: for this long [s] (and gives up on a log that does not appear within it).
DEFAULT_IDLE_S = 10.0
#: The monitor runs at this niceness (below the run).
MONITOR_NICE = 5
#: Exit status of a bad input (a folder, not a run log, a missing log, a dead ``--pid``).
EXIT_USAGE = 2


class LogError(ValueError):
    """The file is not a servolab run log (one line saying why)."""


class LogTail:
    """New complete rows of a growing run log, as float arrays by column.

    Parameters
    ----------
    path : path
        The CSV log (it may not exist yet: nothing is read until it does).
    """

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.columns: list[str] | None = None
        self._offset = 0
        self._partial = b""
        self.rows = 0

    def poll(self) -> dict[str, np.ndarray]:
        """The rows appended since the last call (``{}`` if none), by column; an empty
        cell (a sample not answered) is NaN here, for drawing only."""
        try:
            with open(self.path, "rb") as fh:
                fh.seek(self._offset)
                data = fh.read()
        except FileNotFoundError:
            return {}
        except IsADirectoryError:
            raise LogError(f"log {str(self.path)!r} is a directory; give the CSV file") from None
        self._offset += len(data)
        data = self._partial + data
        lines = data.split(b"\n")
        self._partial = lines.pop()  # after the last newline: not complete yet
        if self.columns is None and (lines or len(self._partial) > 4096):
            head = lines.pop(0) if lines else self._partial
            try:
                columns = head.decode("ascii").split(",")
            except UnicodeDecodeError:
                columns = []
            if tuple(columns[: len(LOG_START)]) != LOG_START:
                raise LogError(
                    f"{str(self.path)!r} is not a servolab run log (its first line does not "
                    f"start with {','.join(LOG_START)}: give the CSV of servolab run --log)"
                )
            self.columns = columns
        if not lines or self.columns is None:
            return {}
        try:
            cells = [line.decode("ascii").split(",") for line in lines]
            out = {}
            for j, name in enumerate(self.columns):
                out[name] = np.array([float(c[j]) if c[j] else math.nan for c in cells])
        except (UnicodeDecodeError, ValueError, IndexError) as exc:
            raise LogError(f"{str(self.path)!r}: a row is not a run log's row ({exc})") from None
        self.rows += len(cells)
        return out


class LivePlot:
    """A figure of q and q_ref, e1, and u (and the applied u) over device time.

    Parameters
    ----------
    window : float
        Seconds shown (the latest ones); ``math.inf``: the whole run.
    fig : matplotlib Figure, optional
        Draw into this one (three axes are added) instead of a new figure.
    """

    def __init__(self, window: float = 10.0, fig=None):
        import matplotlib.pyplot as plt

        self.window = float(window)
        if fig is None:
            fig = plt.figure(figsize=(8, 5.5))
        self.fig = fig
        axes = fig.subplots(3, 1, sharex=True)
        self.axes = axes
        self.data: dict[str, list[np.ndarray]] = {k: [] for k in ("t", *PLOTTED)}
        self.lines = {
            "q": axes[0].plot([], [], lw=1.0, label="q (measured)")[0],
            "q_ref": axes[0].plot([], [], "--", lw=1.0, label="q_ref")[0],
            "e1": axes[1].plot([], [], lw=0.8, color="C3", label="e1")[0],
            "u": axes[2].plot([], [], lw=0.8, label="u (commanded)")[0],
            "u_applied": axes[2].plot([], [], lw=0.8, alpha=0.7, label="u applied")[0],
        }
        for ax, ylabel in zip(axes, ("angle [rad]", "$e_1$ [rad]", "voltage [V]"), strict=True):
            ax.set_ylabel(ylabel)
            ax.legend(loc="upper left", fontsize=8)
            ax.grid(True, alpha=0.3)
        axes[-1].set_xlabel("device time t [s]")
        self.title = axes[0].set_title("waiting for the first armed sample ...")
        fig.tight_layout()

    def add(self, rows: dict[str, np.ndarray]) -> int:
        """Append rows from :meth:`LogTail.poll`; returns how many."""
        if not rows:
            return 0
        t = rows.get("t")
        if t is None:  # a log whose index column was renamed: nothing to draw against
            return 0
        self.data["t"].append(t)
        for k in PLOTTED:
            self.data[k].append(rows.get(k, np.full(t.size, math.nan)))
        return int(t.size)

    def draw(self) -> None:
        """Update the lines and the limits from everything added."""
        if not self.data["t"]:
            return
        t = np.concatenate(self.data["t"])
        keep = t >= t[-1] - self.window
        for k, line in self.lines.items():
            line.set_data(t[keep], np.concatenate(self.data[k])[keep])
        for ax in self.axes:
            ax.relim()
            ax.autoscale_view()
        e1 = np.concatenate(self.data["e1"])[keep]
        self.title.set_text(
            f"t = {t[-1]:.2f} s, {t.size} samples; |e1| max {np.nanmax(np.abs(e1)):.3g} rad "
            f"over the last {min(self.window, t[-1]):.3g} s"
        )
        self.fig.canvas.draw_idle()


def _alive(pid: int | None) -> bool:
    if pid is None:
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _stdin_closed() -> bool:
    """The writer of our stdin (``servolab run --plot``) closed it: the run is over."""
    try:
        ready, _, _ = select.select([sys.stdin], [], [], 0)
        return bool(ready) and not os.read(sys.stdin.fileno(), 4096)
    except (OSError, ValueError):
        return True


def yield_cpu() -> None:
    """Put this process on the last CPU at the largest niceness, so that drawing at any
    rate does not take the CPU from the run. On our 2-vCPU virtual machine a busy loop
    sharing the run's CPUs made 10 of 201 commands of a 100 Hz run late even at
    ``SCHED_IDLE`` (0 without it), and ``SCHED_IDLE`` starved the drawing on a loaded
    machine; on another CPU than the run's: 0. Pin the run away from it (``taskset -c
    0 servolab run ...``, ``docs/lab.md``)."""
    cpus = os.cpu_count() or 1
    try:
        if cpus >= 2:
            os.sched_setaffinity(0, {cpus - 1})
    except (AttributeError, OSError):
        pass
    try:
        os.nice(MONITOR_NICE)
    except OSError:
        pass


def save_png(fig, png: str | Path) -> None:
    """Write the figure to ``png`` atomically: a temporary file in the same folder, then
    ``os.replace`` (a reader never sees a half-written or empty file)."""
    png = Path(png)
    tmp = png.with_name(f".{png.stem}.{os.getpid()}.tmp.png")
    try:
        fig.savefig(tmp)
        os.replace(tmp, png)
    finally:
        tmp.unlink(missing_ok=True)


def check_inputs(log: str | Path, png: str | None, pid: int | None) -> str | None:
    """The one-line reason the monitor cannot start (None: it can)."""
    path = Path(log)
    if path.is_dir():
        return f"log {str(log)!r} is a directory; give the CSV file of servolab run --log"
    if path.exists():
        try:
            with open(path, "rb") as fh:
                head = fh.read(len(",".join(LOG_START)) + 1)
            start = (",".join(LOG_START) + ",").encode()
            if head and not (head.startswith(start) or start.startswith(head)):
                raise LogError(
                    f"{str(log)!r} is not a servolab run log (its first line does not start "
                    f"with {','.join(LOG_START)}: give the CSV of servolab run --log)"
                )
            LogTail(path).poll()
        except LogError as exc:
            return str(exc)
        except OSError as exc:
            return f"cannot read {str(log)!r}: {exc.strerror}"
    if png is not None:
        where = Path(png).parent if str(Path(png).parent) else Path(".")
        if not str(png).endswith(".png") or Path(png).is_dir():
            return f"--png {png!r}: a .png file"
        if not where.is_dir():
            return f"--png {png!r}: folder {str(where)!r} does not exist"
    if pid is not None and not _alive(pid):
        return f"--pid {pid}: no such process (is the run still going?)"
    return None


def main_loop(
    log: str | Path,
    png: str | None = None,
    pid: int | None = None,
    interval: float = 1.0,
    window: float = 10.0,
    until_eof: bool = False,
    idle: float = DEFAULT_IDLE_S,
) -> int:
    """``servolab monitor``: redraw every ``interval`` s (plus the drawing time) until
    ``pid`` ends, or stdin is closed (``until_eof``), or (with neither) the log has not
    grown for ``idle`` s, or Ctrl-C, SIGTERM; a window stays open after that until
    closed. A bad input (:func:`check_inputs`, a log that never appears, a file that is
    not a run log) is one line on stderr and exit 2. Returns the exit status."""
    problem = check_inputs(log, png, pid)
    if problem is not None:
        print(f"servolab monitor: error: {problem}", file=sys.stderr)
        return EXIT_USAGE
    yield_cpu()
    if png is not None:
        import matplotlib

        matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    done = []
    signal.signal(signal.SIGTERM, lambda *a: done.append(True))
    tail, view = LogTail(log), LivePlot(window=window)
    watched = pid is not None or until_eof  # else: the log's growth says when to stop
    grew = time.monotonic()
    size = -1
    code = 0
    try:
        while True:
            if view.add(tail.poll()):
                grew = time.monotonic()
            view.draw()
            if png is not None:
                save_png(view.fig, png)
            over = done or not _alive(pid) or (until_eof and _stdin_closed())
            if not watched and time.monotonic() - grew > idle:
                over = True
                if tail.columns is None:  # it never became a log
                    print(
                        f"servolab monitor: error: no run log at {str(log)!r} within "
                        f"{idle:g} s (give --pid of the run, or start the run first)",
                        file=sys.stderr,
                    )
                    code = EXIT_USAGE
            if over:
                view.add(tail.poll())  # the last rows
                view.draw()
                if tail.columns is None and code == 0 and pid is not None:
                    print(
                        f"servolab monitor: error: no run log at {str(log)!r}, and process "
                        f"{pid} has ended",
                        file=sys.stderr,
                    )
                    code = EXIT_USAGE
                break
            new_size = Path(log).stat().st_size if Path(log).exists() else -1
            if new_size != size:
                size, grew = new_size, time.monotonic()
            if png is None:
                plt.pause(interval)
            else:
                until = time.monotonic() + interval
                while not done and time.monotonic() < until:
                    if until_eof and _stdin_closed():
                        break
                    time.sleep(0.02)
    except LogError as exc:
        print(f"servolab monitor: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        pass
    if code:
        return code
    if png is not None:
        save_png(view.fig, png)
    else:
        plt.show()
    return 0


def main(argv: list[str] | None = None) -> int:
    """Run as a script (``python .../monitor.py LOG ...``, what ``servolab run --plot``
    starts): only numpy and matplotlib are imported, not servolab's compiled kernels."""
    import argparse

    p = argparse.ArgumentParser(prog="servolab monitor")
    p.add_argument("log")
    p.add_argument("--png")
    p.add_argument("--pid", type=int)
    p.add_argument("--interval", type=float, default=1.0)
    p.add_argument("--window", type=float, default=10.0)
    p.add_argument("--until-eof", action="store_true")
    p.add_argument("--idle", type=float, default=DEFAULT_IDLE_S)
    a = p.parse_args(argv)
    return main_loop(a.log, a.png, a.pid, a.interval, a.window, a.until_eof, a.idle)


if __name__ == "__main__":
    sys.exit(main())
