"""Figures of the paper in one style: Fig. 1-2 (section V) and the Fig. 4-6 analogues (VI).

One table of display names (:data:`LAW_LABELS`) serves every figure, every legend names
what it shows with units on every axis, true values are drawn above the estimates, legends
sit outside the data (in a strip of the figure), and each figure of ``servolab reproduce``
carries a one-line caption of what to observe (:data:`CAPTIONS`), saying so where the
reproduction differs from the paper's claim and which page explains why.
"""

from __future__ import annotations

import math
import textwrap
from collections.abc import Sequence

import matplotlib.pyplot as plt
import numpy as np

from servolab.data.result import Result
from servolab.data.scenario import Scenario
from servolab.reproduction.provenance import PARAM_UNITS

#: Display names of the laws and controllers, the same in every figure and legend.
LAW_LABELS = {
    "proposed": "proposed (21)",
    "finite-time": "finite-time (31)",
    "gradient": "gradient (25)",
    "sigma": "σ-modification (27)",
    "emod": "e-modification",
    "drem": "DREM",
    "drem-ft": "finite-time DREM",
    "composite": "composite",
    "pid": "PID",
}
#: Mathtext names of the entries of Theta (every basis).
NAMES = {
    "K2/J": r"$K_2/J$",
    "Tl/J": r"$T_l/J$",
    "a1/J": r"$\alpha_1/J$",
    "a2/J": r"$\alpha_2/J$",
    "a3/J": r"$\alpha_3/J$",
    "(K2+a3)/J": r"$(K_2+\alpha_3)/J$",
    "theta": r"$\theta=K_1/J$",
}
#: SI units of the entries of Theta (x2' = theta u - (K2/J) x2 - Tl/J - friction/J).
UNITS = PARAM_UNITS
#: Axis labels: name and unit.
LABELS = {key: f"{NAMES[key]} [{UNITS[key]}]" for key in NAMES}
TIME = r"time $t$ [s]"
#: How true values are drawn: dashed black, above every estimate.
TRUE_STYLE = {"color": "k", "ls": (0, (4, 2)), "lw": 1.4, "zorder": 10}
#: The style of every figure.
STYLE = {
    "font.size": 9,
    "axes.titlesize": 9,
    "axes.labelsize": 9,
    "legend.fontsize": 8,
    "xtick.labelsize": 8,
    "ytick.labelsize": 8,
    "axes.grid": True,
    "grid.alpha": 0.3,
    "lines.linewidth": 1.0,
    "figure.dpi": 120,
}
#: Where each figure of the reproduction shows the paper's effect (time windows [s]).
ZOOM = {"fig1": (0.0, 0.2), "fig2": (2.8, 6.0)}

