"""The pruning compiler: numba's pipeline with dead branches pruned before each inlining.

numba inlines every call of an inlinable function first and prunes the branches that
are dead (their condition is a compile-time constant) afterwards: the fast engine of one
configuration would inline the kernels of every law, controller and basis and then
drop all but one, and copying the grown IR (quadratic in its size) was a third of the
compile. The pass below prunes before each round of inlining, so the kernels of a dead
branch are never inlined. It uses numba's documented compiler-extension API
(``pipeline_class``, ``register_pass``), numba's own inlining step and a few of numba's
internals (``PRIVATE_HOOKS``): where a numba release lacks one, every kernel and engine
compiles with numba's own pipeline instead, and one ``CompilerHooksMissing`` says so.
"""

from __future__ import annotations

import contextlib
import copy
import importlib
import warnings

import numba

from servolab._jit.inlining import _inline_wanted, _into_the_engine
from servolab._jit.linking import shared_code


class CompilerHooksMissing(UserWarning):
    """numba lacks a private compiler hook of servolab's: the engines compile plainly.

    The pruning compiler (:class:`PruningCompiler`) and the per-configuration disk cache
    (:class:`_KeyedCache`) use numba internals that a numba release may rename. Without
    them the kernels and engines are compiled by numba's own pipeline (the same results;
    the first compile of a configuration is slower, and without ``FunctionCache`` an
    engine is compiled again in every process). ``pyproject.toml`` bounds numba to the
    releases this was tested with.
    """


#: numba's private compiler hooks used here, as (module, attribute).
PRIVATE_HOOKS = (
    ("numba.core.compiler", "CompilerBase"),
    ("numba.core.compiler", "DefaultPassBuilder"),
    ("numba.core.compiler_machinery", "register_pass"),
    ("numba.core.untyped_passes", "InlineInlinables"),
    ("numba.core.inline_closurecall", "InlineWorker"),
    ("numba.core.inline_closurecall", "callee_ir_validator"),
    ("numba.core.analysis", "dead_branch_prune"),
    ("numba.core.analysis", "compute_cfg_from_blocks"),
    ("numba.core.ir_utils", "build_definitions"),
    ("numba.core.ir_utils", "guard"),
    ("numba.core.ir_utils", "resolve_func_from_module"),
    ("numba.core.ir_utils", "simplify_CFG"),
    ("numba.core.postproc", "PostProcessor"),
    ("numba.core.ir", "Assign"),
    ("numba.core.ir", "Scope"),
    ("numba.core.inline_closurecall", "InlineWorker.inline_ir"),
    ("numba.core.inline_closurecall", "InlineWorker.run_untyped_passes"),
    ("numba.core.caching", "FunctionCache"),
    ("numba.core.caching", "CompileResultCacheImpl"),
    ("numba.core.codegen", "JITCodeLibrary.finalize"),
    ("numba.core.codegen", "JITCodeLibrary.enable_object_caching"),
    ("numba.core.codegen", "JitEngine.is_symbol_defined"),
    ("numba.core.compiler_machinery", "LoweringPass"),
    ("numba.core.typed_passes", "NativeLowering"),
    ("numba.core.sigutils", "normalize_signature"),
    ("llvmlite.binding", "parse_bitcode"),
    ("numba.core.registry", "CPUDispatcher"),
    ("numba.core.compiler_lock", "global_compiler_lock"),
)


def missing_hooks() -> list[str]:
    """The names of :data:`PRIVATE_HOOKS` that this numba lacks (``module.attribute``)."""
    missing = []
    for module, name in PRIVATE_HOOKS:
        try:
            obj = importlib.import_module(module)
            for part in name.split("."):
                obj = getattr(obj, part)
        except Exception:  # ImportError, AttributeError, or a module that fails otherwise
            missing.append(f"{module}.{name}")
    return missing


