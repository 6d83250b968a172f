"""Adaptive laws for Theta_hat: gradient (25), sigma-modification (27), e-modification,
the proposed law (21) and its finite-time form (31), plus a lower-bound projection; and,
beyond the paper, DREM (``drem``, finite-time ``drem-ft``) and composite adaptation
(``composite``) on the same filtered regression (docs/analysis.md).

Each law writes d(Theta_hat)/dt into ``out``. ``gamma`` is the (p, p) learning gain
Gamma (positive definite), ``psi`` the regressor (12), ``s`` the control error (5).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from servolab._jit import kernel
from servolab.kernels.filters import Filters

GRADIENT = 0
SIGMA = 1
EMOD = 2
PROPOSED = 3
FINITE_TIME = 4
CODES = {
    "gradient": GRADIENT,
    "sigma": SIGMA,
    "emod": EMOD,
    "proposed": PROPOSED,
    "finite-time": FINITE_TIME,
}
#: The gradient-type laws, Theta_hat' = Gamma (Psi s - leakage): (25), (27), the
#: e-modification, (21) and (31).
GRADIENT_TYPE_LAWS = (GRADIENT, SIGMA, EMOD, PROPOSED, FINITE_TIME)


class LawGains(NamedTuple):
    """The estimator's settings, as one argument.

    ``gamma`` the (p, p) learning gain Gamma; ``kappa`` the leakage gain of (21), (27),
    (31); ``target`` the leakage target of (27) and the e-modification; ``delta`` the
    regularisation of ||H1|| in (31); ``theta_min`` the bound of the projection
    (:func:`project_lower`).
    """

    gamma: np.ndarray
    kappa: float
    target: np.ndarray
    delta: float
    theta_min: float


class LawSignals(NamedTuple):
    """The signals every law sees, as one argument.

    ``psi`` the regressor (12), ``s`` the control error (5), ``filters`` the filter
    bank's Psi_f (13), P1 and Q1 (14), ``yf`` = (x2 - x2f)/k = x2f' of (13), and ``H1``
    the leakage (15) (a work array that :func:`servolab.kernels.loop.estimator_rate`
    fills first).
    """

    psi: np.ndarray
    s: float
    filters: Filters
    yf: float
    H1: np.ndarray


@kernel(inline="always")
def _gain(gamma: np.ndarray, v: np.ndarray, out: np.ndarray) -> None:
    """out = Gamma v (``v`` and ``out`` distinct)."""
    p = v.shape[0]
    for i in range(p):
        acc = 0.0
        for j in range(p):
            acc += gamma[i, j] * v[j]
        out[i] = acc


@kernel(inline="never")
def _general_gain(gamma: np.ndarray, out: np.ndarray) -> None:
    """out <- Gamma out for any (p, p) Gamma (a temporary copy of ``out``)."""
    _gain(gamma, out.copy(), out)


@kernel(inline="always")
def _apply_gain(gamma: np.ndarray, out: np.ndarray) -> None:
    """out <- Gamma out, the common last step of every law.

    Elementwise when Gamma is diagonal (the paper's choice: no temporary array in the
    right-hand side), :func:`_general_gain` otherwise.
    """
    p = out.shape[0]
    diagonal = True
    for i in range(p):
        for j in range(p):
            if i != j and gamma[i, j] != 0.0:
                diagonal = False
    if not diagonal:
        _general_gain(gamma, out)
        return
    for i in range(p):
        out[i] *= gamma[i, i]


@kernel(inline="always")
def gradient_law(gamma: np.ndarray, psi: np.ndarray, s: float, out: np.ndarray) -> None:
    """Gradient law, eq. (25): Theta_hat' = Gamma Psi s."""
    for i in range(psi.shape[0]):
        out[i] = psi[i] * s
    _apply_gain(gamma, out)


@kernel(inline="always")
def sigma_law(
    gamma: np.ndarray,
    psi: np.ndarray,
    s: float,
    kappa: float,
    theta_hat: np.ndarray,
    target: np.ndarray,
    out: np.ndarray,
) -> None:
    """sigma-modification, eq. (27): Theta_hat' = Gamma (Psi s - kappa (Theta_hat - target)).

    ``target = 0`` is (27) as printed; ``target = Theta_hat(0)`` leaks towards the
    preset values, the behaviour the paper's text describes.
    """
    for i in range(psi.shape[0]):
        out[i] = psi[i] * s - kappa * (theta_hat[i] - target[i])
    _apply_gain(gamma, out)