_SEE_V = "docs/reproduction.md, 'Excitation'"
_SEE_VI = "docs/reproduction.md, 'Section VI'"
_BAND = (
    "Differs from the paper's smooth u: a band at the 100 Hz rate, from the "
    "speed that Levant's differentiator makes of the quantised encoder reading (with the "
    f"true speed, u is smooth; {_SEE_VI})."
)
#: One-line captions of the figures of ``servolab reproduce``: what to observe and, where
#: the reproduction differs from the paper's claim, that it does, why, and what to read.
CAPTIONS = {
    "fig1a": "Observe: from x1(0) = 0.1 rad, x1 joins x_d within a fraction of a second under "
    "(10) with the proposed law (21), and stays on it (servolab reproduce writes this caption "
    "with the run's numbers: fig1a_caption).",
    "fig1b": "Observe (right: zooms on the first 0.2 s and 2 s): θ̂ of (21) and (31) reaches "
    "θ = 10 within tens of milliseconds, T̂l/J within a second; the gradient law (25) ends far "
    "off (servolab reproduce writes this caption with the runs' numbers: fig1b_caption). K̂2/J "
    f"is only right by the split Γ makes of K2/J + α3/J ({_SEE_V}).",
    "fig1c": "Differs from the paper: α̂1/J and α̂2/J do not converge to (0, 0.7) under any "
    "law: −x2 appears twice in Ψ and the friction columns are nearly collinear, so Ψ is "
    f"not PE ({_SEE_V}).",
    "fig2a": "Observe: the jump of the plant at t = 3 s (dotted) raises the error of the "
    "noise-free run; with the noise on the measured position the error stays at the noise's "
    "own level (servolab reproduce writes this caption with the run's numbers: "
    "fig2a_caption).",
    "fig2b": "Observe (right: around the jump): after t = 3 s the proposed law (21) follows "
    "θ from 10 to 8 and Tl/J from 1 to 1.5 within about two seconds; σ-modification "
    "(27) stays near Θ̂(0) (servolab reproduce writes this caption with the runs' numbers: "
    "fig2b_caption).",
    "fig2c": "Differs from the paper: α̂1/J and α̂2/J do not converge to their true values, "
    f"before or after the jump: Ψ is not PE in those directions ({_SEE_V}).",
    "fig4a": "A simulation of the sampled loop against an assumed plant, not the paper's "
    f"rig ({_SEE_VI}). Observe: x1 follows x_d under (10) with (21).",
    "fig4b": "Observe: PID has the largest error, (10) with (21) the smallest, as in the "
    "paper (RMS over the last 3 s in the legend).",
    "fig4c": "Differs from the paper: no estimate converges to its nominal value (the black "
    "dashed lines; the estimates of (21) are solid, those of (27) dash-dotted); θ̂ ends near "
    "where it started, Θ̂(0), not at the nominal 10, under both laws: on these slow "
    "references P1, with a memory 1/l = 0.1 s, is not PE (servolab reproduce writes this "
    f"caption with the runs' numbers: fig4c_caption; {_SEE_VI}).",
    "fig5a": "Observe: PID has the largest error, (10) with (21) the smallest (RMS over the "
    "last 3 s in the legend). Lettered as in the paper: Fig. 5(a) is the comparison that "
    "Fig. 4 has as (b).",
    "fig5b": _BAND,
    "fig6a": "Observe: PID has the largest error, (10) with (21) the smallest (RMS over the "
    "last 3 s in the legend). Lettered as in the paper: Fig. 6(a) is the comparison that "
    "Fig. 4 has as (b).",
    "fig6b": _BAND,
}


def _e(x: float) -> str:
    mant, exp = f"{x:.1e}".split("e")
    return f"{mant}e{int(exp)}"


def fig2a_caption(noise_free: Result, noisy: Result) -> str:
    """The caption of Fig. 2(a), its numbers computed from the two runs it draws.

    ``noise_free``: the tracked run without measurement noise, ``noisy`` the run itself.
    The level before the jump is max |e1| over the second before ``jump_time``; the peak
    is max |e1| after it; "back" is the first time after the peak from which |e1| stays
    below ten times the level before.
    """
    t, e = noise_free.t, np.abs(noise_free.e1)
    tj = noise_free.scenario.jump_time
    before = float(e[(t >= tj - 1.0) & (t < tj)].max())
    after = t >= tj
    k = int(np.argmax(np.where(after, e, -1.0)))
    peak = float(e[k])
    above = np.flatnonzero(after & (e >= 10 * before))
    back = float(t[above[-1] + 1]) if above.size and above[-1] + 1 < t.size else math.nan
    noisy_max = float(np.abs(noisy.e1[noisy.t >= 1.0]).max())
    back_text = (
        f"it is back below {_e(10 * before)} rad (ten times that) from t = {back:.1f} s"
        if math.isfinite(back)
        else "it does not come back to ten times that level"
    )
    within = "within" if peak <= noisy_max else "above"
    return (
        f"Observe: the jump of the plant at t = {tj:g} s (dotted) raises the noise-free run's "
        f"|e1| from at most {_e(before)} rad in the second before it to {_e(peak)} rad at "
        f"t = {t[k]:.1f} s (about {peak / before:.0f}-fold); {back_text}. With the noise on "
        f"the measured position |e1| reaches {_e(noisy_max)} rad after 1 s: the rise is "
        f"{within} the noise's own level."
    )  # fmt: skip


