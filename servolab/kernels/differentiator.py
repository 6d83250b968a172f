"""Levant's robust exact differentiator and its sample-based form.

The paper's rig (section VI) has an encoder for the position and obtains the speed "via
the measured position by using a sliding mode observer [13], which has attractive FT
property". We use the arbitrary-order robust exact differentiator of Levant (2003) in
its non-recursive form; of order n it estimates f, f', ..., f^(n)::

    z_i' = -lam_{n-i} L^((i+1)/(n+1)) [z0 - f]^((n-i)/(n+1)) + z_{i+1},   i = 0 .. n-1
    z_n' = -lam_0 L [z0 - f]^0                                  ([x]^a = |x|^a sgn x)

where L bounds |f^(n+1)|. Parameters (Levant's): n = 1, (lam0, lam1) = (1.1, 1.5), the
super-twisting differentiator; n = 2, (lam0, lam1, lam2) = (1.1, 2.12, 2). Without noise
and for |f^(n+1)| <= L the estimates are exact after a finite time; with a noise of
size eps the error of z1 is of the order of L^(1/(n+1)) eps^(n/(n+1)).

Sampled at the period ``tau`` we use the homogeneous discretisation of Livne and Levant
(2014, "Proper discretization of homogeneous differentiators", Automatica 50): explicit
Euler of the equations above plus the Taylor terms z_j tau^(j-i) / (j-i)!, j >= i+2
(none for n = 1; z2 tau^2/2 in z0 for n = 2). It keeps the accuracy asymptotics of the
continuous differentiator (z1 error O(L tau^n) without noise), which plain Euler loses.

For n = 1 there is also the implicit (backward) Euler discretisation (Brogliato,
Polyakov and Efimov 2020; Koch and Reichhartinger 2019), :func:`levant_implicit_step`,
solved in closed form. It has no discretisation chattering (explicit Euler chatters with
an amplitude of lam0 L tau in z1, 0.22 rad/s at L = 20, tau = 0.01 s) and stays exact
on the signals the differentiator is exact for.

The turntable uses the implicit n = 1 differentiator (see ``docs/lab.md``): behind a
zero-order hold the position is C^1 with a bounded but jumping q'', exactly the class
of signals of the first-order differentiator (L >= |q''|). The second-order one needs
|q'''| <= L, which every voltage step violates; in the sampled loop its acceleration
estimate then lags the jumps and the controller goes unstable (shown in
``tests/engines/test_digital.py``).
"""

from __future__ import annotations

import numpy as np

from servolab._jit import kernel

#: Levant's parameters (lam_0, ..., lam_n) of the non-recursive differentiator of order n.
LAMBDAS = {1: (1.1, 1.5), 2: (1.1, 2.12, 2.0)}
#: Length of the state array z (room for order 2; order 1 leaves z[2] at zero).
N_STATES = 3


@kernel
def signed_power(x: float, a: float) -> float:
    """The signed power [x]^a = |x|^a sgn(x) of the sliding-mode literature."""
    if x > 0.0:
        return x**a
    if x < 0.0:
        return -((-x) ** a)
    return 0.0


@kernel
def levant_rates(z: np.ndarray, f: float, L: float, lam: np.ndarray, out: np.ndarray) -> None:
    """Right-hand side of Levant's non-recursive differentiator (module docstring).

    The order is ``n = lam.shape[0] - 1``; ``z[0..n]`` estimate f, f', ..., f^(n) and
    ``out[0..n]`` receives their rates; ``L`` bounds |f^(n+1)|.
    """
    n = lam.shape[0] - 1
    sigma = z[0] - f
    for i in range(n):
        out[i] = (
            -lam[n - i] * L ** ((i + 1.0) / (n + 1.0)) * signed_power(sigma, (n - i) / (n + 1.0))
            + z[i + 1]
        )
    out[n] = -lam[0] * L * signed_power(sigma, 0.0)


@kernel
def levant_step(
    z: np.ndarray, f: float, L: float, lam: np.ndarray, tau: float, rate: np.ndarray
) -> None:
    """One sample of the differentiator in place, Livne and Levant's (2014) discretisation.

    z_i <- z_i + tau v_i + sum_{j >= i+2} tau^(j-i)/(j-i)! z_j with ``v`` =
    :func:`levant_rates` at the sample ``f``. Before the call ``z`` estimates
    (f, f', ...) at the sample time t_k from the samples before it; after the call, at
    t_k + tau. ``rate`` is a work array as long as ``z``.
    """
    n = lam.shape[0] - 1
    levant_rates(z, f, L, lam, rate)
    for i in range(n + 1):
        acc = z[i] + tau * rate[i]
        term = tau
        for j in range(i + 2, n + 1):
            term *= tau / (j - i)  # tau^(j-i) / (j-i)!
            acc += term * z[j]
        z[i] = acc


@kernel
def levant_implicit_step(z: np.ndarray, f: float, L: float, lam: np.ndarray, tau: float) -> None:
    """One sample of the first-order differentiator by implicit Euler, in place.

    Implicit Euler of the n = 1 equations at the sample ``f``, with sigma+ = z0+ - f::

        z0+ = z0 + tau (-lam1 L^(1/2) [sigma+]^(1/2) + z1+),   z1+ = z1 - tau lam0 L s,
        s in Sgn(sigma+)  (the set-valued sign: [-1, 1] at 0).

    With w = z0 - f + tau z1 and c = tau^2 lam0 L the unique solution is sigma+ = 0,
    s = w / c if |w| <= c; otherwise s = sgn(w) and |sigma+|^(1/2) is the positive root
    of y^2 + tau lam1 L^(1/2) y = |w| - c. ``lam`` = (lam0, lam1); ``z[2]`` is unused.
    After the call ``z`` estimates (f, f') at the time of the sample ``f`` (implicit Euler
    solves for the end of the step). Where |w| <= c (the signal is within what L allows)
    z1 is the backward difference (f_k - f_{k-1}) / tau: exact on ramps, a lag of
    tau/2 on curved signals.
    """
    w = z[0] - f + tau * z[1]
    c = tau * tau * lam[0] * L
    if abs(w) <= c:
        sigma = 0.0
        s = w / c if c > 0.0 else 0.0
    else:
        a = tau * lam[1] * L**0.5
        r = abs(w) - c
        y = 0.5 * (-a + (a * a + 4.0 * r) ** 0.5)
        s = 1.0 if w > 0.0 else -1.0
        sigma = s * y * y
    z[1] = z[1] - tau * lam[0] * L * s
    z[0] = f + sigma


@kernel
def differentiator_update(
    z: np.ndarray, f: float, L: float, lam: np.ndarray, tau: float, implicit: bool, rate: np.ndarray
) -> float:
    """Feed the sample f(t_k); return the speed estimate *at* t_k.

    Implicit (n = 1 only, :func:`levant_implicit_step`): the step solves for the state at
    the sample time, so z1 after the step is the estimate at t_k. Explicit
    (:func:`levant_step`): the step predicts t_k + tau, so the estimate at t_k is z1
    before the step, built from the samples before t_k.
    """
    if implicit and lam.shape[0] == 2:
        levant_implicit_step(z, f, L, lam, tau)
        return z[1]
    v = z[1]
    levant_step(z, f, L, lam, tau, rate)
    return v


@kernel
def levant_reset(z: np.ndarray, f: float) -> None:
    """Start the differentiator at rest on the sample ``f``: z = (f, 0, 0)."""
    z[:] = 0.0
    z[0] = f
