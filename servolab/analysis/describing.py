"""Describing-function study of the friction in the PID loop of section VI.

The friction torque w = N(v) of the plant is isolated as the one nonlinearity, a
memoryless odd function of the speed v; everything else (plant (3) with its viscous
term, the PID of section VI-C, optionally a loop delay) is the linear part. A torque
w enters (3) as the voltage -w / K1, so with P_v the plant from u to v and L the PID
loop broken at the plant input (:func:`servolab.analysis.margins.loop_transfer`):

    v = -H(s) w,   H(s) = P_v(s) / (K1 (1 + L(s) D(s))),

D(s) a Pade approximation of the loop delay (a sampled controller with a zero-order
hold delays by about T/2, a computation delay of d samples by d T more). Harmonic
balance 1 + N(a) H(j omega) = 0 predicts a limit cycle of speed amplitude a at omega
where H(j omega) meets -1/N(a); python-control's ``describing_function_response``
finds these intersections. For Coulomb friction N(a) = 4 Tc / (pi a) is real and
positive: -1/N(a) sweeps the negative real axis, so only a crossing of H(j omega) with
the negative real axis can give a limit cycle.

A limit cycle is called stable (observable) when the loop with the equivalent gain
N(a) is stable for an amplitude slightly above a and unstable slightly below
(the amplitude returns to a after a perturbation).
"""

from __future__ import annotations

import math
import warnings

import control as ct
import numpy as np

from servolab.analysis.margins import loop_components, loop_transfer
from servolab.data.scenario import Scenario
from servolab.kernels import friction as frk


class CoulombFriction(ct.DescribingFunctionNonlinearity):
    """Coulomb friction Tc sgn(v) of the speed v, with N(a) = 4 Tc / (pi a)."""

    def __init__(self, tc: float):
        super().__init__()
        self.tc = float(tc)

    def __call__(self, v: float) -> float:
        """Friction torque at speed ``v`` (the kernel :func:`coulomb_viscous`, B = 0)."""
        return frk.coulomb_viscous(float(v), self.tc, 0.0, 0.0)

    def _isstatic(self) -> bool:
        return True

    def describing_function(self, A: float) -> complex:
        """4 Tc / (pi A): the first harmonic of Tc sgn(A sin wt) over A."""
        return 4.0 * self.tc / (math.pi * A)


class StribeckFriction(ct.DescribingFunctionNonlinearity):
    """Stribeck friction (Tc + (Ts - Tc) exp(-(v/vs)^2)) sgn(v) (viscous part excluded).

    Its describing function is computed numerically by ``ct.describing_function``.
    """

    def __init__(self, tc: float, ts: float, vs: float):
        super().__init__()
        self.tc, self.ts, self.vs = float(tc), float(ts), float(vs)

    def __call__(self, v: float) -> float:
        """Friction torque at speed ``v`` (the kernel :func:`stribeck`, B = 0)."""
        return frk.stribeck(float(v), self.tc, self.ts, self.vs, 0.0, 0.0)

    def _isstatic(self) -> bool:
        return True

    def describing_function(self, A: float) -> complex:
        """Numerical first harmonic (``ct.describing_function`` on the plain function)."""
        return complex(np.squeeze(ct.describing_function(lambda v: self(v), A, try_method=False)))


def loop_delay(scenario: Scenario) -> float:
    """Delay of the sampled loop: T/2 (zero-order hold) + delay_samples T [s]."""
    T = scenario.sample_period
    return 0.5 * T + scenario.delay_samples * T if T > 0 else 0.0


def friction_free(scenario: Scenario) -> Scenario:
    """``scenario`` with its Coulomb/Stribeck friction removed (viscous B kept)."""
    return scenario.replace(friction="coulomb-viscous", Tc=0.0, friction_width=0.0)


