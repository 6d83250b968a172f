"""The one place where kernels are compiled.

Every kernel is a plain function of floats and 1-D/2-D float64 arrays, compiled with
numba in ``nopython`` mode and cached on disk (``cache=True``), so a second process
loads the machine code instead of compiling again. Setting the environment variable
``NUMBA_DISABLE_JIT=1`` runs the same functions as plain Python (useful for debugging).

numba's cache checks only the source file of the cached function, not the files of the
functions it calls: after an edit of ``kernels/laws.py`` the cached ``engine.integrate``
would still run the old law. servolab therefore keeps its cache in a directory named by
a hash of every compiled source file, so any edit gives a fresh cache. A user's own
``NUMBA_CACHE_DIR`` is respected as it is.
"""

from __future__ import annotations

import contextlib
import copy
import hashlib
import importlib
import os
import sys
import threading
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import TypeVar

try:
    import fcntl
except ImportError:  # not on Windows: compiles there take no lock
    fcntl = None

import numba
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic

F = TypeVar("F", bound=Callable)
_PACKAGE = Path(__file__).resolve().parent


def source_hash(root: Path = _PACKAGE) -> str:
    """Hash of every source file below ``root`` (all may hold compiled functions)."""
    digest = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        digest.update(path.relative_to(root).as_posix().encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


def _cache_dir() -> str:
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "servolab", f"numba-{numba.__version__}-{source_hash()}")


if not os.environ.get("NUMBA_CACHE_DIR"):
    numba.config.CACHE_DIR = _cache_dir()


#: Rough first-compile time [s] of a configuration of each engine, measured by
#: ``benchmarks/engines.py`` (2 cores); the first-use message quotes it. The sampled-data
#: engine's first configuration also compiles the kernels all of them share (later ones
#: take about 2 s).
COMPILE_SECONDS = {"fast": 8, "sampled": 6}
_announced: set[tuple[str, str]] = set()
#: The environment variable that silences the first-use line when it is ``0``.
NOTICE_VARIABLE = "SERVOLAB_COMPILE_NOTICE"
_announce_lock = threading.Lock()


def in_disk_cache(fn) -> bool:
    """Whether numba's disk cache holds compiled code of the dispatcher ``fn``."""
    cache = getattr(fn, "_cache", None)
    index = getattr(getattr(cache, "_cache_file", None), "_index_path", None)
    return bool(fn.signatures) or (index is not None and os.path.exists(index))


def announce_first_use(engine: str, functions, what: str = "") -> bool:
    """Say on stderr, once per process, that ``engine`` (for ``what``) is to be compiled.

    ``what`` names a configuration of an engine that is compiled per configuration (the
    fast engine: :func:`servolab.engine.compiled`); each is announced once. Nothing is
    printed when every one of ``functions`` (the compiled entry points) is already in
    this process or in the disk cache, or when numba is disabled. Returns whether the
    line was printed. ``SERVOLAB_COMPILE_NOTICE=0`` in the environment silences it (the
    book build sets it: a page should not show its build machine's compiles).
    """
    if numba.config.DISABLE_JIT or os.environ.get(NOTICE_VARIABLE) == "0":
        return False
    with _announce_lock:
        if (engine, what) in _announced:
            return False
        _announced.add((engine, what))
        if all(in_disk_cache(fn) for fn in functions):
            return False
        seconds = COMPILE_SECONDS.get(engine, 30)
        scope = (
            f" for {what} with numba (about {seconds} s on a 2-core machine); each "
            "configuration is compiled once"
            if what
            else f" with numba (about {seconds} s on a 2-core machine); this happens once"
        )
        print(
            f"servolab: compiling the {engine} engine{scope}, later runs load it from "
            f"{numba.config.CACHE_DIR}",
            file=sys.stderr,
            flush=True,
        )
        return True


#: Modules whose compiled functions get the kernels inlined (see :func:`kernel`).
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
    {"configured_step", "control_output", "regressor", "estimator_rate", "adaptation_rate"}
)


