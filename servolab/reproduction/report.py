"""docs/reproduction.md, computed: every table and number of that page from servolab runs.

``python -m servolab.reproduction.report --write docs/reproduction.md`` runs the simulations
(about a minute on two cores after the first compile), fills the page's template and writes it;
``--check`` compares the committed page with what the code gives now (the test suite does
the same, tests/reproduction/test_paper_claims.py). Nothing on the page is typed in: a number that
changes with the code changes on the page.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

from servolab import scenarios
from servolab.data.result import Result
from servolab.errors import SimulationDiverged
from servolab.simulation import simulate
from servolab.sweeps import settling_time

THETA, TL, K2, A1, A2, A3 = 5, 1, 0, 2, 3, 4  # columns of the section V basis
#: Lemma 2's threshold used on the page.
SIGMA1 = 1e-4


FIG1_HEADER = (
    "law",
    "θ̂(15)",
    "T̂l/J(15)",
    "K̂2/J + α̂3/J (true 2.8)",
    "θ: 1 % band",
    "Tl/J: 5 % band",
    "Tl/J: 1 % band",
    "‖H1‖ at 0.5 s",
    "‖H1‖ at 1 s",
    "e1 RMS after 1 s [rad]",
)
FIG2_HEADER = (
    "law",
    "θ̂ at 2.9 s",
    "θ̂(15) (true 8)",
    "T̂l/J(15) (true 1.5)",
    "θ: 5 % band after the jump",
    "Tl/J: 5 % band after the jump",
    "e1 RMS after 1 s [rad]",
)


def _table(header: tuple[str, ...], rows: list[str]) -> str:
    """A markdown table: header, alignment (text left, numbers right), rows."""
    align = "|---|" + "---:|" * (len(header) - 1)
    return "\n".join(["| " + " | ".join(header) + " |", align, *rows])


def sci(x: float, digits: int = 2) -> str:
    """``x`` as 7.2e-3 (``digits`` significant digits, no padded exponent)."""
    if x == 0:
        return "0"
    mant, exp = f"{x:.{digits - 1}e}".split("e")
    return f"{mant}e{int(exp)}"


def num(x: float, digits: int = 2) -> str:
    """Scientific below 0.01, else ``digits`` significant digits in plain notation."""
    if abs(x) < 0.01:
        return sci(x, digits)
    return f"{x:.{digits}g}" if abs(x) < 10**digits else f"{x:.0f}"


def secs(t: float, fmt: str = ".2f") -> str:
    """A settling time: ``0.44 s``, or ``never`` (outside the band at the end)."""
    return "never" if math.isinf(t) else f"{t:{fmt}} s"


def _settle(res: Result, j: int, band: float, after: float = 0.0) -> float:
    keep = res.t >= after
    t = settling_time(res.t[keep], res.theta_hat[keep, j], res.theta_true[keep, j], band)
    return t - after


def _h1(res: Result, t: float) -> float:
    return float(np.linalg.norm(res.H1[res.at(t)]))


def _pe_from(res: Result, sigma1: float = SIGMA1) -> float:
    ok = res.pe_margin > sigma1
    if not ok[-1]:
        return math.inf
    bad = np.flatnonzero(~ok)
    return float(res.t[0] if bad.size == 0 else res.t[bad[-1] + 1])


def _diverged_at(sc) -> float:
    try:
        simulate(sc)
    except SimulationDiverged as exc:
        return exc.time
    return math.inf


def fig1(v: dict[str, Any]) -> None:
    """Section V-A: the table of Fig. 1 and its prose."""
    cases = {
        "proposed (21)": {"law": "proposed"},
        "finite-time (31), δ = 0.05": {"law": "finite-time"},
        "finite-time (31), δ = 0.02, h = 1e-4 s": {
            "law": "finite-time",
            "ft_delta": 0.02,
            "rk4_step": 1e-4,
        },
        "gradient (25)": {"law": "gradient"},
        "σ-modification (27), leak to Θ̂(0)": {"law": "sigma"},
        "e-modification": {"law": "emod"},
    }
    runs = {label: v["_run"]("sim-a", **kw) for label, kw in cases.items()}
    rows = []
    for label, r in runs.items():
        th = r.theta_hat[-1]
        sharp = "δ = 0.02" in label
        cells = [
            label,
            "" if sharp else f"{th[THETA]:.4f}",
            "" if sharp else f"{th[TL]:.4f}",
            "" if sharp else f"{th[K2] + th[A3]:.3f}",
            secs(_settle(r, THETA, 0.01), ".3f"),
            secs(_settle(r, TL, 0.05)),
            secs(_settle(r, TL, 0.01)),
            num(_h1(r, 0.5), 3),
            num(_h1(r, 1.0), 3),
            "" if sharp else sci(r.e1_rms(1.0)),
        ]
        rows.append("| " + " | ".join(cells) + " |")
    v["fig1_table"] = _table(FIG1_HEADER, rows)
    pr, ft = runs["proposed (21)"], runs["finite-time (31), δ = 0.05"]
    sharp = runs["finite-time (31), δ = 0.02, h = 1e-4 s"]
    gr = runs["gradient (25)"]
    th_settle = [_settle(r, THETA, 0.01) for r in (pr, ft)]
    v["theta_band_ms"] = f"{min(th_settle) * 1e3:.0f}–{max(th_settle) * 1e3:.0f} ms"
    tl1 = [_settle(r, TL, 0.01) for r in (pr, ft)]
    v["tl_band_s"] = f"{min(tl1):.2f}–{max(tl1):.2f} s"
    late = pr.t >= 0.5
    v["e1_after_05"] = sci(max(np.abs(r.e1[late]).max() for r in (pr, ft)))
    v["gradient_off"] = f"{abs(gr.theta_hat[-1, THETA] - 10.0) / 10.0 * 100:.0f} %"
    v["gradient_theta"] = f"{gr.theta_hat[-1, THETA]:.2f}"
    v["gradient_rms"] = sci(gr.e1_rms(1.0), 1)
    v["ft_tl5"] = secs(_settle(ft, TL, 0.05))
    v["pr_tl5"] = secs(_settle(pr, TL, 0.05))
    v["sharp_tl1"] = secs(_settle(sharp, TL, 0.01))
    v["pr_tl1"] = secs(_settle(pr, TL, 0.01))
    v["ft_first_1pc"] = "is" if _settle(ft, TL, 0.01) < _settle(pr, TL, 0.01) else "is not"
    v["h1_ratio"] = f"{max(_h1(sharp, t) / _h1(pr, t) for t in (0.5, 1.0)):.2f}"
    th = pr.theta_hat[-1]
    v["pr_k2"], v["pr_a3"] = f"{th[K2]:.3f}", f"{th[A3]:.3f}"
    v["pr_ratio"] = f"{th[K2] / th[A3]:.2f}"
    v["pr_a1"], v["pr_a2"] = f"{th[A1]:.3f}", f"{th[A2]:.3f}"
    v["_pr"] = pr


def excitation(v: dict[str, Any]) -> None:
    """The excitation section: Lemma 2's test, the split, the reduced basis, DREM."""
    from servolab.analysis import pe_test

    pr = v["_pr"]
    late = pr.t >= 0.5
    worst = np.abs(pr.pe_margin[late]).max()  # round-off: its digits vary by machine
    v["lam_max_late"] = "1e-15" if worst < 1e-15 else sci(worst)
    v["pass_pc"] = f"{100 * np.mean(pr.pe_margin[late] > SIGMA1):.0f} %"
    test = pe_test(pr, sigma1=SIGMA1)
    v["merged_from"] = f"{test.merged_pe_from:.2f} s"
    v["merged_end"] = sci(test.margin_merged[-1])
    lam_top = np.linalg.eigvalsh(pr.P1[-1])[-1]
    v["merged_rel"] = sci(test.margin_merged[-1] / lam_top, 1)
    equal = v["_run"]("sim-a", law="proposed", gamma=(10, 5, 5, 5, 10, 5))
    v["equal_k2"], v["equal_a3"] = (
        f"{equal.theta_hat[-1, K2]:.3f}",
        f"{equal.theta_hat[-1, A3]:.3f}",
    )
    v["pr_sum"] = f"{pr.theta_hat[-1, K2] + pr.theta_hat[-1, A3]:.2f}"
    P = pr.P1[-1]
    v["friction_cos"] = f"{P[A1, A2] / math.sqrt(P[A1, A1] * P[A2, A2]):.3f}"
    reduced = simulate(
        scenarios.get(
            "sim-a", basis="reduced", gamma=(25.0, 5.0, 5.0, 5.0, 5.0), theta0=(0, 0, 0, 0, 5.0)
        )
    )
    v["reduced_from"] = f"{_pe_from(reduced):.2f} s"
    v["reduced_end"] = sci(reduced.pe_margin[-1])
    t = reduced.theta_hat[-1]
    v["reduced_est"] = (
        f"(K2+α3)/J = {t[0]:.3f}, Tl/J = {t[1]:.3f}, α1/J = {t[2]:.3f}, α2/J = {t[3]:.3f}, "
        f"θ = {t[4]:.4f}"
    )
    drem = v["_run"]("sim-a", law="drem")
    t = drem.theta_hat[-1]
    v["drem_sum"] = f"{t[K2] + t[A3]:.3f}"
    v["drem_a1"], v["drem_a2"] = f"{t[A1]:.3f}".replace("-", "−"), f"{t[A2]:.3f}"
    s = drem.theta_hat[:, K2] + drem.theta_hat[:, A3]
    true = drem.theta_true[:, K2] + drem.theta_true[:, A3]
    v["drem_sum_2pc"] = secs(settling_time(drem.t, s, true, 0.02))
    v["drem_theta_1pc"] = secs(_settle(drem, THETA, 0.01))
    v["pr_theta_1pc"] = secs(_settle(pr, THETA, 0.01), ".3f")


