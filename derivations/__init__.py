"""SymPy checks of the mathematics of Na et al. (2020), step by step from its definitions.

Run ``python -m derivations`` for the table.  Each module restates one part of the paper:

* :mod:`derivations.error_dynamics` -- (6), (9), (11), (12), (32)
* :mod:`derivations.filtered_regression` -- (13), (14), (16), (17)
* :mod:`derivations.lemma1` -- Lemma 1, (18)
* :mod:`derivations.lemma2` -- Lemma 2, (19), (20), the excitation assumption
* :mod:`derivations.theorem1` -- (22)-(24), mu~, gamma, Omega
* :mod:`derivations.laws` -- (26), (28), (29)
* :mod:`derivations.theorem2` -- (33)-(36), the settling time
* :mod:`derivations.crosscheck` -- numerical checks along a simulated sim-a run
* :mod:`derivations.gaps` -- steps the proofs do not justify (boundedness, compact set,
  gain conditions, Filippov solutions, BIBO, V(0)), with :mod:`derivations.probes`
  (numerical probes run with servolab)
* :mod:`derivations.steps` -- steps the proofs use without a row of their own (Barbalat,
  Lemma 1's x2(0) term in the theorems, the projection, [0, T), mu~1 uniform in t, III-C's
  BIBO and ultimate bound, e1/e2 from s, dropping La)
* :mod:`derivations.falsify` -- the numerical falsification search
* :mod:`derivations.report` -- table, JSON, Markdown, LaTeX

Every check is a function whose definitions are an overridable argument, so a test can
pass mutated definitions and see the verdict change.
"""

import importlib

#: the public names, imported from their module on first use (``python -m derivations``
#: starts its process pool before SymPy is imported: :mod:`derivations.pool`)
_FROM = {"Row": "core", "STATUSES": "core", "VERIFIED": "core", "CORRECTED": "core",
         "FALSIFIED": "core", "UNVERIFIABLE": "core", "GAP": "core", "READING": "core",
         "EXAMPLE": "core", "ERROR": "core", "run_all": "report"}


def __getattr__(name: str) -> object:
    if name in _FROM:
        return getattr(importlib.import_module(f".{_FROM[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    """The module's names with the public ones not imported yet (tab completion)."""
    return sorted(set(globals()) | set(_FROM))


__all__ = list(_FROM)