#: Kernels compiled as one function, with every kernel they call inlined: the trees of
#: small kernels the sampled-data engine calls (compiled once, shared by its
#: configurations), where compiling each small kernel on its own cost more than the tree.
FLATTENED = frozenset({"zoh_step", "differentiator_update", "filter_bank_rates"})


def _inline_wanted(caller, name: str) -> bool:
    """Whether the kernel ``name`` is inlined into the function ``caller`` (a numba
    ``FunctionIdentity``)."""
    module = caller.modname
    if caller.func_name in FLATTENED:
        return True
    if module in INLINE_KERNELS_INTO:
        return name not in CALLED_NOT_INLINED
    return module in INLINE_DISPATCHERS_INTO and name in DISPATCHERS


def _into_the_engine(expr, caller_ir, callee_ir) -> bool:
    """numba inlining cost model: inline a kernel into the fast engine (and a dispatching
    kernel into the sampled-data engine) only (:func:`_inline_wanted`)."""
    return _inline_wanted(caller_ir.func_id, callee_ir.func_id.func_name)


def _pipeline() -> dict:
    """The compiler option of every kernel and engine function: :class:`PruningCompiler`
    (defined below), or numba's own where numba lacks its hooks (:data:`MISSING_HOOKS`)."""
    return {} if PruningCompiler is None else {"pipeline_class": PruningCompiler}


def kernel(fn: F) -> F:
    """Compile ``fn`` as a servolab kernel (numba ``njit``, cached, no fastmath).

    Inlined at numba-IR level into the fast engine (:data:`INLINE_KERNELS_INTO`), the
    dispatching kernels into the sampled-data engine (:data:`DISPATCHERS`), every kernel
    into a :data:`FLATTENED` one, and into nothing else. A call between compiled
    functions reference-counts each array argument (about sixty per right-hand side);
    inlining halves the fast engine's time. Everywhere else (the blocks, the
    discrete-time controller, the emulator) a kernel stays a plain call, so their first
    compile is not lengthened by it. Compiled by :class:`PruningCompiler` (which decides
    on inlining without translating every callee) where numba has its hooks.
    """
    return numba.njit(cache=True, nogil=True, inline=_into_the_engine, **_pipeline())(fn)


def engine_function(fn: F) -> F:
    """Compile an engine-level function (numba ``njit``, cached, not inlined).

    For helpers of the fast engine that are the same for every configuration.
    """
    return numba.njit(cache=True, nogil=True)(fn)


def inlined_engine_function(fn: F) -> F:
    """Compile an engine-level function that is inlined (numba IR) into its callers.

    For the fast engine's closed-loop right-hand side and RK4 step, each with one call
    site: a call of a compiled function reference-counts each array argument, and the
    right-hand side takes about twenty of them four times a step. They are closures of
    one configuration (:mod:`servolab.engine`), never compiled on their own.
    """
    return numba.njit(nogil=True, inline="always")(fn)


@intrinsic
def borrow(typingctx, arr):
    """A view of the array ``arr`` that does not own it (no reference count).

    numba counts references to an array's memory atomically at every view, tuple
    unpacking and call boundary: in the fast engine's loop that was about 80 % of the
    run time (``perf``). A borrowed view has the same data, shape and strides but no
    memory-info pointer, so reference counting is a no-op on it and on every view of
    it. The caller must keep ``arr`` alive while the view is used: borrow only the
    arguments of a compiled function, inside it (the caller holds them for the call).
    """
    if not isinstance(arr, numba.types.Array):
        return None

    def codegen(context, builder, signature, args):
        src = context.make_array(arr)(context, builder, value=args[0])
        out = context.make_array(arr)(context, builder)
        out.meminfo = cgutils.get_null_value(out.meminfo.type)
        out.parent = cgutils.get_null_value(out.parent.type)
        out.nitems = src.nitems
        out.itemsize = src.itemsize
        out.data = src.data
        out.shape = src.shape
        out.strides = src.strides
        return out._getvalue()

    return arr(arr), codegen


