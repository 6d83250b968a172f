"""Numerical probes of the proofs' gaps, run with servolab's own ``simulate`` (fast engine).

Each probe returns a plain dictionary of numbers that :mod:`derivations.gaps` quotes in a
row's note; ``servolab`` is imported lazily (see :func:`derivations.crosscheck.servolab_available`).
Every probe is short: a few seconds at most with ``engine="fast"``.
"""

from __future__ import annotations

import functools

import numpy as np

#: section V's friction error bound eps_N = Tc/J (sim-a; 0.0625/0.125 = 0.5 after sim-b's jump)
EPS_N_SIM_A = 0.07 / 0.1
#: a reduced-basis copy of sim-a (the merged column K2/J + a3/J, as section VI does), where
#: P1 is positive definite and P1^-1 of Theorem 2 exists; Gamma drops sim-a's 10 of column 5
REDUCED = {"basis": "reduced", "theta0": (0.0, 0.0, 0.0, 0.0, 5.0), "gamma": (25, 5, 5, 5, 5)}


#: The fast engine's runs the pool compiles first, as (preset, overrides): since issue 38
#: one compiled function serves every law, controller and basis, the reduced basis's runs
#: too, so one entry, compiled by one process of the pool while the other checks symbols
#: (two entries had both processes compile the same function at once).
LOOPS: tuple[tuple[str, dict], ...] = (("sim-a", {}),)


def compile_loop(index: int) -> None:
    """Compile (or load from numba's cache) the loop of ``LOOPS[index]``, with a run of a
    few samples (``servolab.reproduction.provenance.short``, as ``reproduce`` warms up).

    ``derivations.report`` runs these first, side by side with the symbolic checks, so
    that no probe waits in the middle of its check for a compile in another process."""
    import servolab as sl
    from servolab.reproduction import provenance

    name, overrides = LOOPS[index]
    sl.simulate(provenance.short(sl.scenarios.get(name, **overrides)), engine="fast")


@functools.lru_cache(maxsize=32)
def run(name: str, **overrides):
    """One cached fast-engine run of preset ``name`` with ``overrides``: one compiled loop
    serves every run (:mod:`servolab.engines.fast`), which the pool compiles first
    (:data:`LOOPS`)."""
    import servolab as sl

    return sl.simulate(sl.scenarios.get(name, **overrides), engine="fast")


def paper_runs() -> dict[str, dict[str, float]]:
    """max |u| and max ||Psi|| along sim-a and sim-b (15 s) for laws (21), (25), (31)."""
    out = {}
    for name in ("sim-a", "sim-b"):
        for law in ("proposed", "gradient", "finite-time"):
            r = run(name, law=law)
            out[f"{name}/{law}"] = {
                "max_u": float(np.max(np.abs(r.u))),
                "max_psi": float(np.max(np.linalg.norm(r.psi, axis=1))),
                "min_theta": float(np.min(r.theta_hat[:, -1])),
                "theta_min": float(r.scenario.theta_min),
            }
    return out


def pole_probe(q0: float = 0.2, steps: tuple[float, float] = (1e-5, 1e-6)) -> dict[str, float]:
    """sim-a with the projection off and q(0) = ``q0``: theta_hat crosses 0 while the bracket
    of (10) does not, so u = bracket/theta_hat has a pole. Two step sizes: the crossing time
    and the bracket there agree, the largest sampled |u| before it grows with refinement."""
    out: dict[str, float] = {"q0": q0}
    for i, h in enumerate(steps):
        r = run(
            "sim-a",
            q0=q0,
            projection=False,
            t_final=0.002,
            rk4_step=h,
            sample_dt=1e-5,
            rk4_tol=1e-6,
        )
        th = r.theta_hat[:, -1]
        k = int(np.argmax(th <= 0.0)) if np.any(th <= 0.0) else -1
        out[f"crossed_{i}"] = float(k > 0)
        out[f"t_cross_{i}"] = float(r.t[k]) if k > 0 else float("nan")
        out[f"bracket_{i}"] = float(r.u[k - 1] * th[k - 1]) if k > 0 else float("nan")
        out[f"max_u_before_{i}"] = float(np.max(np.abs(r.u[:k]))) if k > 0 else float("nan")
    return out


def projection_probe(q0s: tuple[float, ...] = (0.1, 1.0, 2.0)) -> dict[str, float]:
    """With the projection (theta_hat >= theta_min = 0.1): max |u| over the first 20 ms from
    q(0) = q0, at a step of 1e-5 s (the default step is unstable there: u ~ 1e4 V)."""
    out = {}
    for q0 in q0s:
        r = run("sim-a", q0=q0, t_final=0.02, rk4_step=1e-5, sample_dt=1e-5, rk4_tol=1e-6)
        th = r.theta_hat[:, -1]
        out[f"max_u_q0={q0:g}"] = float(np.max(np.abs(r.u)))
        out[f"min_theta_q0={q0:g}"] = float(np.min(th))
        on = th <= r.scenario.theta_min
        out[f"t_bound_q0={q0:g}"] = float(r.t[np.argmax(on)]) if np.any(on) else float("nan")
    return out


def friction_error_probe() -> dict[str, float]:
    """max |eps| along sim-a with eps = (Tc/J)(tanh(b3 x2) - sgn(x2)) (section V's NN error)."""
    r = run("sim-a")
    sc = r.scenario
    eps = sc.Tc / sc.J * (np.tanh(sc.beta[2] * r.qdot) - np.sign(r.qdot))
    return {"max_eps": float(np.max(np.abs(eps))), "eps_N": sc.Tc / sc.J}


