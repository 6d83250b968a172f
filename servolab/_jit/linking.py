"""Shared machine code: a kernel is compiled once and called, not compiled again into its callers.

numba links the LLVM module of every compiled function a function calls into the caller's
module, then optimises and compiles the whole again (``CodeLibrary.finalize``), so that
LLVM may inline it: a kernel called from ten functions is compiled eleven times. The
sampled-data engine's loop calls about forty kernels, and its first compile re-optimised
and re-emitted all of them (half of its LLVM time). For servolab's own functions (compiled
by :class:`~servolab._jit.pruning.PruningCompiler`) a callee that is a servolab kernel is not
linked in: the caller's machine code calls the kernel's, which the JIT already holds
(:func:`shared_code`). Where a kernel is worth inlining, servolab inlines it in numba's IR
instead (:mod:`~servolab._jit.inlining`), and that is unchanged. The results are the same
to the bit (no fast-math: inlining does not change the floating-point operations).

A caller's disk-cache entry then holds a call of its callees' machine code, so it names
them (module, name, argument types; :data:`DEPENDENCIES`). Loading the entry loads them
first. A kernel's machine code has the same name in every process (:func:`stable_uid`):
numba names a compiled function by a counter of the process, so a process that had
compiled its own copy of a callee (two processes meeting an empty cache together: the test
suite's workers, ``python -m derivations``) called it by another name than the cached
caller did, and compiled the caller again. An entry that still calls a symbol that is not
the one now loaded is compiled again, not loaded: the JIT would abort the process on a
symbol it cannot resolve.
"""

from __future__ import annotations

import functools
import hashlib
import importlib
import sys
from typing import NamedTuple

#: The attribute of a kernel's code library that says how to load it in another process:
#: (module, qualified name, argument types).
ORIGIN = "servolab_origin"
#: The attribute of a caller's code library that lists the :data:`ORIGIN` of every kernel
#: it calls without having linked it in.
DEPENDENCIES = "servolab_dependencies"
#: How the names of functions numba compiled begin in machine code (Itanium mangling):
#: a declared one that the JIT does not hold is a callee not loaded.
SYMBOL_PREFIX = "_ZN"


class SharedCode(NamedTuple):
    """What :func:`shared_code` defines: the pass that gives a servolab function its code
    library (``library_pass``, before numba's lowering) and the disk cache that records
    and loads a caller's callees (``cache``, a numba ``FunctionCache``)."""

    library_pass: type
    cache: type


def _origin(module: str, qualname: str, args) -> tuple | None:
    """How to find a compiled function again: a module-level function only."""
    return None if "." in qualname else (module, qualname, tuple(args))  # also "<locals>"


def stable_uid(module: str, qualname: str) -> int:
    """The number numba puts in the machine-code name of the kernel ``module.qualname``
    (an ABI tag ``v<uid>`` of its Itanium-mangled name) in place of its counter of the
    process's compiled functions: the same in every process, so that a cached caller's call
    of a kernel names the kernel as any process compiles or loads it."""
    return int(hashlib.sha256(f"{module}:{qualname}".encode()).hexdigest()[:15], 16)


#: The function that owns the stable name of each (module, qualified name) in this process.
_OWNERS: dict[tuple[str, str], object] = {}


def _canonical(func_id) -> bool:
    """Whether the function numba compiles (``func_id``) is its module's function of that
    name, the one :func:`_load` finds, and the first of that name here. A copy (made by
    exec, or a reloaded module's) keeps numba's own counter, so that two functions never
    share a name in the JIT."""
    func, key = func_id.func, (func_id.modname, func_id.func_qualname)
    found = getattr(sys.modules.get(key[0]), key[1], None)
    return getattr(found, "py_func", None) is func and _OWNERS.setdefault(key, func) is func


def _load(dependencies) -> bool:
    """Compile or load every callee of :data:`DEPENDENCIES`; False if one cannot be."""
    for module, qualname, args in dependencies:
        try:
            getattr(importlib.import_module(module), qualname).compile(args)
        except Exception:  # a renamed kernel, a failing compile: the caller is compiled
            return False
    return True


