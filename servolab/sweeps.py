"""``sweep``: many runs in parallel, one table row per run.

By default the runs of the fast engine go to threads of this process, one per core: its
compiled loop releases the GIL while it integrates (``nogil``), so the cores run scenarios
side by side without starting and feeding worker processes (other engines, whose Python
parts hold the GIL longer, go to a process pool). Any ``concurrent.futures.Executor`` or a
``dask.distributed`` client takes the same runs and gives the same rows, so a study can
move to a cluster unchanged. A run that diverges becomes a row that says so.
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Iterable, Sequence
from concurrent.futures import Executor, ProcessPoolExecutor, ThreadPoolExecutor, as_completed
from typing import Any

import numpy as np

from servolab.data.scenario import Scenario
from servolab.errors import SimulationDiverged
from servolab.kernels.excitation import pe_margin

#: Engines whose compiled loop releases the GIL (tested): the default executor uses threads.
THREADED_ENGINES = frozenset({"fast"})
#: Fields never reported as "varying" (they do not describe the study).
_QUIET_FIELDS = {"description"}


def settling_time(
    t: np.ndarray, estimate: np.ndarray, true: np.ndarray, band: float = 0.01
) -> float:
    """First time after which ``estimate`` stays within ``band`` (relative) of ``true``.

    ``true`` may change with time (a parameter jump): the band follows it. Returns
    ``inf`` if the estimate is outside the band at the last sample, ``nan`` if the true
    value is unknown.
    """
    if np.any(np.isnan(true)):
        return math.nan
    outside = np.abs(estimate - true) > band * np.maximum(np.abs(true), 1e-12)
    if not outside.any():
        return float(t[0])
    last = int(np.flatnonzero(outside)[-1])
    return math.inf if last == t.size - 1 else float(t[last + 1])


def run_row(sc: Scenario, engine: str = "fast") -> dict[str, Any]:
    """Simulate ``sc`` and condense it into one row (used by :func:`sweep`)."""
    from servolab.simulation import simulate

    row: dict[str, Any] = {"scenario": sc.name, "law": sc.law, "diverged": False, "error": ""}
    try:
        res = simulate(sc, engine=engine)
    except SimulationDiverged as exc:
        row.update(diverged=True, error=str(exc), diverged_at=exc.time)
        return row
    after = res.t >= min(1.0, res.t[-1])
    e1 = res.e1[after]
    row["e1_rms"] = float(np.sqrt(np.mean(e1 * e1)))
    row["e1_max"] = float(np.max(np.abs(e1)))
    for j, name in enumerate(res.param_names):
        row[f"theta_hat[{name}]"] = float(res.theta_hat[-1, j])
        row[f"theta_true[{name}]"] = float(res.theta_true[-1, j])
        row[f"settle[{name}]"] = settling_time(res.t, res.theta_hat[:, j], res.theta_true[:, j])
    row["pe_margin_final"] = float(pe_margin(res.P1[-1]))
    return row


def varying_fields(scenarios: Sequence[Scenario]) -> list[str]:
    """Names of the Scenario fields whose values differ between ``scenarios``."""
    if not scenarios:
        return []
    names = [f.name for f in dataclasses.fields(Scenario) if f.name not in _QUIET_FIELDS]
    first = scenarios[0]
    return [n for n in names if any(getattr(s, n) != getattr(first, n) for s in scenarios[1:])]


def _is_dask_client(executor: Any) -> bool:
    return type(executor).__module__.startswith("distributed") and hasattr(executor, "gather")


def _progress_bar(total: int, enabled: bool):
    from tqdm.auto import tqdm

    return tqdm(total=total, disable=not enabled or total < 2, desc="sweep", unit="run")


def _local_pool(engine: str, workers: int) -> Executor:
    if engine in THREADED_ENGINES:
        return ThreadPoolExecutor(workers, thread_name_prefix="servolab-sweep")
    return ProcessPoolExecutor(workers)


def sweep(
    scenarios: Iterable[Scenario],
    engine: str = "fast",
    executor: Any = None,
    progress: bool = True,
    max_workers: int | None = None,
):
    """Run every scenario and return a ``pandas.DataFrame`` with one row per run.

    Parameters
    ----------
    scenarios : iterable of Scenario
    engine : {"fast", "blocks"}
    executor : concurrent.futures.Executor or dask.distributed.Client, optional
        Where the runs go. Default: the local cores (``max_workers``, default
        ``os.cpu_count()``): threads for the fast engine (``THREADED_ENGINES``, which
        releases the GIL), a ``ProcessPoolExecutor`` otherwise.
    progress : bool
        Show a progress bar (tqdm) when there is more than one run.

    Returns
    -------
    pandas.DataFrame
        Columns: ``run`` (position in ``scenarios``), the fields that vary between the
        scenarios, ``scenario``, ``law``, ``diverged``, ``error``, ``e1_rms``, ``e1_max``
        (after 1 s), final ``theta_hat[name]`` and ``theta_true[name]``, ``settle[name]``
        (time to stay within 1 %; inf if never), ``pe_margin_final``.
    """
    import pandas as pd

    scs = list(scenarios)
    for i, sc in enumerate(scs):
        if not isinstance(sc, Scenario):
            raise TypeError(f"scenarios[{i}] is a {type(sc).__name__}, not a servolab Scenario")
    rows: list[dict[str, Any] | None] = [None] * len(scs)
    bar = _progress_bar(len(scs), progress)
    try:
        if _is_dask_client(executor):
            futures = executor.map(run_row, scs, [engine] * len(scs), pure=False)
            index = {f.key: i for i, f in enumerate(futures)}
            from distributed import as_completed as dask_completed

            for fut in dask_completed(futures):
                rows[index[fut.key]] = fut.result()
                bar.update()
        else:
            own = executor is None
            pool: Executor = executor or _local_pool(engine, max_workers or os.cpu_count())
            try:
                futures = {pool.submit(run_row, sc, engine): i for i, sc in enumerate(scs)}
                for fut in as_completed(futures):
                    rows[futures[fut]] = fut.result()
                    bar.update()
            finally:
                if own:
                    pool.shutdown()
    finally:
        bar.close()
    varying = varying_fields(scs)
    table = pd.DataFrame(rows)
    for name in reversed(varying):
        values = [getattr(sc, name) for sc in scs]
        table.insert(0, name, values if name not in table else table.pop(name))
    table.insert(0, "run", range(len(scs)))
    return table