def friction_loop(
    scenario: Scenario, delay: float = 0.0, pade_order: int = 6
) -> ct.TransferFunction:
    """H(s) of the module docstring: friction torque -> speed, loop closed without friction.

    Linearised at rest (q = x_d = ``ref_offset``, v = 0) with the scenario's controller
    and frozen true Theta; ``delay`` > 0 [s] puts a Pade approximation of that order
    in the control path. Named ``friction_loop[<scenario>]``: input ``T_f``, the
    friction torque [N m], output ``qdot`` [rad/s].
    """
    sc = friction_free(scenario).replace(ref_amplitude=0.0)
    P, _ = loop_components(sc, qdot0=0.0)
    L = loop_transfer(sc, qdot0=0.0)
    if delay > 0:
        num, den = ct.pade(delay, pade_order)
        L = L * ct.tf(num, den)
    K1 = sc.KT / sc.Ra
    H = ct.minreal(ct.tf(P[1, 0]) / (K1 * (1 + L)), verbose=False)
    return ct.tf(H.num, H.den, name=f"friction_loop[{scenario.name}]", inputs=["T_f"],
                 outputs=["qdot"])  # fmt: skip


def nonlinearity_of(scenario: Scenario, kind: str = "coulomb") -> ct.DescribingFunctionNonlinearity:
    """The scenario's friction without its viscous part: ``'coulomb'`` or ``'stribeck'``."""
    if kind == "coulomb":
        return CoulombFriction(scenario.Tc)
    if kind == "stribeck":
        return StribeckFriction(scenario.Tc, scenario.Ts, scenario.vs)
    raise ValueError(f"kind={kind!r}: choose 'coulomb' or 'stribeck'")


def _equivalent_gain_stable(H: ct.TransferFunction, gain: complex) -> bool:
    poles = ct.poles(ct.feedback(H, float(np.real(gain))))
    return bool(np.all(np.real(poles) < 0.0))


def limit_cycles(
    scenario: Scenario,
    kind: str = "coulomb",
    delay: float | None = None,
    amplitudes: np.ndarray | None = None,
    omega: np.ndarray | None = None,
) -> list[dict[str, float]]:
    """Limit cycles predicted by the describing function for the scenario's loop.

    Parameters
    ----------
    scenario : Scenario
        For section VI: ``scenarios.get("exp-1", controller="pid")``.
    kind : {"coulomb", "stribeck"}
        The friction nonlinearity.
    delay : float, optional
        Loop delay [s] (default :func:`loop_delay`: 0 for a continuous controller).
    amplitudes, omega : ndarray, optional
        Speed amplitudes [rad/s] and frequencies [rad/s] searched (default 300
        amplitudes from 1e-6 to 10 and 1000 frequencies from 0.01 to about 3162, about
        180 per decade: python-control refines each intersection it finds, and a grid
        four times as fine gives the same cycles to six digits at a quarter of the speed).

    Returns
    -------
    list of dict
        One per intersection: ``speed_amplitude`` a [rad/s], ``omega`` [rad/s],
        ``frequency_hz``, ``position_amplitude`` a / omega [rad], ``stable``.
    """
    d = loop_delay(scenario) if delay is None else float(delay)
    H = friction_loop(scenario, d)
    F = nonlinearity_of(scenario, kind)
    A = np.logspace(-6, 1, 300) if amplitudes is None else np.asarray(amplitudes)
    w = np.logspace(-2, 3.5, 1000) if omega is None else np.asarray(omega)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # "not able to refine result"
        resp = ct.describing_function_response(H, F, A, omega=w)
    rows = []
    for a, om in resp.intersections or []:
        if d > 0 and om * d > 2.0 * (len(ct.pade(d, 6)[0]) - 1) / 3:
            continue  # beyond the band where the Pade approximation follows the delay
        up = _equivalent_gain_stable(H, F.describing_function(a * 1.05))
        down = _equivalent_gain_stable(H, F.describing_function(a / 1.05))
        rows.append(
            {
                "speed_amplitude": float(a),
                "omega": float(om),
                "frequency_hz": float(om / (2 * math.pi)),
                "position_amplitude": float(a / om),
                "stable": bool(up and not down),
            }
        )
    return sorted(rows, key=lambda r: r["omega"])


def negative_real_crossings(
    H: ct.TransferFunction, omega: np.ndarray | None = None
) -> list[tuple[float, float]]:
    """Frequencies where H(j omega) crosses the negative real axis, with Re H there.

    For a real, positive N(a) these are the only candidates for a limit cycle.
    """
    w = np.logspace(-3, 4, 20000) if omega is None else np.asarray(omega)
    h = H(1j * w)
    out = []
    for i in np.flatnonzero(np.sign(h.imag[:-1]) != np.sign(h.imag[1:])):
        if h.real[i] < 0:
            out.append((float(w[i]), float(h.real[i])))
    return out