def _literal(n) -> int:
    """The value of a compile-time integer constant (numba ``IntegerLiteral``)."""
    return n.literal_value if isinstance(n, types.IntegerLiteral) else -1


def _borrowed_c_view(context, builder, src, dest_type, shape):
    """A borrowed view (see :func:`borrow`) of the C-contiguous array ``src``, of ``shape``.

    ``src`` is the source's array structure (``context.make_array``); ``shape`` a list of
    ints (compile-time constants) or LLVM values (run time).
    """
    out = context.make_array(dest_type)(context, builder)
    intp = context.get_value_type(types.intp)
    dims = [d if not isinstance(d, int) else intp(d) for d in shape]
    itemsize = context.get_abi_sizeof(context.get_data_type(dest_type.dtype))
    strides, acc = [], intp(itemsize)
    for d in reversed(dims):
        strides.insert(0, acc)
        acc = builder.mul(acc, d)
    nitems = intp(1)
    for d in dims:
        nitems = builder.mul(nitems, d)
    out.meminfo = cgutils.get_null_value(out.meminfo.type)
    out.parent = cgutils.get_null_value(out.parent.type)
    out.nitems = nitems
    out.itemsize = src.itemsize
    out.data = src.data
    out.shape = cgutils.pack_array(builder, dims)
    out.strides = cgutils.pack_array(builder, strides)
    return out._getvalue()


@intrinsic
def fixed(typingctx, arr, n):
    """A borrowed view of ``arr`` (C-contiguous) whose rows have the constant length ``n``.

    ``n`` must be a compile-time constant (a global or a closure variable of the
    compiled function). For a 1-D ``arr`` the view is ``arr[:n]``, for a 2-D one its
    first dimension stays. Every slice of the view at constant bounds then has a
    constant length too, so the kernels' loops over it have constant trip counts, which
    the compiler unrolls and vectorises: the fast engine is compiled per state size for
    this (:mod:`servolab.engine`). The caller guarantees ``n`` <= the true length, and
    must keep ``arr`` alive (as for :func:`borrow`).
    """
    if not (isinstance(arr, types.Array) and arr.layout == "C" and arr.ndim in (1, 2)):
        return None
    if _literal(n) < 0:
        return None
    width = _literal(n)

    def codegen(context, builder, signature, args):
        src = context.make_array(arr)(context, builder, value=args[0])
        shape = [width] if arr.ndim == 1 else [cgutils.unpack_tuple(builder, src.shape)[0], width]
        return _borrowed_c_view(context, builder, src, arr, shape)

    return arr(arr, n), codegen


@intrinsic
def square(typingctx, vec, p):
    """A borrowed (p, p) C view of the first p*p entries of the 1-D C array ``vec``.

    For P1 and its rate in the closed-loop state (row major): ``vec.reshape((p, p))``
    without numba's run-time reshape call. ``p`` must be a compile-time constant; the
    caller guarantees ``vec`` has p*p entries and keeps it alive.
    """
    if not (isinstance(vec, types.Array) and vec.ndim == 1 and vec.layout == "C"):
        return None
    if _literal(p) < 0:
        return None
    size = _literal(p)
    ret = types.Array(vec.dtype, 2, "C")

    def codegen(context, builder, signature, args):
        src = context.make_array(vec)(context, builder, value=args[0])
        return _borrowed_c_view(context, builder, src, ret, [size, size])

    return ret(vec, p), codegen


def specialised_function(fn: F, name: str) -> F:
    """Compile a closure made for one configuration (numba ``njit``), cached under ``name``.

    ``name`` must describe the configuration completely: it names the cache files (one
    index per configuration) and keys the cache entry (:class:`_KeyedCache`). Call it
    the first time through :func:`first_call`, so that processes sharing the cache
    compile it once between them.
    """
    fn.__qualname__ = f"{fn.__qualname__.split('.<locals>')[0]}.{name}"
    dispatcher = numba.njit(nogil=True, **_pipeline())(fn)
    dispatcher.servolab_name = name
    if _KeyedCache is not None:
        dispatcher._cache = _KeyedCache(fn, name)
    return dispatcher