def _settle(res: Result, name: str, band: float, after: float = 0.0) -> float:
    """Seconds from ``after`` until the estimate of ``name`` stays in the relative ``band``."""
    from servolab.sweeps import settling_time

    j, keep = res.param_names.index(name), res.t >= after
    return settling_time(res.t[keep], res.theta_hat[keep, j], res.theta_true[keep, j], band) - after


def _by_law(results: Sequence[Result]) -> dict[str, Result]:
    return {r.scenario.law: r for r in results}


#: The band of |e1| that fig1a_caption names, relative to the reference's amplitude.
TRACKING_BAND = 0.01


def fig1a_caption(res: Result) -> str:
    """The caption of Fig. 1(a), its numbers from the run it draws: the time from which
    |e1| stays below :data:`TRACKING_BAND` of the reference's amplitude."""
    sc = res.scenario
    level = TRACKING_BAND * sc.ref_amplitude
    above = np.flatnonzero(np.abs(res.e1) > level)
    if not above.size:
        joined = float(res.t[0])
    elif above[-1] + 1 < res.t.size:
        joined = float(res.t[above[-1] + 1])
    else:
        joined = math.inf
    when = (
        f"from t = {joined:.2f} s on |e1| stays below {level:g} rad ({TRACKING_BAND * 100:g} % "
        "of x_d's amplitude)"
        if math.isfinite(joined)
        else f"|e1| does not stay below {level:g} rad"
    )
    return (
        f"Observe: from x1(0) = {sc.q0:g} rad, x1 joins x_d under (10) with "
        f"{LAW_LABELS[sc.law]}: {when}."
    )


def fig1b_caption(results: Sequence[Result]) -> str:
    """The caption of Fig. 1(b), its numbers from the runs it draws: the times to the 1 %
    bands of θ and Tl/J of (21) and (31) (the later of the two), the gradient law's end."""
    laws = _by_law(results)
    fast = [laws[k] for k in ("proposed", "finite-time") if k in laws]
    theta_s = max(_settle(r, "theta", 0.01) for r in fast)
    tl_s = max(_settle(r, "Tl/J", 0.01) for r in fast)
    ref = fast[0]
    theta, tl = ref.theta_true[-1, ref.param_names.index("theta")], ref.theta_true[-1, 1]
    text = (
        "Observe (right: zooms on the first 0.2 s and 2 s): θ̂ of (21) and (31) is within 1 % "
        f"of θ = {theta:g} from t = {theta_s * 1e3:.0f} ms on, T̂l/J within 1 % of "
        f"Tl/J = {tl:g} from {tl_s:.2f} s"
    )
    if "gradient" in laws:
        g = laws["gradient"]
        j = g.param_names.index("theta")
        off = abs(g.theta_hat[-1, j] - g.theta_true[-1, j]) / abs(g.theta_true[-1, j])
        text += (
            f"; the gradient law (25) ends with θ̂ = {g.theta_hat[-1, j]:.2f}, {off * 100:.0f} % off"
        )
    return f"{text}. K̂2/J is only right by the split Γ makes of K2/J + α3/J ({_SEE_V})."


def fig2b_caption(results: Sequence[Result]) -> str:
    """The caption of Fig. 2(b), its numbers from the runs it draws: how θ and Tl/J jump,
    when (21)'s estimates enter their 5 % bands after the jump, and how far
    σ-modification's estimates stray from Θ̂(0) after 1 s."""
    laws = _by_law(results)
    pr = laws["proposed"]
    tj = pr.scenario.jump_time
    k = int(np.searchsorted(pr.t, tj)) - 1
    jt, jl = pr.param_names.index("theta"), pr.param_names.index("Tl/J")

    def change(j: int) -> str:
        return f"from {pr.theta_true[k, j]:g} to {pr.theta_true[-1, j]:g}"

    text = (
        f"Observe (right: around the jump): after t = {tj:g} s the proposed law (21) follows "
        f"θ {change(jt)} and Tl/J {change(jl)}, within 5 % of them "
        f"{_settle(pr, 'theta', 0.05, tj):.1f} s and {_settle(pr, 'Tl/J', 0.05, tj):.1f} s "
        "after the jump"
    )
    if "sigma" in laws:
        sg = laws["sigma"]
        dev = np.abs(sg.theta_hat[sg.t >= 1.0] - np.asarray(sg.scenario.theta0)).max()
        text += f"; σ-modification (27) stays near Θ̂(0) (every entry within {dev:.2f} after 1 s)"
    return text + "."