def _define_pruning_compiler():
    """Define :class:`PruningCompiler` (numba's hooks exist) and return it."""
    from numba.core import compiler as _compiler
    from numba.core import inline_closurecall as _icc
    from numba.core import ir as _ir
    from numba.core import postproc as _postproc
    from numba.core import typed_passes as _tp
    from numba.core import untyped_passes as _up
    from numba.core.analysis import compute_cfg_from_blocks, dead_branch_prune
    from numba.core.compiler_machinery import register_pass
    from numba.core.ir_utils import (
        build_definitions,
        guard,
        resolve_func_from_module,
        simplify_CFG,
    )

    def _untyped_pipeline(state, name="untyped"):
        """numba's untyped pipeline with :class:`_PruneThenInline` for its inlining pass."""
        pm = _compiler.DefaultPassBuilder.define_untyped_pipeline(state, name)
        _swap_inlining(pm)
        return pm

    def _swap_inlining(pm):
        pm.passes = [
            (_PruneThenInline if cls is _up.InlineInlinables else cls, text)
            for cls, text in pm.passes
        ]
        pm.finalize()

    @register_pass(mutates_CFG=True, analysis_only=False)
    class _PruneThenInline(_up.InlineInlinables):
        """numba's ``InlineInlinables``, one level at a time, pruning dead branches first."""

        _name = "servolab_prune_then_inline"

        def _do_work(self, state, work_list, block, i, expr, inline_worker):
            """Inline the call ``expr`` if its callee is to be inlined: numba's decision, made
            from the names alone for a kernel (numba would translate the callee's bytecode
            for the cost model at every call site, in every round: a third of the compile)."""
            fn = _callee(state.func_ir, expr)
            inline = getattr(fn, "targetoptions", {}).get("inline") if fn is not None else None
            if inline is not _into_the_engine and inline != "always":
                return super()._do_work(state, work_list, block, i, expr, inline_worker)
            if inline is _into_the_engine and not _inline_wanted(
                state.func_ir.func_id, fn.py_func.__name__
            ):
                return False
            inline_worker.inline_function(state.func_ir, block, i, fn.py_func)
            return True

        def run_pass(self, state):
            worker = _InlineWorker(
                state.typingctx, state.targetctx, state.locals, state.pipeline, state.flags,
                validator=_icc.callee_ir_validator,
            )  # fmt: skip
            worker._compiler_pipeline = _untyped_pipeline  # the callees are pruned alike
            func_ir = state.func_ir
            modified = False
            while True:
                func_ir._definitions = build_definitions(func_ir.blocks)
                dead_branch_prune(func_ir, state.args)
                inlined = False
                for label, block in list(func_ir.blocks.items()):
                    if func_ir.blocks.get(label) is not block:
                        continue
                    for i, instr in enumerate(block.body):
                        expr = instr.value if isinstance(instr, _ir.Assign) else None
                        if isinstance(expr, _ir.Expr) and expr.op == "call":
                            if guard(self._do_work, state, None, block, i, expr, worker):
                                inlined = True
                                break
                if not inlined:
                    break
                modified = True
            if modified:
                cfg = compute_cfg_from_blocks(func_ir.blocks)
                for dead in cfg.dead_nodes():
                    del func_ir.blocks[dead]
                _postproc.PostProcessor(func_ir).run()
                func_ir.blocks = simplify_CFG(func_ir.blocks)
            return True

    class _InlineWorker(_icc.InlineWorker):
        """numba's ``InlineWorker``, less two costs that grow with the size of the kernels.

        - A callee's untyped IR is made once per compiled function (numba translates the
          callee's bytecode again at each of its call sites, in every round).
          ``inline_ir`` works on a copy of it, so the one kept is never changed.
        - ``inline_ir`` deep-copies the callee's blocks one by one, each with a fresh memo:
          the scope they share (every variable of the callee) was copied once per block,
          and two such copies are made per call site; a third of a configuration's
          compile. Here the blocks of one copy share one copy of their scope, as the
          blocks of the callee share the scope itself (:func:`_scope_copied_once`).
        """

        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            self._untyped = {}

        def run_untyped_passes(self, func, enable_ssa=False):
            key = (func, enable_ssa)
            if key not in self._untyped:
                self._untyped[key] = super().run_untyped_passes(func, enable_ssa)
            return self._untyped[key]

        def inline_ir(self, *args, **kwargs):
            with _scope_copied_once():
                return super().inline_ir(*args, **kwargs)

    @contextlib.contextmanager
    def _scope_copied_once():
        """While inside, a deep copy of an ``ir.Scope`` is made once per scope and then
        reused by every later ``copy.deepcopy`` (numba's compiler lock serialises this)."""
        copies = {}

        def deepcopy_scope(scope, memo):
            entry = copies.get(id(scope))
            if entry is None:
                new = object.__new__(type(scope))
                memo[id(scope)] = new
                entry = copies[id(scope)] = (new, scope)  # (keeps `scope` and its id alive)
                for name, value in scope.__dict__.items():
                    new.__dict__[name] = copy.deepcopy(value, memo)
            return entry[0]

        _ir.Scope.__deepcopy__ = deepcopy_scope
        try:
            yield
        finally:
            del _ir.Scope.__deepcopy__

    def _callee(func_ir, expr):
        """The object a call ``expr`` calls, where the IR names it (a global, a closure
        variable or a module attribute), else None."""
        try:
            target = func_ir.get_definition(expr.func)
        except Exception:
            return None
        if getattr(target, "op", None) == "getattr":
            return guard(resolve_func_from_module, func_ir, target)
        return target.value if isinstance(target, _ir.Global | _ir.FreeVar) else None

    class PruningCompiler(_compiler.CompilerBase):
        """numba's nopython compiler with :class:`_PruneThenInline` (``pipeline_class``),
        whose functions call the servolab kernels they do not inline
        (:mod:`~servolab._jit.linking`)."""

        def define_pipelines(self):
            pm = _compiler.DefaultPassBuilder.define_nopython_pipeline(self.state)
            _swap_inlining(pm)
            at = next(i for i, (cls, _) in enumerate(pm.passes) if cls is _tp.NativeLowering)
            pm.passes.insert(at, (shared_code().library_pass, "servolab's code library"))
            pm.finalize()
            return [pm]

    return PruningCompiler


#: The hooks of :data:`PRIVATE_HOOKS` this numba lacks; if any, one
#: :class:`CompilerHooksMissing` warning at import and numba's own compiler.
MISSING_HOOKS = missing_hooks()
PruningCompiler = None if MISSING_HOOKS else _define_pruning_compiler()
if MISSING_HOOKS:
    warnings.warn(
        CompilerHooksMissing(
            f"numba {numba.__version__} lacks {', '.join(MISSING_HOOKS)}: servolab compiles "
            "its engines with numba's own pipeline (same results, slower first compiles); "
            "servolab was tested with the numba releases its pyproject.toml allows"
        ),
        stacklevel=2,
    )
