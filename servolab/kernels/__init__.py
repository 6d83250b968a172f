"""Kernels: one function per equation of Na et al. (2020), compiled with numba.

They know nothing of python-control, dataclasses or I/O. Every engine (the
python-control blocks, the fused fast engine, the discrete-time controller and the
hardware loop) calls these functions; none restates the maths.

What belongs together is passed as one named bundle (a ``NamedTuple`` of arrays and
floats, which numba takes as one argument), so that a signature reads like its equation:
the filter bank's Psi_f, P1, Q1 (:class:`~servolab.kernels.filters.Filters`), the
estimator's settings and the signals every law sees
(:class:`~servolab.kernels.laws.LawGains`, :class:`~servolab.kernels.laws.LawSignals`),
the gains of (10) and (30) (:class:`~servolab.kernels.controllers.Gains`), the
reference (:class:`~servolab.kernels.reference.Reference`), the measured signals and the
control output's constants (:class:`~servolab.kernels.loop.Measured`,
:class:`~servolab.kernels.loop.ControlSettings`) and the RK4 work arrays
(:class:`~servolab.kernels.rk4.Stages`). For example, (14) is
``pq_rates(f: Filters, x2, x2f, k, l, rate: Filters)``.
"""

from servolab.kernels import (
    controllers,
    excitation,
    filters,
    friction,
    laws,
    plant,
    reference,
    regressor,
)

__all__ = [
    "controllers",
    "excitation",
    "filters",
    "friction",
    "laws",
    "plant",
    "reference",
    "regressor",
]
