"""sweep: one row per run, divergence as a row, any executor (pool, threads, dask)."""

from __future__ import annotations

import math
from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor

import numpy as np
import pandas as pd
import pytest

import servolab as sl
from servolab.sweeps import _local_pool, settling_time, varying_fields


def _study():
    base = dict(t_final=1.5)
    return [
        sl.scenarios.get("sim-a", law="proposed", kappa=10.0, **base),
        sl.scenarios.get("sim-a", law="proposed", kappa=5.0, **base),
        sl.scenarios.get("sim-a", law="gradient", kappa=10.0, **base),
        # (27) as printed without projection: diverges, must become a row
        sl.scenarios.get("sim-a", law="sigma", sigma_target="zero", projection=False, **base),
    ]


def _check_table(table, scs):
    assert list(table["run"]) == list(range(len(scs)))
    assert {"law", "kappa", "sigma_target", "projection"} <= set(table.columns)
    assert "t_final" not in table.columns  # the same in every run
    assert list(table["diverged"]) == [False, False, False, True]
    assert "diverged at t =" in table.loc[3, "error"]
    assert table.loc[0, "theta_hat[theta]"] == pytest.approx(10.0, rel=5e-3)
    assert table.loc[2, "theta_hat[theta]"] < 9.0  # gradient
    assert table.loc[0, "settle[theta]"] < 0.1
    assert np.isnan(table.loc[3, "e1_rms"])


def test_default_threads_give_the_rows_of_a_process_pool():
    """The default local path (threads over the GIL-free engine) == worker processes."""
    scs = _study()
    with ProcessPoolExecutor(2) as pool:
        processes = sl.sweep(scs, executor=pool, progress=False)
    default = sl.sweep(scs, progress=False)
    _check_table(processes, scs)
    _check_table(default, scs)
    pd.testing.assert_frame_equal(default, processes)


def test_default_local_executor_follows_the_engine():
    assert isinstance(_local_pool("fast", 2), ThreadPoolExecutor)
    assert isinstance(_local_pool("blocks", 2), ProcessPoolExecutor)  # holds the GIL


def test_a_users_thread_executor_gives_the_same_rows():
    scs = _study()[:2]
    with ThreadPoolExecutor(2) as pool:
        threads = sl.sweep(scs, executor=pool, progress=False)
    pd.testing.assert_frame_equal(threads, sl.sweep(scs, executor=None, progress=False))


@pytest.mark.slow
def test_sweep_on_a_local_dask_cluster():
    distributed = pytest.importorskip("distributed")
    scs = _study()
    with (
        distributed.LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
        ) as cluster,
        distributed.Client(cluster) as client,
    ):
        table = sl.sweep(scs, executor=client, progress=False)
    _check_table(table, scs)


def test_sweep_refuses_non_scenarios():
    with pytest.raises(TypeError, match=r"scenarios\[1\]"):
        sl.sweep([sl.scenarios.get("sim-a"), "sim-b"], progress=False)


def test_settling_time_and_varying_fields():
    t = np.linspace(0, 1, 11)
    est = np.array([0, 5, 9, 9.95, 10, 10, 10, 10, 10, 10, 10.0])
    assert settling_time(t, est, np.full(11, 10.0)) == pytest.approx(0.3)
    assert settling_time(t, est, np.full(11, 20.0)) == math.inf
    assert math.isnan(settling_time(t, est, np.full(11, np.nan)))
    a, b = sl.scenarios.get("sim-a"), sl.scenarios.get("sim-a", k1=20.0)
    assert varying_fields([a, b]) == ["k1"]