def fig4c_caption(proposed: Result, sigma: Result) -> str:
    """The caption of Fig. 4(c), its numbers from the two runs it draws: where θ̂ ends, the
    initial and nominal values, the memory 1/l of P1 and whether any estimate ends within
    5 % of its nominal value."""
    j = proposed.param_names.index("theta")
    runs = {"(21)": proposed, "(27)": sigma}
    close = [
        f"{NAMES[name]} under {law}"
        for law, r in runs.items()
        for i, name in enumerate(r.param_names)
        if abs(r.theta_hat[-1, i] - r.theta_true[-1, i]) <= 0.05 * abs(r.theta_true[-1, i])
    ]
    ends = " and ".join(f"{r.theta_hat[-1, j]:.2f} under {law}" for law, r in runs.items())
    which = (
        "no estimate ends within 5 % of its nominal value"
        if not close
        else f"only {', '.join(close)} ends within 5 % of its nominal value"
    )
    return (
        f"Differs from the paper: {which} (the black dashed lines; the estimates of (21) are "
        f"solid, those of (27) dash-dotted). θ̂ "
        f"ends at {ends}, near where it started, Θ̂(0) = {proposed.scenario.theta0[j]:g}, "
        f"not at the nominal {proposed.theta_true[-1, j]:g}: on these slow references P1, "
        f"with a memory 1/l = {1 / proposed.scenario.l:g} s, is not PE ({_SEE_VI})."
    )


def section_v_captions(
    figure: str, results: Sequence[Result], tracked: Result, noise_free: Result | None = None
) -> dict[str, str]:
    """The captions of Fig. 1 or Fig. 2 (``figure``: ``"fig1"``, ``"fig2"``), panel -> text,
    those that state numbers computed from the runs (:func:`fig1a_caption`, ...)."""
    captions = {p: CAPTIONS[f"{figure}{p}"] for p in "abc"}
    if figure == "fig1":
        captions["a"], captions["b"] = fig1a_caption(tracked), fig1b_caption(results)
    elif figure == "fig2":
        captions["b"] = fig2b_caption(results)
        if noise_free is not None:
            captions["a"] = fig2a_caption(noise_free, tracked)
    return captions


#: Resolution of the PNG files [dots per inch].
DPI = 120


def save(fig, path) -> None:
    """Write ``fig`` as PNG (at :data:`DPI`) and close it."""
    fig.savefig(path, dpi=DPI)
    plt.close(fig)


def run_label(scenario: Scenario) -> str:
    """Display name of a run's law (or ``PID``), from :data:`LAW_LABELS`."""
    key = "pid" if scenario.controller_name == "pid" else scenario.law
    return LAW_LABELS.get(key, key)


def _label(res: Result) -> str:
    return run_label(res.scenario)


def _legend(ax, **kwargs):
    """A legend outside the axes, to their right (never over the data)."""
    return ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, **kwargs)


def tracking(res: Result, ax=None, error: bool = False):
    """Output tracking (x1 and x_d) or, with ``error=True``, the tracking error e1."""
    ax = ax or plt.subplots(figsize=(8, 3), layout="constrained")[1]
    if error:
        ax.plot(res.t, res.e1, lw=0.8, label=_label(res))
        ax.set_ylabel(r"$e_1 = x_1 - x_d$ [rad]")
    else:
        ax.plot(res.t, res.q, lw=1.0, label=rf"$x_1$, {_label(res)}")
        ax.plot(res.t, res.q_ref, label=r"$x_d$", **TRUE_STYLE)
        ax.set_ylabel(r"position $x_1$, $x_d$ [rad]")
    ax.set_xlabel(TIME)
    _legend(ax)
    return ax