def first_call(dispatcher, *args) -> None:
    """Compile ``dispatcher`` (a :func:`specialised_function`) for ``args``, or load it
    from the disk cache, holding a lock on its name in the cache folder.

    Processes that share the cache (the test suite's workers, the notebooks' kernels,
    a sweep's processes) and meet a configuration at the same time would otherwise
    each compile it; with the lock, the first compiles and saves it, the others wait and
    then load it. Nothing is done when this process has it compiled already, or numba
    is disabled; where the folder cannot be written, it is compiled without the lock.
    """
    if numba.config.DISABLE_JIT or dispatcher.signatures:
        return
    signature = tuple(dispatcher.typeof_pyval(a) for a in args)
    path = Path(numba.config.CACHE_DIR) / f"{dispatcher.servolab_name}.lock"
    try:
        if fcntl is None:
            raise OSError("no fcntl")
        path.parent.mkdir(parents=True, exist_ok=True)
        handle = open(path, "a")
    except OSError:
        dispatcher.compile(signature)
        return
    with handle:
        fcntl.flock(handle, fcntl.LOCK_EX)
        try:
            dispatcher.compile(signature)
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


# -- pruning while inlining ------------------------------------------------------------
# numba inlines every call of an inlinable function first and prunes the branches that
# are dead (their condition is a compile-time constant) afterwards: the fast engine of one
# configuration would inline the kernels of every law, controller and basis and then
# drop all but one, and copying the grown IR (quadratic in its size) was a third of the
# compile. The pass below prunes before each round of inlining, so the kernels of a dead
# branch are never inlined. It uses numba's documented compiler-extension API
# (``pipeline_class``, ``register_pass``), numba's own inlining step and a few of numba's
# internals (``PRIVATE_HOOKS``): where a numba release lacks one, every kernel and engine
# compiles with numba's own pipeline instead, and one ``CompilerHooksMissing`` says so.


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
        """numba's nopython compiler with :class:`_PruneThenInline` (``pipeline_class``)."""

        def define_pipelines(self):
            pm = _compiler.DefaultPassBuilder.define_nopython_pipeline(self.state)
            _swap_inlining(pm)
            return [pm]

    return PruningCompiler


def _define_keyed_cache():
    """Define :class:`_KeyedCache` (numba's ``FunctionCache`` exists) and return it."""
    from numba.core.caching import FunctionCache

    class _KeyedCache(FunctionCache):
        """numba's disk cache of a function, keyed by ``key`` instead of its closure variables.

        numba keys a closure's cache entry by a pickle of its closure variables; the
        compiled functions a specialised engine's closure calls pickle with a random id, so
        that key would change in every process. ``key`` (a description of everything the
        closure variables are made from) is stable.
        """

        def __init__(self, py_func, key: str):
            super().__init__(py_func)
            self._key = key

        def _index_key(self, sig, codegen):
            code = hashlib.sha256(self._py_func.__code__.co_code).hexdigest()
            return (sig, codegen.magic_tuple(), (code, self._key))

    return _KeyedCache


#: The hooks of :data:`PRIVATE_HOOKS` this numba lacks; if any, one
#: :class:`CompilerHooksMissing` warning at import and numba's own compiler.
MISSING_HOOKS = missing_hooks()
PruningCompiler = None if MISSING_HOOKS else _define_pruning_compiler()
_KeyedCache = None if "numba.core.caching.FunctionCache" in MISSING_HOOKS else _define_keyed_cache()
if MISSING_HOOKS:
    warnings.warn(
        CompilerHooksMissing(
            f"numba {numba.__version__} lacks {', '.join(MISSING_HOOKS)}: servolab compiles "
            "its engines with numba's own pipeline (same results, slower first compiles); "
            "servolab was tested with the numba releases its pyproject.toml allows"
        ),
        stacklevel=2,
    )