def fig2(v: dict[str, Any]) -> None:
    """Section V-B: the table of Fig. 2."""
    rows = []
    for label, law in (
        ("proposed (21)", "proposed"),
        ("σ-modification (27), leak to Θ̂(0)", "sigma"),
        ("DREM (not in the paper)", "drem"),
    ):
        r = v["_run"]("sim-b", law=law)
        cells = [
            label,
            f"{r.theta_hat[r.at(2.9), THETA]:.2f}",
            f"{r.theta_hat[-1, THETA]:.3f}",
            f"{r.theta_hat[-1, TL]:.3f}",
            secs(_settle(r, THETA, 0.05, after=3.0)),
            secs(_settle(r, TL, 0.05, after=3.0)),
            sci(r.e1_rms(1.0)),
        ]
        rows.append("| " + " | ".join(cells) + " |")
    v["fig2_table"] = _table(FIG2_HEADER, rows)


def sigma_printed(v: dict[str, Any]) -> None:
    """(27) as printed: divergence without projection, the bound with it."""
    base = scenarios.get("sim-a", law="sigma", sigma_target="zero")
    r = simulate(base.replace(projection=False, t_final=0.1))
    v["sp_theta_01"] = f"{r.theta_hat[-1, THETA]:.2f}"
    times = [_diverged_at(base.replace(projection=False, rk4_step=h)) for h in (2e-4, 5e-5)]
    v["sp_div_before"] = f"{math.ceil(max(times))} s"
    r = v["_run"]("sim-a", law="sigma", sigma_target="zero")
    v["sp_bound"] = f"{r.theta_hat[-1, THETA]:.2f}"
    v["sp_rms"] = sci(r.e1_rms(1.0))
    b = scenarios.get("sim-b", law="sigma", sigma_target="zero")
    rb, fine = simulate(b), simulate(b.replace(rk4_step=1e-4))
    v["sb_u"] = f"{np.abs(rb.u).max():.0f} V"
    v["sb_rms"] = sci(rb.e1_rms(1.0))
    v["sb_halve"] = sci(np.abs(rb.theta_hat[-1] - fine.theta_hat[-1]).max(), 1)
    v["sb_gain"] = f"{8.0 / rb.theta_hat[rb.t >= 5, THETA].max():.0f}"