@kernel(inline="always")
def emod_law(
    gamma: np.ndarray,
    psi: np.ndarray,
    s: float,
    kappa: float,
    theta_hat: np.ndarray,
    target: np.ndarray,
    out: np.ndarray,
) -> None:
    """e-modification (Narendra and Annaswamy, 1987), cited in Remark 1.

    Theta_hat' = Gamma (Psi s - kappa |s| (Theta_hat - target)).
    """
    leak = kappa * abs(s)
    for i in range(psi.shape[0]):
        out[i] = psi[i] * s - leak * (theta_hat[i] - target[i])
    _apply_gain(gamma, out)


@kernel(inline="always")
def proposed_law(
    gamma: np.ndarray, psi: np.ndarray, s: float, kappa: float, H1: np.ndarray, out: np.ndarray
) -> None:
    """The estimation-error leakage law, eq. (21): Theta_hat' = Gamma (Psi s - kappa H1)."""
    for i in range(psi.shape[0]):
        out[i] = psi[i] * s - kappa * H1[i]
    _apply_gain(gamma, out)


@kernel(inline="always")
def finite_time_law(
    gamma: np.ndarray,
    psi: np.ndarray,
    s: float,
    kappa: float,
    P1: np.ndarray,
    H1: np.ndarray,
    delta: float,
    out: np.ndarray,
) -> None:
    """Finite-time law, eq. (31): Theta_hat' = Gamma (Psi s - kappa P1^T H1 / ||H1||).

    Regularisation: ||H1|| is replaced by sqrt(||H1||^2 + delta^2). For ``delta = 0``
    this is (31) exactly (with 0/0 taken as 0); ``delta > 0`` turns the unit vector
    into a smooth saturation that is linear for ||H1|| << delta, which removes the
    discontinuity at H1 = 0 that a numerical integrator cannot follow.
    """
    p = psi.shape[0]
    sq = 0.0
    for j in range(p):
        sq += H1[j] * H1[j]
    norm = math.sqrt(sq + delta * delta)
    c = kappa / norm if norm > 0.0 else 0.0
    for j in range(p):
        acc = 0.0
        for k in range(p):
            acc += P1[k, j] * H1[k]
        out[j] = psi[j] * s - c * acc
    _apply_gain(gamma, out)


@kernel(inline="always")
def project_lower(theta_hat: np.ndarray, rate: np.ndarray, index: int, bound: float) -> None:
    """Projection keeping ``theta_hat[index] >= bound`` (Ioannou and Sun, sec. 4.11).

    Where the estimate is at or below the bound and the law pushes it further down,
    the rate of that component is set to zero. This keeps theta_hat away from zero
    so that the division in (10) and (30) is safe.
    """
    if theta_hat[index] <= bound and rate[index] < 0.0:
        rate[index] = 0.0


@kernel(inline="always")
def project_sample(theta_hat: np.ndarray, index: int, bound: float) -> None:
    """Projection of a state onto the admissible set: ``theta_hat[index] = max(., bound)``.

    The continuous projection (:func:`project_lower`) keeps the exact solution on
    ``theta_hat[index] >= bound``; a step of finite length can still end a fraction of
    that step below it (a forward Euler sample of the discrete controller, an RK4 step
    of the fast engine that crosses the bound). This puts the estimate back on the set,
    where the continuous projection keeps it.
    """
    if theta_hat[index] < bound:
        theta_hat[index] = bound


@kernel
def adaptation_rate(
    law: int, gains: LawGains, sig: LawSignals, theta_hat: np.ndarray, out: np.ndarray
) -> None:
    """Dispatch to the law with code ``law`` (see ``CODES``); writes into ``out``.

    Every law sees the same signals (:class:`LawSignals`): ``psi`` (12), ``s`` (5), the
    filtered regression Psi_f and ``yf`` = (x2 - x2f)/k = x2f' of (13), ``P1``, ``Q1``
    (14) and ``H1`` (15), so that a new law needs no change to any engine.
    """
    gamma, kappa, target = gains.gamma, gains.kappa, gains.target
    psi, s, f, yf, H1 = sig.psi, sig.s, sig.filters, sig.yf, sig.H1
    if law == GRADIENT:
        gradient_law(gamma, psi, s, out)
    elif law == SIGMA:
        sigma_law(gamma, psi, s, kappa, theta_hat, target, out)
    elif law == EMOD:
        emod_law(gamma, psi, s, kappa, theta_hat, target, out)
    elif law == PROPOSED:
        proposed_law(gamma, psi, s, kappa, H1, out)
    elif law == FINITE_TIME:
        finite_time_law(gamma, psi, s, kappa, f.P1, H1, gains.delta, out)
    elif law == DREM:
        drem_law(gamma, psi, f, theta_hat, DREM_DELTA, False, out)
    elif law == DREM_FT:
        drem_law(gamma, psi, f, theta_hat, DREM_DELTA, True, out)
    else:
        composite_law(gamma, psi, s, kappa, theta_hat, f.psif, yf, out)


