"""Section VI as sampled-data simulations: the turntable experiments exp-1, exp-2, exp-3.

:func:`servolab.engines.sampled.simulate_sampled` (``simulate(sc, engine="sampled")``) runs one
scenario the way the rig runs it (continuous plant, zero-order hold, quantised encoder, a
sample of command delay, the voltage limit, the speed from Levant's differentiator, the
controller at 100 Hz). :func:`reproduce_experiments` runs the three
controllers of section VI (PID, (10) with the sigma-modification (27), (10) with the
proposed law (21)) on the three experiments and draws the analogues of Fig. 4-6.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np

from servolab import scenarios
from servolab.data.result import Result
from servolab.engines import digital
from servolab.engines.sampled import simulate_sampled

#: The experiments of section VI and the figure each one reproduces.
EXPERIMENTS = (("exp-1", "fig4"), ("exp-2", "fig5"), ("exp-3", "fig6"))
#: The controllers compared in section VI: label -> scenario overrides.
CONTROLLERS = {
    "PID": {"controller": "pid"},
    "sigma-mod (27)": {"law": "sigma", "controller": "adaptive"},
    "proposed (21)": {"law": "proposed", "controller": "adaptive"},
}
#: The window of the RMS error (the last seconds of a run) [s].
RMS_WINDOW = 3.0


def rms_last(res: Result, window: float = RMS_WINDOW) -> float:
    """RMS of the true tracking error e1 over the last ``window`` seconds of ``res``."""
    return res.e1_rms(after=float(res.t[-1]) - window + 1e-9)


def _summary(res: Result) -> dict[str, Any]:
    """One run of section VI in a few rounded numbers; a PID run has no estimates."""
    from servolab.data.result import ESTIMATE_DIGITS, METRIC_DIGITS, TRUE_DIGITS, sig

    e1, late = res.e1, res.t >= 1.0
    out: dict[str, Any] = {
        "rms_e1_last_3s": sig(rms_last(res), METRIC_DIGITS),
        "max_abs_e1": sig(np.max(np.abs(e1)), METRIC_DIGITS),
        "max_abs_e1_after_1s": sig(np.max(np.abs(e1[late]), initial=0.0), METRIC_DIGITS),
        "max_abs_u": sig(np.max(np.abs(res.u)), METRIC_DIGITS),
        "max_abs_u_after_1s": sig(np.max(np.abs(res.u[late]), initial=0.0), METRIC_DIGITS),
        "samples": int(res.t.size),
    }
    if res.scenario.controller_name != "pid":
        out["param_names"] = res.param_names
        out["theta_hat_final"] = [sig(v, ESTIMATE_DIGITS) for v in res.theta_hat[-1]]
        out["theta_nominal_final"] = [sig(v, TRUE_DIGITS) for v in res.theta_true[-1]]
        out["lambda_min_P1_final"] = sig(res.pe_margin[-1], METRIC_DIGITS)
    return out


def run_experiment(name: str, **kwargs: Any) -> dict[str, Result]:
    """The three section-VI controllers on the preset ``name``: label -> Result."""
    return {
        label: simulate_sampled(scenarios.get(name, **over), **kwargs)
        for label, over in CONTROLLERS.items()
    }


def reproduce_experiments(out_dir: Path, progress: bool = True) -> dict[str, Any]:
    """Fig. 4-6 analogues (PNG files in ``out_dir``) and a JSON-able summary.

    Fig. 4: (a) tracking of (10)+(21), (b) tracking errors of PID, sigma-mod and
    proposed, (c) estimates with (21) and (27). Fig. 5 and 6: (a) tracking errors,
    (b) the control signal of (10)+(21). Each figure carries its caption
    (:data:`servolab.reproduction.plots.CAPTIONS`; fig4c's computed from its runs).

    Returns
    -------
    dict
        ``{scenario: {controller: {rms_e1_last_3s, max_abs_e1, theta_hat_final, ...},
        "labels": {controller: display name in the figures}, "overrides": {controller:
        overrides of the preset}, "period", "run_seconds"}}``
        plus ``"settings"`` (period, differentiator gain, what the plant includes,
        ``compile_seconds``), ``"scenarios"`` (every field of each preset) and
        ``"captions"`` (figure name -> caption, fig4c's with the runs' numbers:
        :func:`servolab.reproduction.plots.fig4c_caption`).
    """
    import matplotlib

    matplotlib.use("Agg")

    from servolab.reproduction import plots, provenance

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    warm = 0.0  # each controller's configuration, compiled (or loaded) before the runs
    for over in CONTROLLERS.values():
        first = scenarios.get(EXPERIMENTS[0][0], **over)
        kind = provenance.compiled_kind("sampled", first)
        warm += provenance.warm_up(kind, lambda sc=first: simulate_sampled(sc, t_final=0.1))
    summary: dict[str, Any] = {
        "settings": {
            "engine": "sampled",
            "compile_seconds": round(warm, 2),
            "diff_gain": digital.DEFAULT_DIFF_GAIN,
            "diff_order": digital.DEFAULT_DIFF_ORDER,
            "rms_window_s": RMS_WINDOW,
            "note": "sampled-data: continuous plant (section V values, Stribeck friction, "
            "position ripple), ZOH, quantised encoder, one sample of command delay, "
            "voltage limit, speed from Levant's differentiator",
        },
        "scenarios": {},
        "captions": {},
    }
    for name, fig in EXPERIMENTS:
        t0 = time.perf_counter()
        results = run_experiment(name)
        seconds = time.perf_counter() - t0
        summary["scenarios"][name] = provenance.scenario_fields(scenarios.get(name))
        summary[name] = {label: _summary(r) for label, r in results.items()}
        summary[name]["labels"] = {
            label: plots.run_label(r.scenario) for label, r in results.items()
        }
        summary[name]["overrides"] = {
            label: provenance.overrides(r.scenario)["fields"] for label, r in results.items()
        }
        summary[name]["period"] = float(next(iter(results.values())).extra["period"])
        summary[name]["run_seconds"] = round(seconds, 3)
        rms = {label: rms_last(r) for label, r in results.items()}
        if progress:
            text = ", ".join(
                f"{plots.run_label(results[lab].scenario)} {v:.2e}" for lab, v in rms.items()
            )
            print(
                f"{fig}: {name} RMS e1 (last {RMS_WINDOW:g} s): {text} ({seconds:.1f} s)",
                flush=True,
            )
        captions = {p: plots.CAPTIONS[f"{fig}{p}"] for p in "abc" if f"{fig}{p}" in plots.CAPTIONS}
        if fig == "fig4":
            captions["c"] = plots.fig4c_caption(results["proposed (21)"], results["sigma-mod (27)"])
        figs = plots.section_vi_figures(name, fig, results, rms, RMS_WINDOW, captions)
        for panel, f in figs.items():
            plots.save(f, out_dir / f"{fig}{panel}.png")
            summary["captions"][f"{fig}{panel}"] = captions[panel]
    return summary