def theorem2(v: dict[str, Any]) -> None:
    """Theorem 2's settling time against the simulation (notebook 4 draws it)."""
    exact = {
        "law": "finite-time",
        "friction": "smooth",
        "plant_alpha": (0.0, 0.07, 0.08),
        "basis": "reduced",
        "gamma": (25.0, 5.0, 5.0, 5.0, 5.0),
        "theta0": (0, 0, 0, 0, 5.0),
        "ft_delta": 0.0,
        "switch_width": 0.0,
    }
    t0 = 0.5
    stall = {}
    for h in (2e-4, 1e-4):
        r = simulate(scenarios.get("sim-a", rk4_step=h, **exact))
        keep = r.t >= t0
        y = np.linalg.solve(r.P1[keep], r.H1[keep][..., None])[..., 0]
        g_inv = np.linalg.inv(r.scenario.gamma_matrix)
        V = 0.5 * r.s[keep] ** 2 + 0.5 * np.einsum("ni,ij,nj->n", y, g_inv, y)
        stall[h] = V[-1]
        if h == 2e-4:
            sc = r.scenario
            sigma1 = r.pe_margin[keep].min()
            gmax = np.linalg.eigvalsh(g_inv).max()
            mu = min(math.sqrt(2) * sc.k2, math.sqrt(2) * sigma1 * sc.kappa / math.sqrt(gmax))
            mu_printed = min(math.sqrt(2) * sc.k2, math.sqrt(2) * sigma1 * sc.kappa / gmax)
            v["thm_T"] = f"{t0 + 2 * math.sqrt(V[0]) / mu:.0f} s"
            v["thm_T_printed"] = f"{t0 + 2 * math.sqrt(V[0]) / mu_printed:.0f} s"
            v["thm_sigma1"] = sci(sigma1)
    v["thm_stall_2e4"] = sci(stall[2e-4])
    v["thm_stall_1e4"] = sci(stall[1e-4])