# -- estimators beyond the paper, on the same filtered regression (13)-(14) -------------
# By Lemma 1 the filters give the *extended regression* Q1 = P1 Theta (- Delta), and
# x2f' = Theta^T Psi_f (+ eps_f) (17). The laws below use these signals only.

DREM = 5
DREM_FT = 6
COMPOSITE = 7
CODES["drem"] = DREM
CODES["drem-ft"] = DREM_FT
CODES["composite"] = COMPOSITE

#: Two excited, currently equal columns count as the same signal when 1 - cos^2 <= this
#: (cos taken in the P1 Gram): only identical regressors pass (sim-a: -x2 twice).
COLLINEAR_TOL = 1e-12
#: A column counts as excited when P1_jj > ACTIVE_TOL * max_i P1_ii.
ACTIVE_TOL = 1e-12
#: DREM mixes only while lambda_min of the correlation-scaled merged P1 exceeds this.
MIX_FLOOR = 1e-6
#: Regularisation delta of the DREM injections: a column with S_i << delta is frozen.
#: S_i lies in [0, 1] whatever the units of Psi, so one value serves every scenario
#: (``ft_delta``, which regularises ||H1|| of (31), has units and is not used here).
DREM_DELTA = 2e-3
#: Exponent of the finite-time DREM error injection.
FT_POWER = 0.5


@kernel
def collinear_groups(
    P1: np.ndarray,
    psi: np.ndarray,
    psif: np.ndarray,
    tol: float,
    active_tol: float,
    rep: np.ndarray,
) -> int:
    """Groups of identical regressor columns (the same signal twice), for DREM.

    Not an equation of the paper: the identifiability finding that lets DREM
    (Aranovskiy et al., IEEE TAC 2017) run where det(P1) = 0. If Psi_j = Psi_i
    identically, then Psi_fj = Psi_fi and, with P1 = int e^{-l(t-r)} Psi_f Psi_f^T dr
    (14), P1_ii = P1_jj = P1_ij (cos^2 = P1_ij^2 / (P1_ii P1_jj) = 1): only
    Theta_i + Theta_j enters the regression. Excited columns i < j are merged when
    psi_i = psi_j and psif_i = psif_j now and 1 - cos^2 <= tol over the memory of P1;
    the test on the current values keeps out the accidental collinearity of the first
    steps, when P1 still has rank one. Column j is excited when
    P1_jj > active_tol * max_i P1_ii.

    Writes ``rep[j]`` (index of the group's first column, -1 if j is not excited) and
    returns the number of groups.
    """
    p = P1.shape[0]
    top = 0.0
    for i in range(p):
        top = max(top, P1[i, i])
    n = 0
    for j in range(p):
        rep[j] = -1
        if not (P1[j, j] > active_tol * top and P1[j, j] > 0.0):
            continue
        for i in range(j):
            if rep[i] != i or psi[i] != psi[j] or psif[i] != psif[j] or P1[i, j] <= 0.0:
                continue
            if 1.0 - P1[i, j] * P1[i, j] / (P1[i, i] * P1[j, j]) <= tol:
                rep[j] = i
                break
        if rep[j] < 0:
            rep[j] = j
            n += 1
    return n


@kernel
def cholesky_lower(A: np.ndarray, shift: float, L: np.ndarray) -> bool:
    """Cholesky factor L L^T = A - shift I into ``L``; False if that is not positive definite.

    A numerical helper of :func:`drem_mixing` (not an equation): the factorisation of
    A - shift I exists exactly when lambda_min(A) > shift.
    """
    n = A.shape[0]
    for j in range(n):
        acc = A[j, j] - shift
        for k in range(j):
            acc -= L[j, k] * L[j, k]
        if not acc > 0.0:
            return False
        L[j, j] = math.sqrt(acc)
        for i in range(j + 1, n):
            acc = A[i, j]
            for k in range(j):
                acc -= L[i, k] * L[j, k]
            L[i, j] = acc / L[j, j]
        for i in range(j):
            L[i, j] = 0.0
    return True


