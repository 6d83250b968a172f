"""The one table of signal and state names: blocks, closed loops, Result, TimeResponseData.

Every python-control block of :mod:`servolab.blocks` and :mod:`servolab.blocks.sampled_loop`,
every closed loop, :class:`~servolab.data.result.Result` (its attributes) and
:meth:`Result.to_timeresponse <servolab.data.result.Result.to_timeresponse>` use these names
with these meanings and SI units; ``book/api.md`` shows the table. A vector signal is
``name[i]`` (``i`` from 0, in the paper's order of the scenario's ``param_names``); P1's
entries are ``P1[k]``, row major (``k = i p + j`` for the entry P1[i, j]), as python-control
names the entries of any vector signal, so that ``"estimator.P1"`` connects all of them by
their base name. The states of a closed loop carry the same names as the signals
(``q``, ``qdot``, ``x2f``, ``psi_f[i]``, ``P1[k]``, ``Q1[i]``, ``theta_hat[i]``,
``e_int``: :func:`servolab.data.layout.state_names`).
"""

from __future__ import annotations

#: name -> (unit, meaning). ``[i]`` marks a vector of the scenario's p parameters.
SIGNALS: dict[str, tuple[str, str]] = {
    "q": ("rad", "true table position (plant state)"),
    "qdot": ("rad/s", "true table speed (plant state)"),
    "i_a": ("A", "armature current (plant state of model (1), La > 0)"),
    "q_meas": ("rad", "measured position: q plus the held noise (and the noise input)"),
    "qdot_hat": ("rad/s", "speed estimate of the sampled loop's differentiator"),
    "q_ref": ("rad", "desired trajectory x_d"),
    "qd_ref": ("rad/s", "its first derivative"),
    "qdd_ref": ("rad/s^2", "its second derivative"),
    "Td": ("N m", "disturbance torque input, added to the scenario's Td"),
    "noise": ("rad", "measurement noise input, added to q_meas"),
    "u": ("V", "control voltage"),
    "s": ("rad/s", "control error s = e2 + Lambda e1 of (5), as the controller sees it"),
    "e1": ("rad", "true tracking error q - q_ref (Result and its TimeResponseData only)"),
    "theta_hat[i]": ("-", "estimate of Theta (state of the estimator)"),
    "psi[i]": ("-", "regressor Psi of (12)"),
    "psi_f[i]": ("-", "filtered regressor of (13) (state)"),
    "x2f": ("rad/s", "filtered speed of (13) (state)"),
    "y_f": ("rad/s^2", "x2f' of (13)"),
    "P1[i]": ("-", "the matrix P1 of (14), row major: entry (r, c) is P1[r p + c] (state)"),
    "Q1[i]": ("-", "the vector Q1 of (14) (state)"),
    "e_int": ("rad s", "integral of the error, the PID's state"),
}


def vector(name: str, n: int) -> list[str]:
    """``name[0]``, ..., ``name[n-1]``."""
    return [f"{name}[{i}]" for i in range(n)]


def matrix(name: str, n: int) -> list[str]:
    """The entries of an n x n matrix, row major, named as python-control names a vector
    signal's: ``name[k]`` for the entry (i, j), ``k = i n + j``."""
    return vector(name, n * n)