def section_vi(v: dict[str, Any]) -> None:
    """The sampled-data experiments: the RMS table, the estimates, the band on u."""
    from servolab.reproduction import experiments as ex

    rows, ratios, thetas, margins = [], [], [], []
    labels = {"exp-1": "0.4 sin(0.5πt) (Fig. 4)", "exp-2": "0.6 sin(0.4πt) (Fig. 5)"}
    labels["exp-3"] = "0.8 sin(0.36πt) (Fig. 6)"
    for name, _ in ex.EXPERIMENTS:
        runs = ex.run_experiment(name)
        rms = {k: ex.rms_last(r) for k, r in runs.items()}
        cells = [f"{name}, {labels[name]}"] + [
            sci(rms[k]) for k in ("PID", "sigma-mod (27)", "proposed (21)")
        ]
        rows.append("| " + " | ".join(cells) + " |")
        ratios.append(rms["sigma-mod (27)"] / rms["proposed (21)"])
        for k in ("sigma-mod (27)", "proposed (21)"):
            thetas.append(runs[k].theta_hat[-1, -1])
            margins.append(runs[k].pe_margin[-1])
    v["vi_table"] = "\n".join(rows)
    v["vi_factor"] = f"{min(ratios):.0f} to {max(ratios):.0f}"
    v["vi_theta"] = f"{min(thetas):.1f} and {max(thetas):.1f}"
    v["vi_lam"] = f"{sci(min(margins), 1)} and {sci(max(margins), 1)}"
    sc = scenarios.get("exp-2", law="proposed", controller="adaptive")
    default, exact = ex.simulate_sampled(sc), ex.simulate_sampled(sc, velocity="exact")
    v["band_default"] = f"{band(default):.2f} V"
    v["band_exact"] = f"{band(exact):.3f} V"