@kernel
def drem_mixing(P: np.ndarray, Q: np.ndarray, floor: float, S: np.ndarray, y: np.ndarray) -> None:
    """DREM mixing of the extended regression P phi = Q into scalar regressions.

    Aranovskiy, Bobtsov, Ortega, Pyrkin, "Performance enhancement of parameter
    estimators via dynamic regressor extension and mixing", IEEE TAC 62(7), 2017: the
    extension is Lemma 1's Q1 = P1 Theta; mixing by the adjugate gives
    det(P) phi_i = (adj(P) Q)_i. Here P is first scaled to its correlation form
    C = D^{-1/2} P D^{-1/2} (D = diag P), so that Delta = det C lies in [0, 1]; the mixed
    regressions read Delta sqrt(D_i) phi_i = (adj(C) D^{-1/2} Q)_i. Each is divided by
    m_i = adj(C)_ii = det(C without row and column i) > 0:

        S_i phi_i = y_i,  S_i = Delta / m_i = 1 / (C^{-1})_ii in [0, 1],
        y_i = (adj(C) D^{-1/2} Q)_i / (m_i sqrt(D_i)).

    S_i is the part of column i not explained by the others (1 - R_i^2, the inverse
    variance-inflation factor): one weak direction no longer slows every parameter, as
    the common regressor Delta would. The adjugate's entries are computed as
    Delta C^{-1} through a Cholesky factor of C (no determinant ratios, which are
    rounding noise when C is nearly singular). Where lambda_min(C) <= ``floor`` (the
    test of Lemma 2 on C with sigma_1 = floor) the mixed regressions carry no usable
    information and ``S = y = 0``.
    """
    n = P.shape[0]
    d = np.empty(n)
    for i in range(n):
        d[i] = math.sqrt(P[i, i])
    C = np.empty((n, n))
    qb = np.empty(n)
    for i in range(n):
        qb[i] = Q[i] / d[i]
        for j in range(n):
            C[i, j] = P[i, j] / (d[i] * d[j])
    L = np.empty((n, n))
    if not cholesky_lower(C, floor, L) or not cholesky_lower(C, 0.0, L):
        for i in range(n):
            S[i] = 0.0
            y[i] = 0.0
        return
    # W = L^{-1} (forward substitution), C^{-1} = W^T W
    W = np.zeros((n, n))
    for c in range(n):
        for i in range(c, n):
            acc = 1.0 if i == c else 0.0
            for k in range(c, i):
                acc -= L[i, k] * W[k, c]
            W[i, c] = acc / L[i, i]
    z = np.empty(n)
    for i in range(n):
        acc = 0.0
        for k in range(i + 1):
            acc += W[i, k] * qb[k]
        z[i] = acc
    for i in range(n):
        cii = 0.0
        xi = 0.0
        for k in range(i, n):
            cii += W[k, i] * W[k, i]
            xi += W[k, i] * z[k]
        S[i] = 1.0 / cii
        y[i] = S[i] * xi / d[i]


@kernel
def drem_gradient(S: float, e: float, delta: float) -> float:
    """Normalised gradient of one scalar DREM regression: h = S e / (S^2 + delta^2).

    With e = y - S phi_hat (Aranovskiy et al. 2017, eq. of the scalar estimators,
    normalised): phi_hat' = gamma h gives phi_tilde' = -gamma S^2/(S^2 + delta^2)
    phi_tilde, i.e. rate gamma where S >> delta and a frozen estimate where the
    column is not excited (S << delta).
    """
    return S * e / (S * S + delta * delta)


@kernel
def drem_power(S: float, e: float, delta: float) -> float:
    """Finite-time injection for one scalar DREM regression.

    h = S sig(e)^a / (S^2 + delta^2)^((1 + a)/2), sig(e)^a = |e|^a sgn(e), a = FT_POWER
    (1/2). Where S >> delta, h = sig(phi - phi_hat)^a and phi_hat' = gamma h reaches
    phi in the finite time 2 sqrt(|phi_tilde(0)|) / gamma (a fractional-power error
    injection on the scalar regressions of DREM, Aranovskiy et al. 2017).
    """
    a = FT_POWER
    mag = abs(e) ** a
    sig = mag if e > 0.0 else (-mag if e < 0.0 else 0.0)
    return S * sig / (S * S + delta * delta) ** (0.5 * (1.0 + a))