@functools.cache
def shared_code() -> SharedCode:
    """Define the library class, the pass and the cache (numba has its hooks: see
    :data:`servolab._jit.pruning.PRIVATE_HOOKS`)."""
    from llvmlite import binding as llvm
    from numba.core import sigutils
    from numba.core.caching import CompileResultCacheImpl, FunctionCache
    from numba.core.codegen import JITCodeLibrary
    from numba.core.compiler_machinery import LoweringPass, register_pass

    class SharedCodeLibrary(JITCodeLibrary):
        """numba's code library, less the servolab kernels it would link in and compile again."""

        def finalize(self):
            shared = [lib for lib in self._linking_libraries if getattr(lib, ORIGIN, None)]
            for lib in shared:
                self._reload_init.update(lib._reload_init)
            origins = dict.fromkeys(getattr(lib, ORIGIN) for lib in shared)
            setattr(self, DEPENDENCIES, tuple(origins))
            self._linking_libraries = [lib for lib in self._linking_libraries if lib not in shared]
            super().finalize()

    @register_pass(mutates_CFG=False, analysis_only=True)
    class SharedCodeLibraryPass(LoweringPass):
        """Give the function a :class:`SharedCodeLibrary` (numba's lowering makes a plain one
        where none is given) that knows where the function comes from (:data:`ORIGIN`)."""

        _name = "servolab_shared_code_library"

        def __init__(self):
            LoweringPass.__init__(self)

        def run_pass(self, state):
            fid = state.func_ir.func_id
            origin = _origin(fid.modname, fid.func_qualname, state.args)
            if origin is not None and _canonical(fid):
                fid.unique_id = stable_uid(fid.modname, fid.func_qualname)
                fid.unique_name = f"{fid.func_qualname}${fid.unique_id}"
            if state.library is None:
                library = SharedCodeLibrary(state.targetctx.codegen(), fid.func_qualname)
                library.enable_object_caching()
                setattr(library, ORIGIN, origin)
                state.library = library
            return False

    def resolved(codegen, libdata) -> bool:
        """Whether every compiled function the cached code calls but does not hold is one the
        JIT holds (numba links the rest in; a false "no" costs a compile)."""
        _, kind, data = libdata
        if kind != "object":
            return False
        module = llvm.parse_bitcode(data[1])
        return all(
            codegen._engine.is_symbol_defined(fn.name)
            for fn in module.functions
            if fn.is_declaration and fn.name.startswith(SYMBOL_PREFIX)
        )

    class SharedCodeImpl(CompileResultCacheImpl):
        """numba's cached compile result, with the callees it calls (:data:`DEPENDENCIES`)."""

        def reduce(self, cres):
            return (getattr(cres.library, DEPENDENCIES, ()), super().reduce(cres))

        def rebuild(self, target_context, payload):
            if not (isinstance(payload, tuple) and len(payload) == 2):
                return None  # numba's own entry (a NUMBA_CACHE_DIR of older code): compiled
            dependencies, inner = payload
            # with no callee left out, every compiled function the code calls is linked in
            if dependencies and not (
                _load(dependencies) and resolved(target_context.codegen(), inner[0])
            ):
                return None  # compiled again (and saved) by the caller of the cache
            return super().rebuild(target_context, inner)

    class SharedCodeCache(FunctionCache):
        """numba's disk cache of a function whose callees are shared (:class:`SharedCodeImpl`);
        a loaded kernel's library knows where it comes from (:data:`ORIGIN`)."""

        _impl_class = SharedCodeImpl

        def load_overload(self, sig, target_context):
            cres = super().load_overload(sig, target_context)
            if cres is not None:
                args, _ = sigutils.normalize_signature(sig)
                fn = self._py_func
                setattr(cres.library, ORIGIN, _origin(fn.__module__, fn.__qualname__, args))
            return cres

    return SharedCode(SharedCodeLibraryPass, SharedCodeCache)


__all__ = ["DEPENDENCIES", "ORIGIN", "SYMBOL_PREFIX", "SharedCode", "shared_code", "stable_uid"]