def _estimate_lines(ax, results: Sequence[Result], name: str, window=None):
    j = results[0].param_names.index(name)
    for res in results:
        keep = slice(None) if window is None else (res.t >= window[0]) & (res.t <= window[1])
        ax.plot(res.t[keep], res.theta_hat[keep, j], lw=1.0, label=_label(res))
    ref = results[0]
    keep = slice(None) if window is None else (ref.t >= window[0]) & (ref.t <= window[1])
    ax.plot(ref.t[keep], ref.theta_true[keep, j], label="true value", **TRUE_STYLE)
    if window is not None:
        ax.set_xlim(*window)


def estimates(results: Sequence[Result], names: Sequence[str], axes=None):
    """One panel per parameter name: each run's estimate and the true value above them."""
    if axes is None:
        _, axes = plt.subplots(
            len(names), 1, figsize=(8, 2.0 * len(names)), sharex=True, layout="constrained"
        )
    axes = np.atleast_1d(axes)
    for ax, name in zip(axes, names, strict=True):
        _estimate_lines(ax, results, name)
        ax.set_ylabel(LABELS.get(name, name))
    _legend(axes[0])
    axes[-1].set_xlabel(TIME)
    return axes


def caption(fig, text: str, width_chars: int | None = None) -> None:
    """Write ``text`` under the figure (wrapped to its width)."""
    if width_chars is None:
        width_chars = int(fig.get_figwidth() * 15)
    fig.supxlabel(
        "\n".join(textwrap.wrap(text, width_chars)), fontsize=8, style="italic", ha="center"
    )


def _fig_legend(fig, axes, title: str | None = None):
    """The title on the first axes (left) and one legend for the figure above the axes.

    (A suptitle would share the strip above the axes with the legend; constrained layout
    places the legend over it.)
    """
    if title:
        axes[0].set_title(title, loc="left")
    handles, labels = axes[0].get_legend_handles_labels()
    ncol = len(labels) if sum(map(len, labels)) < 110 else math.ceil(len(labels) / 2)
    return fig.legend(handles, labels, loc="outside upper center", ncol=ncol)


def _zoom_limits(ax, results, name, window):
    """y limits of a zoom panel from the data in its window (with a margin)."""
    j = results[0].param_names.index(name)
    vals = []
    for res in results:
        keep = (res.t >= window[0]) & (res.t <= window[1])
        vals += [res.theta_hat[keep, j], res.theta_true[keep, j]]
    v = np.concatenate(vals)
    v = v[np.isfinite(v)]
    lo, hi = float(v.min()), float(v.max())
    pad = 0.06 * (hi - lo or 1.0)
    ax.set_ylim(lo - pad, hi + pad)


def _estimates_figure(results, names, title, zoom=None, zoom_rows=None):
    cols = 2 if zoom else 1
    fig, axes = plt.subplots(
        len(names),
        cols,
        figsize=(9, 1.9 * len(names) + 1.0),
        squeeze=False,
        layout="constrained",
        gridspec_kw={"width_ratios": [2.2, 1.0]} if zoom else None,
    )
    for row, name in enumerate(names):
        ax = axes[row, 0]
        _estimate_lines(ax, results, name)
        ax.set_ylabel(LABELS.get(name, name))
        ax.set_xlim(results[0].t[0], results[0].t[-1])
        if zoom:
            z = axes[row, 1]
            window = zoom_rows.get(name, zoom) if zoom_rows else zoom
            _estimate_lines(z, results, name, window)
            _zoom_limits(z, results, name, window)
            z.set_title(f"zoom: {window[0]:g} s to {window[1]:g} s", fontsize=8)
            z.set_ylabel(f"[{UNITS[name]}]" if name in UNITS else "")
    for ax in axes[-1]:
        ax.set_xlabel(TIME)
    _fig_legend(fig, axes[:, 0], title)
    return fig


def moving_rms(res: Result, window: float = 0.05) -> np.ndarray:
    """RMS of e1 over a centred window of ``window`` seconds at each sample."""
    n = max(1, int(round(window / (res.t[1] - res.t[0]))))
    kernel = np.ones(n) / n
    return np.sqrt(np.convolve(res.e1**2, kernel, mode="same"))