def gain_thresholds(t0: float = 0.5, **overrides) -> dict[str, float]:
    """Theorem 2's thresholds along the reduced-basis sim-a run with (30)/(31), t in [t0, 5].

    k2* = eps_N + |Delta'P1^-1 Psi|, kappa* = ||P1^-1 Gamma^-1 Delta*|| with Delta from
    Lemma 1 (Delta = H1 + P1 Theta~, exact here as x2(0) = 0), Delta' = -l Delta - Psi_f eps_f
    with eps_f = (x2 - x2f)/k - Theta'Psi_f (17), P1' = -l P1 + Psi_f Psi_f' (14).
    """
    settings = {**REDUCED, "law": "finite-time", "t_final": 5.0, **overrides}
    r = run("sim-a", **settings)
    sc = r.scenario
    th = r.theta_true[0]
    Delta = r.H1 + np.einsum("nij,nj->ni", r.P1, th - r.theta_hat)
    epsf = (r.qdot - r.x2f) / sc.k - r.psi_f @ th
    Ddot = -sc.l * Delta - r.psi_f * epsf[:, None]
    Pdot = -sc.l * r.P1 + np.einsum("ni,nj->nij", r.psi_f, r.psi_f)
    Gi = np.linalg.inv(sc.gamma_matrix)
    idx = np.arange(r.at(t0), r.t.size)
    # every sample at once (stacked matrices; the same products as one sample at a time)
    Pi = np.linalg.inv(r.P1[idx])
    D, psi = Delta[idx][:, None, :], r.psi[idx][:, :, None]
    k2s = EPS_N_SIM_A + np.abs((D @ Pi @ psi)[:, 0, 0])
    Ds = -Pi @ Pdot[idx] @ Pi @ D.transpose(0, 2, 1) + Pi @ Ddot[idx][:, :, None]
    kappas_a = np.linalg.norm((Pi @ Gi @ Ds)[:, :, 0], axis=1)
    lmin = np.linalg.eigvalsh(r.P1[idx])[:, 0]
    j = int(np.argmax(kappas_a))
    return {
        "k2": float(sc.k2),
        "kappa": float(sc.kappa),
        "t0": t0,
        "sup_k2_star": float(np.max(k2s)),
        "sup_kappa_star": float(kappas_a[j]),
        "median_kappa_star": float(np.median(kappas_a)),
        "share_kappa_violated": float(np.mean(kappas_a > sc.kappa)),
        "t_sup_kappa": float(r.t[idx[j]]),
        "qdot_at_sup": float(r.qdot[idx[j]]),
        "min_lambda_P1": float(np.min(lmin)),
        "max_Delta": float(np.max(np.abs(Delta[idx]))),
    }


def p1_singularity_probe() -> dict[str, float]:
    """sim-a (the paper's basis): largest lambda_min(P1)/lambda_max(P1) over the run, and
    lambda_min(P1(t)) of the reduced-basis copy at a few early times (P1(0) = 0)."""
    r = run("sim-a")
    lam = np.array([np.linalg.eigvalsh(P) for P in r.P1[1:]])
    out = {"max_ratio_sim_a": float(np.max(lam[:, 0] / lam[:, -1]))}
    red = run("sim-a", **REDUCED, law="finite-time", t_final=5.0)
    for t in (0.01, 0.1, 0.5, 1.0):
        out[f"lambda_min_reduced_t={t:g}"] = float(np.linalg.eigvalsh(red.P1[red.at(t)])[0])
    return out


def regularisation_probe() -> dict[str, float]:
    """sim-a with (30)/(31) as servolab integrates them (sat(s/w), sqrt(||H1||^2 + delta^2)):
    the smallest ||H1|| and |s| over [1, 15] s (exact finite time would reach 0 and stay)."""
    r = run("sim-a", law="finite-time")
    late = r.t >= 1.0
    nH = np.linalg.norm(r.H1[late], axis=1)
    return {
        "min_normH1": float(np.min(nH)),
        "median_normH1": float(np.median(nH)),
        "max_abs_s": float(np.max(np.abs(r.s[late]))),
        "delta": float(r.scenario.ft_delta),
        "width": float(r.scenario.switch_width),
    }


def null_direction_probe(**overrides) -> dict[str, float]:
    """Along sim-a (15 s, each law): v'Gamma^-1 Theta~ with v = e1 - e5, conserved in theory."""
    out = {}
    for law in ("proposed", "gradient", "finite-time"):
        r = run("sim-a", law=law, **overrides)
        g = np.diag(r.scenario.gamma_matrix)
        tt = r.theta_true - r.theta_hat
        c = tt[:, 0] / g[0] - tt[:, 4] / g[4]
        out[f"{law}_start"] = float(c[0])
        out[f"{law}_drift"] = float(np.max(np.abs(c - c[0])))
        out[f"{law}_err_sum"] = float(abs(tt[-1, 0] + tt[-1, 4]))
        out[f"{law}_err_1"] = float(abs(tt[-1, 0]))
    return out


__all__ = [
    "LOOPS",
    "compile_loop",
    "run",
    "paper_runs",
    "pole_probe",
    "projection_probe",
    "friction_error_probe",
    "gain_thresholds",
    "p1_singularity_probe",
    "regularisation_probe",
    "null_direction_probe",
    "EPS_N_SIM_A",
    "REDUCED",
]
