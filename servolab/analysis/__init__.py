"""Analysis of the closed loop: linearisation, loop margins, excitation, identifiability.

* :mod:`.linear` — an equilibrium of ``blocks.closed_loop`` for regulation found with
  ``ct.find_operating_point``, ``ct.linearize`` there, and the analytic spectrum
  (tracking -Lambda, filters -1/k, P1/Q1 -l, the control/estimator pair, the p - 1
  zeros of the equilibrium manifold).
* :mod:`.margins` — the loop broken at the plant input with frozen estimates: margins
  continuous, with a speed filter 1/(ks+1), sampled with a zero-order hold.
* :mod:`.describing` — describing-function study of the friction in the PID loop.
* :mod:`.excitation` — Lemma 2's online PE test and a study of which references excite
  which parameters.
* :mod:`.identifiability` — the weak directions of P1 in parameter terms, in words.
* :mod:`.comparison` — figures of merit for comparing laws (``benchmarks/compare_laws.py``).

See ``docs/analysis.md``.
"""

from servolab.analysis.describing import (
    CoulombFriction,
    StribeckFriction,
    friction_loop,
    limit_cycles,
    negative_real_crossings,
)
from servolab.analysis.identifiability import Identifiability, identifiability, identifiability_of
from servolab.analysis.linear import (
    Linearization,
    analytic_equilibrium,
    compare_spectrum,
    linearization,
    linearize,
    operating_point,
    predicted_spectrum,
    regulation_scenario,
)
from servolab.analysis.margins import loop_components, loop_transfer, margin_table, margins
from servolab.analysis.persistent_excitation import (
    PETest,
    excitation_study,
    merged_matrix,
    parameter_excitation,
    pe_test,
)

__all__ = [
    "CoulombFriction",
    "Identifiability",
    "Linearization",
    "PETest",
    "StribeckFriction",
    "analytic_equilibrium",
    "compare_spectrum",
    "excitation_study",
    "friction_loop",
    "identifiability",
    "identifiability_of",
    "limit_cycles",
    "linearization",
    "linearize",
    "loop_components",
    "loop_transfer",
    "margin_table",
    "margins",
    "merged_matrix",
    "negative_real_crossings",
    "operating_point",
    "parameter_excitation",
    "pe_test",
    "predicted_spectrum",
    "regulation_scenario",
]