def band(res: Result, after: float = 2.0) -> float:
    """Size of the sample-rate band on u: the RMS of its second difference / sqrt(6) [V].

    For white noise of RMS sigma on a smooth signal, the second difference has RMS
    sqrt(6) sigma; a smooth u at 100 Hz gives almost zero.
    """
    u = res.u[res.t >= after]
    return float(np.sqrt(np.mean(np.diff(u, 2) ** 2)) / math.sqrt(6))


def _simulate(name: str, **overrides: Any) -> Result:
    return simulate(scenarios.get(name, **overrides))


def compute(run=None) -> dict[str, Any]:
    """Every number of the page, formatted as printed.

    ``run(name, **overrides) -> Result`` simulates a preset (default: a new run each
    time); the test suite passes its cached runs, shared with the claim tests.
    """
    v: dict[str, Any] = {"_run": run or _simulate}
    for part in (fig1, excitation, fig2, sigma_printed, theorem2, section_vi):
        part(v)
    return {k: val for k, val in v.items() if not k.startswith("_")}


def page(values: dict[str, Any] | None = None) -> str:
    """The text of docs/reproduction.md."""
    return TEMPLATE.format(**(compute() if values is None else values))


def main(argv: list[str] | None = None) -> int:
    """``python -m servolab.reproduction.report [--write PATH | --check PATH]``."""
    parser = argparse.ArgumentParser(
        prog="python -m servolab.reproduction.report", description=__doc__
    )
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--write", metavar="PATH", help="write the page (docs/reproduction.md)")
    group.add_argument("--check", metavar="PATH", help="exit 1 if PATH differs from the page")
    args = parser.parse_args(argv)
    text = page()
    if args.write:
        Path(args.write).write_text(text)
    elif args.check:
        if Path(args.check).read_text() != text:
            print(
                f"{args.check} is out of date: "
                "run python -m servolab.reproduction.report --write it"
            )
            return 1
    else:
        sys.stdout.write(text)
    return 0