@kernel(inline="never")
def drem_law(
    gamma: np.ndarray,
    psi: np.ndarray,
    f: Filters,
    theta_hat: np.ndarray,
    delta: float,
    finite_time: bool,
    out: np.ndarray,
) -> None:
    """DREM on the identifiable part of Lemma 1's extended regression Q1 = P1 Theta.

    ``f`` holds Psi_f, P1 and Q1 of the filter bank (13)-(14).

    1. :func:`collinear_groups` merges identical columns: group g carries
       phi_g = sum_{j in g} Theta_j, with its first column of Psi_f as regressor.
    2. :func:`drem_mixing` of the merged regression P phi = Q (P, Q: the rows and
       columns of P1, Q1 of the groups' first columns) gives S_g phi_g = y_g.
    3. h_g from :func:`drem_gradient` (``finite_time`` False: law ``drem``) or
       :func:`drem_power` (True: ``drem-ft``) with e_g = y_g - S_g phi_hat_g and
       ``delta`` (the dispatcher passes ``DREM_DELTA``).
    4. Theta_hat_j' = Gamma_jj h_g: a merged sum moves at gamma_g = sum_{j in g} Gamma_jj
       and is split in the proportion of Gamma (as every gradient-type law splits it);
       columns that are not excited do not move. Only the diagonal of Gamma is used.

    DREM is a pure estimator (no Psi s term): the control (10) uses its estimates by
    certainty equivalence.
    """
    psif, P1, Q1 = f.psif, f.P1, f.Q1
    p = P1.shape[0]
    rep = np.empty(p, dtype=np.int64)
    n = collinear_groups(P1, psi, psif, COLLINEAR_TOL, ACTIVE_TOL, rep)
    for j in range(p):
        out[j] = 0.0
    if n == 0:
        return
    reps = np.empty(n, dtype=np.int64)
    g = 0
    for j in range(p):
        if rep[j] == j:
            reps[g] = j
            g += 1
    P = np.empty((n, n))
    Q = np.empty(n)
    for a in range(n):
        Q[a] = Q1[reps[a]]
        for b in range(n):
            P[a, b] = P1[reps[a], reps[b]]
    S = np.empty(n)
    y = np.empty(n)
    drem_mixing(P, Q, MIX_FLOOR, S, y)
    for a in range(n):
        if S[a] == 0.0:
            continue
        phi = 0.0
        for j in range(p):
            if rep[j] == reps[a]:
                phi += theta_hat[j]
        e = y[a] - S[a] * phi
        h = drem_power(S[a], e, delta) if finite_time else drem_gradient(S[a], e, delta)
        for j in range(p):
            if rep[j] == reps[a]:
                out[j] = gamma[j, j] * h


@kernel(inline="never")
def composite_law(
    gamma: np.ndarray,
    psi: np.ndarray,
    s: float,
    kappa: float,
    theta_hat: np.ndarray,
    psif: np.ndarray,
    yf: float,
    out: np.ndarray,
) -> None:
    """Composite adaptation (Slotine and Li, "Composite adaptive control of robot
    manipulators", Automatica 25(4), 1989), with a constant gain:

        Theta_hat' = Gamma (Psi s - kappa Psi_f eps / m^2),  eps = Psi_f^T Theta_hat - x2f',
        m^2 = 1 + Psi_f^T Psi_f,

    the tracking error s plus the prediction error eps of the filtered model (17)
    (eps = -Psi_f^T Theta_tilde - eps_f), normalised by m^2 as in the normalised
    gradient (Ioannou and Sun, Robust Adaptive Control, 1996, ch. 4) so that the rate
    stays bounded when u is large. ``yf`` is x2f' = (x2 - x2f)/k.
    """
    p = psif.shape[0]
    eps = -yf
    m2 = 1.0
    for i in range(p):
        eps += psif[i] * theta_hat[i]
        m2 += psif[i] * psif[i]
    _gain(gamma, psi * s - (kappa * eps / m2) * psif, out)
