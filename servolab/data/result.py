"""The result of one closed-loop run, the same for every engine."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np

from servolab.data import layout as md
from servolab.data.scenario import Scenario
from servolab.data.signal_names import matrix, vector
from servolab.errors import ScenarioError
from servolab.kernels import excitation, filters

#: What :meth:`Result.to_timeresponse` carries as outputs by default (a readable plot).
PLOT_OUTPUTS = ("q", "q_ref", "e1", "u")
#: The outputs of ``blocks.closed_loop`` (the vector ``theta_hat[i]`` last).
LOOP_OUTPUTS = ["q", "qdot", "q_meas", "q_ref", "u", "s", "theta_hat"]
#: Significant digits of reported estimates and of metrics (errors, norms, voltages).
ESTIMATE_DIGITS = 6
METRIC_DIGITS = 4
#: Significant digits of true values: enough for every value, none of the float noise
#: (0.07 / 0.1 = 0.7000000000000001).
TRUE_DIGITS = 12


def sig(value: float | None, digits: int) -> float | None:
    """``value`` rounded to ``digits`` significant digits; None for None or NaN."""
    if value is None:
        return None
    x = float(value)
    if math.isnan(x):
        return None
    if math.isinf(x) or x == 0.0:
        return x
    return float(f"{x:.{digits}g}")


@dataclass(eq=False)
class Result:
    """Sampled signals of one run (SI units); arrays share the time axis ``t``.

    Attributes
    ----------
    scenario : Scenario
        What was simulated.
    engine : str
        ``"fast"``, ``"blocks"`` or ``"sampled"``.
    t, q, qdot, q_ref, q_meas, u, s : ndarray, shape (n,)
        Time [s], true position [rad] and speed [rad/s], reference, measured position,
        control voltage [V] and the control error s (5) as the controller saw it.
    theta_hat, psi, psi_f, Q1 : ndarray, shape (n, p)
        Estimates, regressor (12), filtered regressor (13) and Q1 (14).
    x2f : ndarray, shape (n,)
        Filtered speed (13).
    P1 : ndarray, shape (n, p, p)
        The matrix P1 of (14).
    """

    scenario: Scenario
    engine: str
    t: np.ndarray
    q: np.ndarray
    qdot: np.ndarray
    q_ref: np.ndarray
    q_meas: np.ndarray
    u: np.ndarray
    s: np.ndarray
    theta_hat: np.ndarray
    psi: np.ndarray
    psi_f: np.ndarray
    x2f: np.ndarray
    P1: np.ndarray
    Q1: np.ndarray
    extra: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def from_states(
        cls,
        scenario: Scenario,
        engine: str,
        t: np.ndarray,
        X: np.ndarray,
        signals: dict[str, np.ndarray],
        psi: np.ndarray,
    ) -> Result:
        """The Result of a run from its closed-loop states in :mod:`servolab.data.layout`'s layout.

        ``X`` is (n, state size) with rows at ``t``; ``signals`` holds ``q_ref``,
        ``q_meas``, ``u`` and ``s``; ``psi`` the regressor (n, p). Every engine builds its
        Result here. The state arrays of the Result are views of ``X`` (no copy: the
        Result keeps ``X`` and holds nothing twice).
        """
        n_plant, p, n = md.n_plant(scenario), scenario.n_params, t.size
        lay = md.state_layout(n_plant, p)
        return cls(
            scenario=scenario,
            engine=engine,
            t=t,
            q=X[:, 0],
            qdot=X[:, 1],
            q_ref=signals["q_ref"],
            q_meas=signals["q_meas"],
            u=signals["u"],
            s=signals["s"],
            theta_hat=X[:, lay["theta_hat"]],
            psi=psi,
            psi_f=X[:, lay["psi_f"]],
            x2f=X[:, lay["x2f"]][:, 0],
            P1=X[:, lay["P1"]].reshape(n, p, p),
            Q1=X[:, lay["Q1"]],
            extra=({"i_a": X[:, 2]} if n_plant == 3 else {})
            | ({"e_int": X[:, lay["e_int"]][:, 0]} if scenario.controller_name == "pid" else {}),
        )

    @property
    def e1(self) -> np.ndarray:
        """True tracking error e1 = q - x_d [rad] (eq. 5)."""
        return self.q - self.q_ref

    @property
    def param_names(self) -> list[str]:
        """Names of the columns of ``theta_hat`` in the paper's order."""
        return self.scenario.param_names

    @cached_property
    def theta_true(self) -> np.ndarray:
        """True Theta at each sample (it changes at the scenario's jump time)."""
        sc = self.scenario
        before, after = sc.true_theta(), sc.true_theta(after_jump=True)
        return np.where((self.t >= sc.jump_time)[:, None], after, before)

    @cached_property
    def H1(self) -> np.ndarray:
        """Leakage H1 = P1 Theta_hat - Q1 (15) at each sample."""
        out = np.empty_like(self.Q1)
        for i in range(self.t.size):
            filters.leakage(self.P1[i], self.Q1[i], self.theta_hat[i], out[i])
        return out

    @cached_property
    def pe_margin(self) -> np.ndarray:
        """lambda_min(P1) at each sample, the excitation test of Lemma 2.

        :func:`servolab.kernels.excitation.pe_margin` of every sample, computed along the
        run by :func:`~servolab.kernels.excitation.pe_margins` (warm-started inverse
        iteration, each value certified to within 64 round-offs of trace(P1); LAPACK's
        ``eigh`` for the samples it cannot certify; NaN where P1 is not finite).
        """
        return excitation.pe_margins(self.P1)

    def at(self, time: float) -> int:
        """Index of the sample nearest to ``time``."""
        return int(
            np.clip(np.rint((time - self.t[0]) / (self.t[1] - self.t[0])), 0, self.t.size - 1)
        )

    def e1_rms(self, after: float = 1.0) -> float:
        """RMS of the true tracking error over ``t >= after``."""
        e = self.e1[self.t >= after]
        return float(np.sqrt(np.mean(e * e))) if e.size else float("nan")

    def summary(self) -> dict[str, Any]:
        """The run in a few numbers (what ``servolab simulate --json`` writes).

        Keys: ``scenario`` (its name), ``law``, ``controller``, ``engine``, ``t_final`` [s],
        ``samples``; the metrics ``e1_rms_after_1s`` and ``e1_max_abs_after_1s`` [rad],
        ``u_max_abs`` and ``u_max_abs_after_1s`` [V] (the first is set by the start-up
        transient); for an adaptive controller also ``param_names``,
        ``theta_hat_final``, ``theta_true_final`` (the paper's order) and
        ``lambda_min_P1_final`` (Lemma 2's excitation test; round-off makes it about
        +-1e-16 when P1 is singular). A PID run has no estimates to report. Estimates are
        rounded to 6 significant digits, metrics to 4, true values to 12.
        """
        sc = self.scenario
        late = self.t >= 1.0
        out: dict[str, Any] = {
            "scenario": sc.name,
            "law": None if sc.controller_name == "pid" else sc.law,
            "controller": sc.controller_name,
            "engine": self.engine,
            "t_final": sig(self.t[-1], TRUE_DIGITS),
            "samples": int(self.t.size),
            "e1_rms_after_1s": sig(self.e1_rms(1.0), METRIC_DIGITS),
            "e1_max_abs_after_1s": sig(np.max(np.abs(self.e1[late]), initial=0.0), METRIC_DIGITS),
            "u_max_abs": sig(np.max(np.abs(self.u)), METRIC_DIGITS),
            "u_max_abs_after_1s": sig(np.max(np.abs(self.u[late]), initial=0.0), METRIC_DIGITS),
        }
        if sc.controller_name != "pid":
            out["param_names"] = self.param_names
            out["theta_hat_final"] = [sig(v, ESTIMATE_DIGITS) for v in self.theta_hat[-1]]
            out["theta_true_final"] = [sig(v, TRUE_DIGITS) for v in self.theta_true[-1]]
            out["lambda_min_P1_final"] = sig(self.pe_margin[-1], METRIC_DIGITS)
        return out

    def signals(self) -> dict[str, np.ndarray]:
        """Every signal of the run under its name of :mod:`servolab.data.signal_names` (1-D arrays).

        The outputs of ``blocks.closed_loop`` (``q``, ``qdot``, ``q_meas``, ``q_ref``,
        ``u``, ``s``, ``theta_hat[i]``), ``e1``, ``psi[i]`` and the states (``x2f``,
        ``psi_f[i]``, ``P1[k]``, ``Q1[i]``[, ``i_a``]).
        """
        p = self.scenario.n_params
        out = {"q": self.q, "qdot": self.qdot}
        if "i_a" in self.extra:
            out["i_a"] = self.extra["i_a"]
        out |= {"q_meas": self.q_meas, "q_ref": self.q_ref, "u": self.u, "s": self.s}
        out |= {"e1": self.e1, "x2f": self.x2f}
        for name, arr in (("theta_hat", self.theta_hat), ("psi", self.psi),
                          ("psi_f", self.psi_f), ("Q1", self.Q1)):  # fmt: skip
            out |= dict(zip(vector(name, p), arr.T, strict=True))
        out |= dict(zip(matrix("P1", p), self.P1.reshape(-1, p * p).T, strict=True))
        return out

    def to_timeresponse(self, outputs: Sequence[str] | str = PLOT_OUTPUTS):
        """The run as a python-control ``TimeResponseData`` (named signals, SI units).

        Parameters
        ----------
        outputs : sequence of str or ``"all"``
            The signals to carry as outputs, by their names of :mod:`servolab.data.signal_names`
            (:meth:`signals`; ``"theta_hat"`` stands for every ``theta_hat[i]``). The
            default, ``q``, ``q_ref``, ``e1``, ``u``, is what ``ct.time_response_plot``
            shows readably; ``"all"`` takes the outputs of ``blocks.closed_loop`` and
            ``e1``.

        Returns
        -------
        control.TimeResponseData
            No inputs (the run, like ``blocks.closed_loop(sc)``, is self-contained);
            the states of ``closed_loop(scenario)``, under its names and in its order
            (``q``, ``qdot``, ``x2f``, ``psi_f[i]``, ``P1[k]``, ``Q1[i]``,
            ``theta_hat[i]``, the PID's ``e_int``): ``tr.states[:, k]`` is an initial
            state of ``closed_loop``; ``params``
            the blocks' named values of the scenario. It unpacks as ``t, y``, as
            ``ct.input_output_response``'s does; ``.to_pandas()`` and
            ``ct.time_response_plot`` take it as python-control's own responses.
        """
        import control as ct

        from servolab.blocks import PARAMS

        sig = self.signals()
        p = self.scenario.n_params
        if isinstance(outputs, str):
            outputs = LOOP_OUTPUTS + ["e1"] if outputs == "all" else [outputs]
        names = [n for o in outputs for n in (vector(o, p) if o == "theta_hat" else [o])]
        bad = [n for n in names if n not in sig]
        if bad or not names:
            raise ScenarioError(
                f"to_timeresponse outputs={list(outputs)!r}: {bad or 'none'} not known; "
                f"choose from {list(sig)} (or 'theta_hat', 'all')"
            )
        n_plant = md.n_plant(self.scenario)
        sc = self.scenario
        # closed_loop's states, in its order (the PID's integral last): an X0 for it
        state_labels = list(np.array(md.state_names(n_plant, p))[md.block_order(sc)])
        if "e_int" in state_labels:
            sig = sig | {"e_int": self.extra["e_int"]}
        params = {f: getattr(sc, f) for fields in PARAMS.values() for f in fields}
        return ct.TimeResponseData(
            self.t,
            np.array([sig[n] for n in names]),
            states=np.array([sig[x] for x in state_labels]),
            output_labels=names,
            state_labels=state_labels,
            title=f"{sc.name}, law {sc.law} ({self.engine} engine)",
            sysname=sc.name,
            params=params,
            issiso=False,
            return_x=False,
        )

    def plot(self, outputs: Sequence[str] | str = PLOT_OUTPUTS, **kwargs):
        """``ct.time_response_plot`` of :meth:`to_timeresponse` ``(outputs)``; returns its
        ``ControlPlot``. ``kwargs`` go to ``ct.time_response_plot``."""
        import control as ct

        return ct.time_response_plot(self.to_timeresponse(outputs), **kwargs)

    def to_pandas(self):
        """A ``pandas.DataFrame`` indexed by time with every scalar signal and estimate."""
        import pandas as pd

        data = {
            "q": self.q,
            "qdot": self.qdot,
            "q_ref": self.q_ref,
            "q_meas": self.q_meas,
            "e1": self.e1,
            "s": self.s,
            "u": self.u,
            "pe_margin": self.pe_margin,
        }
        for j, name in enumerate(self.param_names):
            data[f"theta_hat[{name}]"] = self.theta_hat[:, j]
            data[f"theta_true[{name}]"] = self.theta_true[:, j]
        return pd.DataFrame(data, index=pd.Index(self.t, name="t"))