TEMPLATE = """\
# What the reproduction shows

Every number on this page is computed by `python -m servolab.reproduction.report --write
docs/reproduction.md` from servolab runs with the preset scenarios and the default settings
(fast engine, RK4 step 2e-4 s, finite-time regularisation δ = 0.05, leak of the σ-modification
towards Θ̂(0), projection θ̂ ≥ 0.1), and the test suite checks that the page is what the code
gives now. `servolab reproduce --out figures` writes the figures and a `summary.json` with the
final estimates and errors. Settling times are `servolab.sweeps.settling_time` (the first time
after which an estimate stays within the band, relative to the true value); ‖H1‖ is
`Result.H1`. The course notebooks draw the same runs: notebook 2 (Fig. 1), 3 (Fig. 2 and the
σ-modification), 4 (the finite-time law), 5 (excitation), 8 (section VI).

## Fig. 1: constant parameters (sim-a, section V-A)

True Θ = [K2/J, Tl/J, α1/J, α2/J, α3/J, θ] = [2, 1, 0, 0.7, 0.8, 10]; 15 s, x_d = 0.1 sin 2πt.

{fig1_table}

What this shows:

- **The proposed law (21) and the finite-time law (31) learn θ = K1/J and Tl/J.** θ̂ enters the
  1 % band within {theta_band_ms}, because θ multiplies u, the strongest signal in Ψ. Tl/J
  takes {tl_band_s} to its 1 % band. The tracking error stays below {e1_after_05} rad after
  0.5 s.
- **The gradient law (25) ends {gradient_off} off in θ̂** ({gradient_theta} instead of 10) and
  is still creeping at 15 s: its only learning signal is s, which the feedback keeps small. It
  still tracks to {gradient_rms} rad (RMS after 1 s).
- **σ- and e-modification stay near the preset values** Θ̂(0) = [0, 0, 0, 0, 0, 5] with the
  leak towards Θ̂(0) (the reading that matches the paper's text).
- **"The FT law achieves the best convergence speed" holds for Tl/J and ‖H1‖ only, and depends
  on δ.** With δ = 0.05 it reaches the 5 % band of Tl/J first ({ft_tl5} against {pr_tl5}); it
  {ft_first_1pc} first to the 1 % band. With δ = 0.02 (which needs h = 1e-4 s) it is first to
  1 % ({sharp_tl1} against {pr_tl1}), and its ‖H1‖ is at most {h1_ratio} times (21)'s at 0.5 s
  and 1 s. For θ̂ both laws take a few tens of milliseconds.
- **No law learns K2/J and α3/J separately**, nor α1/J and α2/J. (21) ends at
  K2/J = {pr_k2}, α3/J = {pr_a3} (ratio {pr_ratio} = Γ11/Γ55), α1/J = {pr_a1},
  α2/J = {pr_a2}. See the next section.

## Excitation: section V's regressor is not PE

Ψ holds −x2 twice (φ1's −x2 and the viscous column of −φ2), so P1(e1 − e5) = 0 at every instant:
Lemma 2's test fails for every reference.

- sim-a, proposed law, σ1 = 1e-4: |λmin(P1)| < {lam_max_late} after 0.5 s, zero up to
  round-off (it can print slightly negative), and the test passes on {pass_pc} of those
  samples. With the two identical columns merged (`analysis.pe_test`), P1 passes from
  t = {merged_from} on, with λmin = {merged_end} at the end, {merged_rel} of the largest
  eigenvalue.
- Only the sum K2/J + α3/J is identifiable. Every gradient-type law splits it in the ratio
  Γ11 : Γ55 from Θ̂(0) = 0. With the paper's Γ = diag(25, 5, 5, 5, 10, 5) the split is 2.5 : 1,
  which happens to be 2 : 0.8. With Γ11 = Γ55 = 10 the proposed law ends at {equal_k2} and
  {equal_a3}. The sum is {pr_sum} rather than 2.8 because the nearly collinear friction
  columns tanh(100 x2) − tanh(x2) and tanh(1000 x2) (cosine {friction_cos} in P1 at 15 s) take
  a share of the −x2 signal.
- The reduced regressor of section VI (`basis="reduced"`, one column for (K2 + α3)/J,
  Γ = diag(25, 5, 5, 5, 5)) is PE from {reduced_from} (λmin = {reduced_end} at the end). The
  proposed law then ends at {reduced_est}. The friction pair is still weakly excited.
- DREM (`law="drem"`, not in the paper) merges the identical columns and mixes the rest. It ends
  at the least-squares sum {drem_sum}, with α1/J = {drem_a1} and α2/J = {drem_a2}, and it
  reaches 2 % of 2.8 in {drem_sum_2pc}. Its θ̂ takes {drem_theta_1pc} to the 1 % band, against
  {pr_theta_1pc} for (21).

## Fig. 2: parameter jump and noise (sim-b, section V-B)

At t = 3 s, J goes from 0.1 to 0.125 kg m², KE from 0.2 to 0.25, Tl from 0.1 to 0.1875, Tc from
0.07 to 0.0625 and B from 0.08 to 0.1, so Θ jumps from [2, 1, 0, 0.7, 0.8, 10] to
[2, 1.5, 0, 0.5, 0.8, 8]. On top of that, uniform noise of amplitude 0.01 rad is added to the
measured position (seed 0). Band times are counted from the jump.

{fig2_table}

The proposed law follows the jump within one to two seconds. The delay is set by the memory
1/l = 1 s of P1 and Q1, which still hold data of the old plant. The σ-modification stays bounded
but does not converge. The noise barely moves the estimates: the filters (13)–(14) average it.
Notebook 3 sweeps the noise amplitude and the seed.

## The σ-modification as printed

(27) leaks towards zero, Θ̂ = e^(−κΓt) Θ̂(0) when s = 0, while (10) divides by θ̂:

- without projection, sim-a diverges: θ̂ falls from 5 to {sp_theta_01} in 0.1 s and crosses
  zero soon after, where (10) is singular. From there on the run is chaotic (the divisor is
  floored at `theta_floor`) and it raises `SimulationDiverged` when a state passes
  `divergence_bound`, before {sp_div_before} at h = 2e-4 and at 5e-5, at a time that depends
  on the step (the digits depend on the machine's round-off too);
- with the projection θ̂ ≥ 0.1 the noise-free sim-a runs, with θ̂ on the bound ({sp_bound} at
  15 s, a hundred times below the true 10) and e1 RMS {sp_rms} rad;
- with the noise of sim-b the loop gain 1/θ̂, {sb_gain} times too large after 5 s, amplifies the
  noise: |u| reaches {sb_u} and e1 RMS is {sb_rms} rad. Halving the step moves Θ̂(15) by
  {sb_halve}.

The reproduction (`servolab reproduce`, Fig. 2) therefore uses the leak towards Θ̂(0)
(`sigma_target="initial"`). `sigma_target="zero"` gives (27) as printed.

## Theorem 2's settling time

For a case where the ideal-case assumptions hold (friction exactly model (4), the reduced
regressor, x2(0) = 0, δ = 0, sgn(s)), V of (34) is evaluated from t0 = 0.5 s along the run
(notebook 4 draws it). With the corrected constant
μ1 = min{{√2 k2, √2 σ1 κ / √λmax(Γ⁻¹)}} the bound is T ≈ {thm_T}, with
σ1 = min λmin(P1) = {thm_sigma1} after t0. The printed constant would give about
{thm_T_printed}. The fixed-step simulation does not reach V = 0 by T. V stalls near
{thm_stall_2e4} at 15 s with h = 2e-4 s and {thm_stall_1e4} with h = 1e-4 s: the discontinuous
law chatters in a layer whose width scales with h, and the weakly excited direction then
converges slowly. "Finite time" is a property of the continuous-time law.

## Section VI: the turntable experiments (Fig. 4–6 analogues)

Sampled-data simulation (`servolab.reproduction.experiments`): continuous plant with the
section V values, Stribeck friction and a position ripple; zero-order hold at 100 Hz; 10 000-count
encoder; one sample of command delay; 10 V limit; speed from Levant's differentiator; 20 s. The
table gives the RMS of e1 over the last 3 s, in rad:

| experiment | PID | (10) + σ-modification (27) | (10) + proposed (21) |
|---|---:|---:|---:|
{vi_table}

The paper's ordering holds in every experiment: PID is worst and (21) best. Here (21) beats (27)
by a factor of {vi_factor}, more than the paper's "slightly". The estimates do not converge,
unlike the paper's Fig. 4(c): θ̂ ends between {vi_theta} (nominal 10) for both adaptive laws.
With l = 10, P1 remembers only 0.1 s of these slow references, and λmin(P1) ends between
{vi_lam} (Lemma 2: not PE). Against the emulated rig in real time (notebook 8, exp-1, 6–8 s),
the errors agree with the simulation up to the effect of late commands on a loaded machine.

**The band on u (Fig. 5(b), 6(b)).** The paper's control signals are smooth; here u carries a
band at the 100 Hz rate. It comes from the speed the controller uses, Levant's differentiator of
the quantised encoder reading: in exp-2 with (21) the band (the RMS of u's second difference
over √6, after 2 s) is {band_default} with that speed and {band_exact} with the true speed.

## What is not reproduced, and why

- Fig. 3 of the paper is the diagram of its turntable test rig (section VI): a drawing of
  hardware, with nothing to compute, so `servolab reproduce` writes fig1, fig2 and fig4-fig6
  but no fig3 (its `index.md` says so too).
- The section VI runs used a physical turntable. Servolab's rig is an emulator whose plant is an
  assumption (the section V servo plus Stribeck friction, a ripple torque and encoder
  quantisation), so those figures show the method, not the paper's data.
- The paper prints four entries of Γ for the five parameters of section VI. Servolab reads
  Γ = diag(2, 1, 1, 2, 1) (`docs/scenarios.md`).
- The jump of section V-B is given only as new values of Θ. The physical reading above is
  servolab's choice (`servolab/scenarios.py`).
- The true values of the friction weights are approximate: model (4) with β = (100, 1, 1000)
  cannot represent sgn(q̇) or the Stribeck curve exactly.
"""


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
