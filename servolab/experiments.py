"""Section VI as sampled-data simulations: the turntable experiments exp-1, exp-2, exp-3.

:func:`simulate_sampled` runs one scenario the way the rig runs it (continuous plant,
zero-order hold, quantised encoder, a sample of command delay, the voltage limit, the
speed from Levant's differentiator, the controller at 100 Hz):
:func:`servolab.sampled.simulate_sampled`. :func:`reproduce_experiments` runs the three
controllers of section VI (PID, (10) with the sigma-modification (27), (10) with the
proposed law (21)) on the three experiments and draws the analogues of Fig. 4-6.
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from servolab import digital, scenarios
from servolab.params import Scenario
from servolab.result import Result
from servolab.sampled import simulate_sampled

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


def controller_overrides(law: str) -> dict[str, str]:
    """Scenario overrides for a law name; ``"pid"`` selects the PID controller."""
    if law == "pid":
        return {"controller": "pid"}
    return {"law": law}


def rms_last(res: Result, window: float = RMS_WINDOW) -> float:
    """RMS of the true tracking error e1 over the last ``window`` seconds of ``res``."""
    return res.e1_rms(after=float(res.t[-1]) - window + 1e-9)


def _summary(res: Result) -> dict[str, Any]:
    e1 = res.e1
    return {
        "rms_e1_last_3s": rms_last(res),
        "max_abs_e1": float(np.max(np.abs(e1))),
        "max_abs_e1_after_1s": float(np.max(np.abs(e1[res.t >= 1.0]), initial=0.0)),
        "max_abs_u": float(np.max(np.abs(res.u))),
        "theta_hat_final": res.theta_hat[-1].tolist(),
        "param_names": res.param_names,
        "theta_true": res.theta_true[-1].tolist(),
        "pe_margin_final": float(res.pe_margin[-1]),
        "samples": int(res.t.size),
    }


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
    (b) the control signal of (10)+(21).

    Returns
    -------
    dict
        ``{scenario: {controller: {rms_e1_last_3s, max_abs_e1, theta_hat_final, ...}}}``
        plus ``"settings"`` (period, differentiator gain, what the plant includes).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    summary: dict[str, Any] = {
        "settings": {
            "engine": "sampled",
            "diff_gain": digital.DEFAULT_DIFF_GAIN,
            "diff_order": digital.DEFAULT_DIFF_ORDER,
            "rms_window_s": RMS_WINDOW,
            "note": "sampled-data: continuous plant (section V values, Stribeck friction, "
            "position ripple), ZOH, quantised encoder, one sample of command delay, "
            "voltage limit, speed from Levant's differentiator",
        },
    }
    for name, fig in EXPERIMENTS:
        t0 = time.perf_counter()
        results = run_experiment(name)
        sc = next(iter(results.values())).scenario
        summary[name] = {label: _summary(r) for label, r in results.items()}
        summary[name]["period"] = float(next(iter(results.values())).extra["period"])
        if progress:
            rms = ", ".join(f"{lab} {summary[name][lab]['rms_e1_last_3s']:.2e}" for lab in results)
            print(
                f"{fig}: {name} RMS e1 (last {RMS_WINDOW:g} s): {rms} "
                f"({time.perf_counter() - t0:.1f} s)",
                flush=True,
            )
        for panel, f in _figures(name, fig, sc, results, plt).items():
            f.savefig(out_dir / f"{fig}{panel}.png", dpi=120)
            plt.close(f)
    return summary


def _figures(name: str, fig: str, sc: Scenario, results: dict[str, Result], plt) -> dict:
    prop = results["proposed (21)"]
    title = (
        f"{fig.replace('fig', 'Fig. ')} analogue ({name}: x_d = {sc.ref_amplitude:g} "
        f"sin({sc.ref_omega / math.pi:g}πt), sampled at {prop.extra['period'] * 1e3:g} ms)"
    )
    figs = {}
    panels = "abc" if fig == "fig4" else "ab"
    i = iter(panels)
    if fig == "fig4":
        f, ax = plt.subplots(figsize=(7, 3.5))
        ax.plot(prop.t, prop.q_ref, "k--", label="x_d (reference)")
        ax.plot(prop.t, prop.q, label="x_1 with (10)+(21)")
        ax.set(xlabel="time t [s]", ylabel="position [rad]", title=title)
        ax.legend(loc="upper right")
        f.tight_layout()
        figs[next(i)] = f
    f, ax = plt.subplots(figsize=(7, 3.5))
    for label, r in results.items():
        ax.plot(r.t, r.e1, label=f"{label}: RMS(last {RMS_WINDOW:g} s) {rms_last(r):.1e} rad")
    ax.set(xlabel="time t [s]", ylabel="tracking error e_1 [rad]", title=title)
    ax.legend(loc="upper right", fontsize=8)
    f.tight_layout()
    figs[next(i)] = f
    if fig == "fig4":
        sig = results["sigma-mod (27)"]
        f, axes = plt.subplots(1, 2, figsize=(10, 3.8))
        for j, pname in enumerate(prop.param_names):
            ax = axes[0] if pname == "theta" else axes[1]
            (line,) = ax.plot(prop.t, prop.theta_hat[:, j], label=f"{pname} (21)")
            ax.plot(sig.t, sig.theta_hat[:, j], "--", color=line.get_color(), label=f"{pname} (27)")
            ax.axhline(prop.theta_true[-1, j], color=line.get_color(), lw=0.6, ls=":")
        axes[0].set(xlabel="time t [s]", ylabel="estimate of θ = K1/J [1/(V s²)]")
        axes[1].set(xlabel="time t [s]", ylabel="estimates of W1, W2 [SI]")
        for ax in axes:
            ax.legend(fontsize=7, ncol=2)
        f.suptitle(title + "; dotted: nominal values", fontsize=9)
        f.tight_layout()
        figs[next(i)] = f
    else:
        f, ax = plt.subplots(figsize=(7, 3.5))
        ax.plot(prop.t, prop.u, label=f"u with (10)+(21) (limit ±{sc.u_limit:g} V)")
        ax.set(xlabel="time t [s]", ylabel="control voltage u [V]", title=title)
        ax.legend(loc="upper right")
        f.tight_layout()
        figs[next(i)] = f
    return figs
