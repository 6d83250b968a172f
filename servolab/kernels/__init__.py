"""Kernels: one function per equation of Na et al. (2020), compiled with numba.

They know nothing of python-control, dataclasses or I/O. Every engine (the
python-control blocks, the fused fast engine, the discrete-time controller and the
hardware loop) calls these functions; none restates the maths.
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