def _error_figure(res: Result, title: str, jump_time: float, noise_free: Result | None = None):
    """Fig. 2(a): the error's 50 ms RMS on a log scale, and e1 around the jump."""
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(8, 5.4), layout="constrained")
    runs = [(res, f"{_label(res)}, with the noise")]
    if noise_free is not None:
        runs.append((noise_free, f"{_label(noise_free)}, the same run without noise"))
    lo, hi = (max(jump_time - 0.5, 0.0), jump_time + 2.5)
    for r, label in runs:
        top.semilogy(r.t, moving_rms(r), lw=0.9, label=label)
        keep = (r.t >= lo) & (r.t <= hi)
        bottom.plot(r.t[keep], r.e1[keep], lw=0.8, label=label)
    top.set_ylabel(r"RMS of $e_1$ over 50 ms [rad]")
    top.set_xlim(res.t[0], res.t[-1])
    bottom.set_xlim(lo, hi)
    bottom.set_ylabel(r"$e_1 = x_1 - x_d$ [rad]")
    bottom.set_title(f"zoom: {lo:g} s to {hi:g} s", fontsize=8)
    for ax in (top, bottom):
        ax.axvline(jump_time, color="0.3", ls=":", lw=1.0, label=f"jump, t = {jump_time:g} s")
        ax.set_xlabel(TIME)
    _fig_legend(fig, [top], title)
    return fig


def figure_panels(
    results: Sequence[Result],
    figure: str,
    tracked: Result,
    error: bool,
    captions: dict[str, str] | None = None,
    noise_free: Result | None = None,
):
    """The three panels (a), (b), (c) of Fig. 1 or Fig. 2 as separate figures.

    (a) tracking (Fig. 1) or tracking error (Fig. 2, with the jump zoomed) of
    ``tracked``; (b) theta and W1 estimates; (c) W2 estimates; each for every run in
    ``results``, with a zoom column where the paper's effect happens (:data:`ZOOM`) and
    ``captions`` (keys ``"a"``, ``"b"``, ``"c"``) under the panels. ``noise_free``, the
    tracked run without its measurement noise, is drawn with the error of Fig. 2(a).
    """
    key = figure.replace("Fig. ", "fig")
    captions = captions or {}
    with plt.rc_context(STYLE):
        control = f"control (10) with {_label(tracked)}"
        if error:
            sc = tracked.scenario
            jump = sc.jump_time if math.isfinite(sc.jump_time) else 0.0
            fig_a = _error_figure(
                tracked, f"{figure}(a) tracking error, {control}", jump, noise_free
            )
        else:
            fig_a, ax = plt.subplots(figsize=(8, 3.2), layout="constrained")
            ax.plot(tracked.t, tracked.q, lw=1.0, label=rf"$x_1$, {control}")
            ax.plot(tracked.t, tracked.q_ref, label=r"reference $x_d$", **TRUE_STYLE)
            ax.set(xlabel=TIME, ylabel=r"position $x_1$, $x_d$ [rad]")
            ax.set_xlim(tracked.t[0], tracked.t[-1])
            _fig_legend(fig_a, [ax], f"{figure}(a) output tracking")
        zoom = ZOOM.get(key)
        rows = {"K2/J": (0.0, 2.0), "Tl/J": (0.0, 2.0)} if key == "fig1" else None
        fig_b = _estimates_figure(
            results,
            ["theta", "K2/J", "Tl/J"],
            rf"{figure}(b) estimates of $\theta$ and $W_1$",
            zoom,
            rows,
        )
        fig_c = _estimates_figure(
            results, ["a1/J", "a2/J", "a3/J"], rf"{figure}(c) estimates of $W_2$ (friction)"
        )
        figs = {"a": fig_a, "b": fig_b, "c": fig_c}
        for panel, fig in figs.items():
            if panel in captions:
                caption(fig, captions[panel])
    return figs


