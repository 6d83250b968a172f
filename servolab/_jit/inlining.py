"""Which kernel is inlined into which compiled function (numba's ``inline`` cost model).

A call between compiled functions reference-counts each array argument; inlining a
kernel avoids that and lets numba drop the branches of the codes a configuration does
not use, at the price of a longer compile of the function it is inlined into. The sets
below say where that pays.
"""

from __future__ import annotations

#: Modules whose compiled functions get the kernels inlined (see :func:`servolab._jit.kernel`).
INLINE_KERNELS_INTO = frozenset({"servolab.engine"})


#: Kernels called, not inlined, even in the fast engine: the laws beyond the paper
#: and the product with a general (non-diagonal) gain, whose code (allocations) would
#: lengthen the compile of every law that has them as a branch. Their array arguments
#: are borrowed in the engine's loop, so a call costs little.
CALLED_NOT_INLINED = frozenset({"drem_law", "composite_law", "_general_gain"})

#: Modules whose compiled functions get only the kernels that branch on a code of the
#: configuration inlined (:data:`DISPATCHERS`): the sampled-data engine, compiled per
#: configuration (:func:`servolab.sampled.compiled`), and the discrete controller's step
#: (:func:`servolab.digital.compiled_step`). Inlined, the branches of the other codes are
#: pruned; every other kernel stays a call, compiled once and shared by all
#: configurations, which keeps each configuration's own compile short.
INLINE_DISPATCHERS_INTO = frozenset({"servolab.sampled", "servolab.digital"})
#: The kernels that choose by a code of :class:`servolab.model.Config`.
DISPATCHERS = frozenset(
    {
        "configured_step",
        "control_output",
        "regressor",
        "estimator_rate",
        "adaptation_rate",
        "gradient_type_rate",
    }
)


#: Kernels compiled as one function, with every kernel they call inlined: the trees of
#: small kernels the sampled-data engine calls (compiled once, shared by its
#: configurations), where compiling each small kernel on its own cost more than the tree.
FLATTENED = frozenset({"zoh_step", "differentiator_update", "filter_bank_rates"})


#: Kernels inlined into every caller: those of :mod:`servolab.model` that only gather
#: views of a packed scenario into a bundle (a call would count references to each).
BUNDLERS = frozenset({"law_gains", "control_settings"})


def _inline_wanted(caller, name: str) -> bool:
    """Whether the kernel ``name`` is inlined into the function ``caller`` (a numba
    ``FunctionIdentity``)."""
    module = caller.modname
    if caller.func_name in FLATTENED or name in BUNDLERS:
        return True
    if module in INLINE_KERNELS_INTO:
        return name not in CALLED_NOT_INLINED
    return module in INLINE_DISPATCHERS_INTO and name in DISPATCHERS


class _IntoTheEngine:
    """numba inlining cost model: inline a kernel into the fast engine (and a dispatching
    kernel into the sampled-data engine) only (:func:`_inline_wanted`).

    An object, not a function, for its ``repr``: numba writes the repr of a function's
    compile flags, this model among them, into the name of its machine code, and a
    function's repr holds its address, which differs in every process. Named the same
    everywhere, a kernel is called by the same name by the cached callers of every
    process (:func:`servolab._jit.linking.stable_uid` does the same for numba's counter).
    """

    def __call__(self, expr, caller_ir, callee_ir) -> bool:
        return _inline_wanted(caller_ir.func_id, callee_ir.func_id.func_name)

    def __repr__(self) -> str:
        return f"{__name__}._into_the_engine"


_into_the_engine = _IntoTheEngine()
