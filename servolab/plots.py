"""Figures of the paper's section V (Fig. 1 and Fig. 2) from Results."""

from __future__ import annotations

from collections.abc import Sequence

import matplotlib.pyplot as plt

from servolab.result import Result

LAW_LABELS = {
    "proposed": "proposed (21)",
    "finite-time": "finite-time (31)",
    "gradient": "gradient (25)",
    "sigma": "σ-modification (27)",
    "emod": "e-modification",
}
LABELS = {
    "K2/J": r"$K_2/J$",
    "Tl/J": r"$T_l/J$",
    "a1/J": r"$\alpha_1/J$",
    "a2/J": r"$\alpha_2/J$",
    "a3/J": r"$\alpha_3/J$",
    "theta": r"$\theta=K_1/J$",
}


def _label(res: Result) -> str:
    return LAW_LABELS.get(res.scenario.law, res.scenario.law)


def tracking(res: Result, ax=None, error: bool = False):
    """Output tracking (q and x_d) or, with ``error=True``, the tracking error e1."""
    ax = ax or plt.subplots(figsize=(7, 3))[1]
    if error:
        ax.plot(res.t, res.e1, lw=0.8, label=_label(res))
        ax.set_ylabel(r"$e_1 = x_1 - x_d$ [rad]")
    else:
        ax.plot(res.t, res.q_ref, "k--", lw=1.0, label=r"$x_d$")
        ax.plot(res.t, res.q, lw=0.9, label=rf"$x_1$, {_label(res)}")
        ax.set_ylabel("position [rad]")
    ax.set_xlabel("time [s]")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper right", fontsize=8)
    return ax


def estimates(results: Sequence[Result], names: Sequence[str], axes=None):
    """One panel per parameter name: each run's estimate and the true value (dashed)."""
    if axes is None:
        _, axes = plt.subplots(len(names), 1, figsize=(7, 2.0 * len(names)), sharex=True)
    for ax, name in zip(axes, names, strict=True):
        j = results[0].param_names.index(name)
        for res in results:
            ax.plot(res.t, res.theta_hat[:, j], lw=0.9, label=_label(res))
        ax.plot(results[0].t, results[0].theta_true[:, j], "k--", lw=1.0, label="true")
        ax.set_ylabel(LABELS.get(name, name))
        ax.grid(True, alpha=0.3)
    axes[0].legend(loc="best", fontsize=7, ncol=2)
    axes[-1].set_xlabel("time [s]")
    return axes


def figure_panels(results: Sequence[Result], figure: str, tracked: Result, error: bool):
    """The three panels (a), (b), (c) of Fig. 1 or Fig. 2 as separate figures.

    (a) tracking (Fig. 1) or tracking error (Fig. 2) of ``tracked``; (b) theta and W1
    estimates; (c) W2 estimates; each for every run in ``results``.
    """
    fig_a, ax = plt.subplots(figsize=(7, 3))
    tracking(tracked, ax, error=error)
    ax.set_title(
        f"{figure}(a) "
        + ("tracking error" if error else "output tracking")
        + f", control (10) with {_label(tracked)}"
    )
    fig_a.tight_layout()
    fig_b, axes_b = plt.subplots(3, 1, figsize=(7, 6), sharex=True)
    estimates(results, ["theta", "K2/J", "Tl/J"], axes_b)
    axes_b[0].set_title(rf"{figure}(b) estimates of $\theta$ and $W_1$")
    fig_b.tight_layout()
    fig_c, axes_c = plt.subplots(3, 1, figsize=(7, 6), sharex=True)
    estimates(results, ["a1/J", "a2/J", "a3/J"], axes_c)
    axes_c[0].set_title(rf"{figure}(c) estimates of $W_2$ (friction)")
    fig_c.tight_layout()
    return {"a": fig_a, "b": fig_b, "c": fig_c}
