"""``simulate(scenario, engine)``: one closed-loop run through an engine, as a Result."""

from __future__ import annotations

import warnings

import numpy as np

from servolab import engine as fast
from servolab.errors import ScenarioError, SimulationDiverged
from servolab.params import Scenario
from servolab.result import Result

ENGINES = ("fast", "blocks")


def simulate(scenario: Scenario, engine: str = "fast") -> Result:
    """Simulate ``scenario`` and return its :class:`~servolab.result.Result`.

    Parameters
    ----------
    scenario : Scenario
        From :func:`servolab.scenarios.get` (or built directly).
    engine : {"fast", "blocks"}
        ``"fast"``: the compiled fused right-hand side with fixed-step RK4
        (:mod:`servolab.engine`). ``"blocks"``: the python-control blocks joined by
        ``interconnect`` and ``ct.input_output_response`` (RK45 at the scenario's
        ``rtol``, ``atol``, ``max_step``); slow, for teaching and cross-checks.

    Raises
    ------
    SimulationDiverged
        If a state becomes non-finite or exceeds ``scenario.divergence_bound``; the
        message says when and in which signal.
    """
    if not isinstance(scenario, Scenario):
        raise TypeError(f"scenario must be a servolab Scenario, not {type(scenario).__name__}")
    if engine == "fast":
        return _simulate_fast(scenario)
    if engine == "blocks":
        return _simulate_blocks(scenario)
    raise ScenarioError(f"engine={engine!r} is not known; choose one of {list(ENGINES)}")


def _n_plant(sc: Scenario) -> int:
    return 3 if sc.has_armature else 2


def _from_states(sc: Scenario, eng: str, t, X, sig, psi) -> Result:
    """Build a Result from the closed-loop state samples in the fast engine's layout."""
    p = sc.n_params
    lay = fast.state_layout(_n_plant(sc), p)
    n = t.size
    return Result(
        scenario=sc,
        engine=eng,
        t=t,
        q=X[:, 0].copy(),
        qdot=X[:, 1].copy(),
        q_ref=sig["q_ref"],
        q_meas=sig["q_meas"],
        u=sig["u"],
        s=sig["s"],
        theta_hat=X[:, lay["theta_hat"]].copy(),
        psi=psi,
        psi_f=X[:, lay["psi_f"]].copy(),
        x2f=X[:, lay["x2f"]][:, 0].copy(),
        P1=X[:, lay["P1"]].reshape(n, p, p).copy(),
        Q1=X[:, lay["Q1"]].copy(),
        extra={"i_a": X[:, 2].copy()} if sc.has_armature else {},
    )


def _raise_diverged(sc: Scenario, time: float, index: int, value: float, reason: str):
    name = fast.state_names(_n_plant(sc), sc.n_params)[index]
    raise SimulationDiverged(time, name, value, reason)


def _simulate_fast(sc: Scenario) -> Result:
    packed = fast.pack(sc)
    x0 = fast.initial_state(sc)
    every = int(round(sc.sample_dt / sc.rk4_step))
    X, S, PSI, status, t_bad, i_bad, v_bad, n_redone = fast.integrate(
        x0,
        sc.t_final,
        sc.rk4_step,
        every,
        sc.divergence_bound,
        sc.refine_band,
        sc.refine_substeps,
        sc.rk4_tol,
        packed.model(),
    )
    if status:
        reason = (
            "became non-finite"
            if status == 1
            else f"exceeded divergence_bound={sc.divergence_bound:g}"
        )
        _raise_diverged(sc, t_bad, i_bad, v_bad, reason)
    t = np.arange(X.shape[0]) * sc.sample_dt
    sig = {name: S[:, j].copy() for j, name in enumerate(fast.SIGNALS)}
    result = _from_states(sc, "fast", t, X, sig, PSI)
    result.extra["steps_redone"] = int(n_redone)  # for their error estimate (engine.integrate)
    return result


def _simulate_blocks(sc: Scenario) -> Result:
    import control as ct  # python-control (and scipy.signal, matplotlib) load on first use

    from servolab import blocks

    sys = blocks.closed_loop(sc)
    perm = blocks.state_permutation(sc)
    x0_blocks = blocks.initial_state(sc)
    n_out = int(round(sc.t_final / sc.sample_dt)) + 1
    t = np.linspace(0.0, sc.t_final, n_out)
    bound = sc.divergence_bound

    def blow_up(_t, y):
        m = np.max(np.abs(y))
        return bound - m if np.isfinite(m) else -1.0

    blow_up.terminal = True
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # solve_ivp stopped by the event
        resp = ct.input_output_response(
            sys,
            t,
            0.0,
            x0_blocks,
            solve_ivp_method="RK45",
            solve_ivp_kwargs={
                "rtol": sc.rtol,
                "atol": sc.atol,
                "max_step": sc.max_step,
                "events": blow_up,
            },
            return_x=True,
        )
    Xb = np.atleast_2d(resp.states).T
    ok = resp.success if hasattr(resp, "success") else True
    if not ok or Xb.shape[0] < n_out or not np.all(np.isfinite(Xb)):
        bad = np.flatnonzero(~np.isfinite(Xb).all(axis=1) | (np.abs(Xb) > bound).any(axis=1))
        k = int(bad[0]) if bad.size else Xb.shape[0] - 1
        j = int(np.argmax(np.where(np.isfinite(Xb[k]), np.abs(Xb[k]), np.inf)))
        X = np.empty_like(Xb[k : k + 1])
        X[0, perm] = Xb[k]
        jj = int(perm[j])
        _raise_diverged(
            sc,
            float(resp.time[min(k, resp.time.size - 1)]),
            jj,
            X[0, jj],
            "non-finite or beyond divergence_bound (blocks engine)",
        )
    X = np.empty_like(Xb)
    X[:, perm] = Xb
    out = {name: resp.outputs[i] for i, name in enumerate(resp.output_labels)}
    p = sc.n_params
    psi = np.empty((n_out, p))
    params = sys.syslist[blocks.SUBSYSTEMS.index("filters")].params
    for i in range(n_out):  # the regressor at the applied input, as the filters block sees it
        psi[i] = blocks.regressor_of(np.array([out["q"][i], X[i, 1], out["u"][i]]), params)
    sig = {"q_ref": out["q_ref"], "q_meas": out["q"], "s": out["s"], "u": out["u"]}
    return _from_states(sc, "blocks", t, X, sig, psi)
