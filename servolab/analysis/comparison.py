"""Figures of merit for comparing adaptive laws on sim-a and sim-b.

Used by ``benchmarks/compare_laws.py`` (which writes ``docs/law_comparison.md``). The
K2/J and a3/J columns of the section V regressor are the same signal, so only their
sum is identifiable: it is scored as one parameter ``(K2+a3)/J``.
"""

from __future__ import annotations

import math

import numpy as np

from servolab.data.result import Result
from servolab.data.scenario import Scenario

#: Relative band of the settling time (absolute ``ABS_BAND`` for a true value 0).
REL_BAND = 0.02
ABS_BAND = 0.02


def settling_time(
    t: np.ndarray,
    x: np.ndarray,
    target: np.ndarray | float,
    start: float = 0.0,
    rel: float = REL_BAND,
    abs_: float = ABS_BAND,
) -> float:
    """First time from which ``x`` stays within the band around ``target`` to the end.

    The band is ``rel * |target|`` (``abs_`` where the target is 0). Only samples with
    ``t >= start`` count; returns the time measured from ``start``, or NaN when ``x``
    is outside the band at the last sample.
    """
    target = np.broadcast_to(np.asarray(target, dtype=float), np.shape(x))
    band = np.where(target != 0.0, rel * np.abs(target), abs_)
    sel = t >= start
    inside = np.abs(x[sel] - target[sel]) <= band[sel]
    if not inside[-1]:
        return math.nan
    bad = np.flatnonzero(~inside)
    ts = t[sel]
    return float(ts[0] - start) if bad.size == 0 else float(ts[bad[-1] + 1] - start)


def scored_estimates(res: Result) -> tuple[list[str], np.ndarray, np.ndarray]:
    """Names, estimates and true values with identical-column pairs scored as their sum."""
    names = list(res.param_names)
    est, true = res.theta_hat, res.theta_true
    if res.scenario.basis == "linear":
        i, j = names.index("K2/J"), names.index("a3/J")
        keep = [k for k in range(len(names)) if k not in (i, j)]
        names = ["(K2+a3)/J"] + [names[k] for k in keep]
        est = np.column_stack([est[:, i] + est[:, j], est[:, keep]])
        true = np.column_stack([true[:, i] + true[:, j], true[:, keep]])
    return names, est, true


def law_metrics(res_a: Result, res_b: Result, res_b_clean: Result) -> dict[str, object]:
    """The comparison row of one law.

    Parameters
    ----------
    res_a : Result
        sim-a run.
    res_b, res_b_clean : Result
        sim-b run, and the same run without measurement noise.

    Returns
    -------
    dict
        ``settle_a`` (settling time of each scored estimate in sim-a [s]),
        ``settle_b`` (settling time after the jump in sim-b [s]), ``err_b`` (|error| of
        each estimate 1 s after the jump), ``noise`` (RMS of the estimate's difference
        between the noisy and noiseless sim-b over the last 5 s), ``rms_a``, ``rms_b``
        (tracking RMS after 1 s [rad]).
    """
    names, ea, ta = scored_estimates(res_a)
    _, eb, tb = scored_estimates(res_b)
    _, ec, _ = scored_estimates(res_b_clean)
    jump = res_b.scenario.jump_time
    i1 = res_b.at(jump + 1.0)
    last = res_b.t >= res_b.t[-1] - 5.0
    out: dict[str, object] = {"law": res_a.scenario.law, "names": names}
    out["settle_a"] = [settling_time(res_a.t, ea[:, k], ta[:, k]) for k in range(len(names))]
    out["settle_b"] = [
        settling_time(res_b.t, eb[:, k], tb[:, k], start=jump) for k in range(len(names))
    ]
    out["err_b"] = [float(abs(eb[i1, k] - tb[i1, k])) for k in range(len(names))]
    out["noise"] = [
        float(np.sqrt(np.mean((eb[last, k] - ec[last, k]) ** 2))) for k in range(len(names))
    ]
    out["rms_a"] = res_a.e1_rms(1.0)
    out["rms_b"] = res_b.e1_rms(1.0)
    return out


def comparison_runs(law: str) -> tuple[Result | str, Result | str, Result | str]:
    """The three runs of :func:`law_metrics` for ``law`` (fast engine).

    A run that diverges is replaced by the message of its ``SimulationDiverged``.
    """
    from servolab import scenarios
    from servolab.errors import SimulationDiverged
    from servolab.simulation import simulate

    out: list[Result | str] = []
    for name, kw in (("sim-a", {}), ("sim-b", {}), ("sim-b", {"noise_amplitude": 0.0})):
        try:
            out.append(simulate(scenarios.get(name, law=law, **kw)))
        except SimulationDiverged as exc:
            out.append(f"{name}{' (no noise)' if kw else ''}: {exc}")
    return out[0], out[1], out[2]


def metrics_or_failure(
    law: str, runs: tuple[Result | str, Result | str, Result | str]
) -> dict[str, object]:
    """:func:`law_metrics`, or a row of NaNs with ``failed`` set when a run diverged."""
    if all(isinstance(r, Result) for r in runs):
        return law_metrics(*runs)
    ok = next((r for r in runs if isinstance(r, Result)), None)
    names = scored_estimates(ok)[0] if ok is not None else []
    nan = [math.nan] * len(names)
    return {
        "law": law,
        "names": names,
        "settle_a": nan,
        "settle_b": nan,
        "err_b": nan,
        "noise": nan,
        "rms_a": ok.e1_rms(1.0) if isinstance(runs[0], Result) else math.nan,
        "rms_b": math.nan,
        "failed": [r for r in runs if isinstance(r, str)],
    }


def _fmt(x: float, spec: str = ".2f") -> str:
    return "—" if x is None or (isinstance(x, float) and not math.isfinite(x)) else format(x, spec)


def markdown_table(
    rows: list[dict[str, object]], key: str, spec: str = ".2f", title: str = ""
) -> str:
    """One metric (``key`` of :func:`law_metrics`) of every law as a Markdown table."""
    names = rows[0]["names"]
    head = "| law | " + " | ".join(names) + " |"
    sep = "|---|" + "---:|" * len(names)
    body = [
        "| " + str(r["law"]) + " | " + " | ".join(_fmt(v, spec) for v in r[key]) + " |"
        for r in rows
    ]
    return "\n".join(([f"**{title}**", ""] if title else []) + [head, sep] + body)


def scenario_note(sc: Scenario) -> str:
    """One line describing the gains a comparison ran with."""
    return (
        f"Lambda={sc.Lambda:g}, k1={sc.k1:g}, k={sc.k:g}, l={sc.l:g}, kappa={sc.kappa:g}, "
        f"Gamma=diag{tuple(np.diag(sc.gamma_matrix).tolist())}, ft_delta={sc.ft_delta:g}"
    )
