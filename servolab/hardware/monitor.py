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
        self._offset += len(data)
        data = self._partial + data
        lines = data.split(b"\n")
        self._partial = lines.pop()  # after the last newline: not complete yet
        if self.columns is None and lines:
            self.columns = lines.pop(0).decode("ascii").split(",")
        if not lines or self.columns is None:
            return {}
        cells = [line.decode("ascii").split(",") for line in lines]
        self.rows += len(cells)
        out = {}
        for j, name in enumerate(self.columns):
            out[name] = np.array([float(c[j]) if c[j] else math.nan for c in cells])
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


def main_loop(
    log: str | Path,
    png: str | None = None,
    pid: int | None = None,
    interval: float = 1.0,
    window: float = 10.0,
    until_eof: bool = False,
) -> int:
    """``servolab monitor``: redraw every ``interval`` s until ``pid`` ends, or stdin is
    closed (``until_eof``), or Ctrl-C, SIGTERM; a window stays open after that until
    closed. Returns the exit status."""
    if png is not None:
        import matplotlib

        matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    done = []
    signal.signal(signal.SIGTERM, lambda *a: done.append(True))
    tail, view = LogTail(log), LivePlot(window=window)
    try:
        while True:
            view.add(tail.poll())
            view.draw()
            if png is not None:
                view.fig.savefig(png)
            if done or not _alive(pid) or (until_eof and _stdin_closed()):
                view.add(tail.poll())  # the last rows
                view.draw()
                break
            if png is None:
                plt.pause(interval)
            else:
                until = time.monotonic() + interval
                while not done and time.monotonic() < until:
                    if until_eof and _stdin_closed():
                        break
                    time.sleep(0.02)
    except KeyboardInterrupt:
        pass
    if png is not None:
        view.fig.savefig(png)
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
    a = p.parse_args(argv)
    return main_loop(a.log, a.png, a.pid, a.interval, a.window, a.until_eof)


if __name__ == "__main__":
    sys.exit(main())
