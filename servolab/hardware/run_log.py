"""The CSV log of a run on the rig: one row a sample, flushed per row.

:class:`RunLog` writes it (so a Ctrl-C, a crash or a dead link loses nothing that
happened before it), :func:`read_log` reads it into pandas. The columns are
:data:`LOG_COLUMNS`, then ``theta_hat[<name>]`` per estimated parameter.
"""

from __future__ import annotations

from pathlib import Path

#: Fixed leading columns of the run log (then ``theta_hat[<name>]`` per parameter).
LOG_COLUMNS = (
    "t",
    "seq",
    "device_time",
    "time_us",
    "q",
    "qdot",
    "q_ref",
    "e1",
    "e2",
    "s",
    "u",
    "u_applied",
    "cmd_seq",
    "late",
    "latency_ms",
    "flags",
    "answered",
)
#: Log columns that hold integers (written and read as integers; ``cmd_seq`` is empty
#: when no command was applied, ``u`` and ``latency_ms`` when the sample was not answered).
INT_COLUMNS = ("seq", "time_us", "cmd_seq", "late", "flags", "answered")


def _fmt(v: float | int | None) -> str:
    if v is None:
        return ""
    if isinstance(v, int):
        return str(v)
    return f"{v:.9g}"


class RunLog:
    """The CSV log of a run: a header, then one row a sample, flushed per row.

    Parameters
    ----------
    path : path
        The file (checked by :func:`servolab.hardware.arg_checks.log_path`).
    param_names : list of str
        Names of the estimates (``theta_hat[<name>]`` columns).
    """

    def __init__(self, path: str | Path, param_names: list[str]):
        self.path = Path(path)
        self._fh = open(self.path, "w", buffering=1, encoding="ascii")  # noqa: SIM115
        self._fh.write(",".join(LOG_COLUMNS + tuple(f"theta_hat[{n}]" for n in param_names)))
        self._fh.write("\n")
        self._fh.flush()

    def write(self, row: tuple, theta_hat) -> None:
        """One sample: ``row`` in ``LOG_COLUMNS`` order (ints for ``INT_COLUMNS``)."""
        self._fh.write(",".join(map(_fmt, row)) + "," + ",".join(map(_fmt, theta_hat)) + "\n")
        self._fh.flush()

    def close(self) -> None:
        """Close the file (safe to call twice)."""
        self._fh.close()


def read_log(path: str | Path):
    """A run log as a ``pandas.DataFrame`` indexed by ``t`` (integer columns as integers;
    ``cmd_seq`` is a nullable integer, empty where no command was applied)."""
    import pandas as pd

    frame = pd.read_csv(path, index_col="t", dtype={c: "Int64" for c in INT_COLUMNS})
    for c in INT_COLUMNS:
        if c in frame and not frame[c].isna().any():
            frame[c] = frame[c].astype("int64")
    return frame