def section_vi_figures(
    name: str,
    fig: str,
    results: dict[str, Result],
    rms: dict[str, float],
    window: float,
    captions: dict[str, str] | None = None,
) -> dict:
    """The Fig. 4-6 analogues of one experiment: panel letter -> figure.

    Fig. 4: (a) tracking with (10)+(21), (b) tracking errors of every controller, (c) the
    estimates of (21) and (27) against the nominal values. Fig. 5 and 6: (a) errors, (b)
    the control voltage of (10)+(21). ``results`` maps labels to runs (their scenarios
    give the display names); ``rms`` the same labels to the RMS error of the last
    ``window`` seconds.
    """
    captions = captions or {}
    by_law = {run_label(r.scenario): r for r in results.values()}
    prop = by_law[LAW_LABELS["proposed"]]
    sc = prop.scenario
    where = (
        f"{name}, "
        rf"$x_d = {sc.ref_amplitude:g}\,\sin({sc.ref_omega / math.pi:g}\pi t)$, "
        f"controller at {prop.extra['period'] * 1e3:g} ms"
    )

    def title(letter: str, what: str) -> str:
        return f"{fig.replace('fig', 'Fig. ')}({letter}) analogue: {what}; {where}"

    figs = {}
    letters = iter("abc")
    with plt.rc_context(STYLE):
        if fig == "fig4":
            f, ax = plt.subplots(figsize=(8, 3.2), layout="constrained")
            ax.plot(prop.t, prop.q, label=r"$x_1$, control (10) with " + LAW_LABELS["proposed"])
            ax.plot(prop.t, prop.q_ref, label=r"reference $x_d$", **TRUE_STYLE)
            ax.set(xlabel=TIME, ylabel=r"position $x_1$, $x_d$ [rad]")
            ax.set_xlim(prop.t[0], prop.t[-1])
            _fig_legend(f, [ax], title("a", "output tracking"))
            figs[next(letters)] = f
        f, ax = plt.subplots(figsize=(8, 3.4), layout="constrained")
        for label, r in results.items():
            ax.plot(
                r.t,
                r.e1,
                lw=0.8,
                label=f"{run_label(r.scenario)}: RMS(last {window:g} s) {rms[label]:.1e} rad",
            )
        ax.set(xlabel=TIME, ylabel=r"$e_1 = x_1 - x_d$ [rad]")
        ax.set_xlim(prop.t[0], prop.t[-1])
        _fig_legend(f, [ax], title("b" if fig == "fig4" else "a", "tracking errors"))
        figs[next(letters)] = f
        if fig == "fig4":
            sig = by_law[LAW_LABELS["sigma"]]
            f, axes = plt.subplots(3, 2, figsize=(9, 6.6), layout="constrained", sharex=True)
            for ax, pname in zip(axes.flat, prop.param_names, strict=False):
                j = prop.param_names.index(pname)
                for r, ls in ((prop, "-"), (sig, "-.")):
                    ax.plot(r.t, r.theta_hat[:, j], ls=ls, label=run_label(r.scenario))
                ax.plot(prop.t, prop.theta_true[:, j], label="nominal value", **TRUE_STYLE)
                ax.set_ylabel(LABELS[pname])
                ax.set_xlim(prop.t[0], prop.t[-1])
            axes[-1, -1].set_axis_off()
            axes[-2, -1].xaxis.set_tick_params(labelbottom=True)
            for ax in (axes[-1, 0], axes[-2, -1]):
                ax.set_xlabel(TIME)
            _fig_legend(f, [axes[0, 0]], title("c", "estimates"))
            figs[next(letters)] = f
        else:
            f, ax = plt.subplots(figsize=(8, 3.4), layout="constrained")
            ax.plot(
                prop.t,
                prop.u,
                lw=0.7,
                label="$u$, control (10) with " + LAW_LABELS["proposed"],
            )
            ax.set(xlabel=TIME, ylabel=r"control voltage $u$ [V]")
            ax.set_xlim(prop.t[0], prop.t[-1])
            _fig_legend(f, [ax], title("b", f"control voltage (limit ±{sc.u_limit:g} V)"))
            figs[next(letters)] = f
        for panel, f in figs.items():
            if panel in captions:
                caption(f, captions[panel])
    return figs
