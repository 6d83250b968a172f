"""How a kernel is called: its machine code from compiled functions, a twin from Python.

numba gives each function it compiles a wrapper that unboxes Python arguments and boxes
the result (its ``cpython`` wrapper), an LLVM module more to build, optimise and compile.
A servolab kernel is almost always called from another compiled function, which calls
its machine code and never that wrapper: the sampled-data engine's first use compiled
about thirty wrappers that nothing called. A kernel is therefore compiled without it
(:class:`Kernel`), and a call from Python goes to the kernel's *Python twin*, the same
function compiled alike with the wrapper, made at the first such call
(:func:`python_twin`). Both are numba dispatchers of the same code with the same options
but the wrapper, so they give the same numbers; a kernel called both ways is compiled
twice, once for each.
"""

from __future__ import annotations

import threading
import types

from servolab._jit.locks import held, lock_path
from servolab._jit.pruning import MISSING_HOOKS

#: numba's option that leaves a compiled function's ``cpython`` wrapper out.
NO_WRAPPER = {"no_cpython_wrapper": True}
#: The attribute of a :class:`Kernel` that holds its Python twin, once made.
TWIN = "servolab_python_twin"
#: How the Python twin's function is named (its cache files too): the kernel's qualified
#: name and this.
TWIN_SUFFIX = ".python"

_lock = threading.Lock()


def _define_kernel_class():
    """Define :class:`Kernel` (numba has ``CPUDispatcher``: see ``PRIVATE_HOOKS``)."""
    from numba.core import sigutils
    from numba.core.compiler_lock import global_compiler_lock
    from numba.core.registry import CPUDispatcher

    class Kernel(CPUDispatcher):
        """numba's dispatcher of a kernel compiled without a ``cpython`` wrapper; a call from
        Python goes to its :func:`python_twin`. A compiled function that calls it types it,
        compiles it and calls its machine code as it would any numba dispatcher's, so
        ``signatures``, ``overloads`` and ``stats`` are those of the compiled callers' uses;
        the Python calls' are the twin's. Each signature is compiled under a lock that
        processes sharing the cache share (:meth:`compile`)."""

        def __call__(self, *args, **kwargs):
            twin = self.__dict__.get(TWIN) or python_twin(self)
            return twin(*args, **kwargs)

        def compile(self, sig):
            """numba's ``compile``; a signature not compiled here yet is compiled (or loaded
            from the disk cache) holding the kernel's lock (:mod:`~servolab._jit.locks`), so
            that processes sharing the cache compile it once between them."""
            args, _ = sigutils.normalize_signature(sig)
            if tuple(args) in self.overloads:
                return super().compile(sig)
            fn = self.py_func
            with global_compiler_lock, held(lock_path(f"{fn.__module__}.{fn.__qualname__}")):
                return super().compile(sig)

    Kernel.__qualname__ = "Kernel"  # found by pickle as servolab._jit.calls.Kernel
    return Kernel


Kernel = None if MISSING_HOOKS else _define_kernel_class()


def python_twin(kernel):
    """The dispatcher that runs ``kernel`` when Python calls it: the kernel's function
    compiled with the same options and the ``cpython`` wrapper, cached on disk apart (its
    qualified name ends in :data:`TWIN_SUFFIX`), made once. Anything else is its own twin:
    numba's own dispatcher (numba without servolab's hooks), the plain function
    (``NUMBA_DISABLE_JIT``)."""
    if Kernel is None or not isinstance(kernel, Kernel):
        return kernel
    with _lock:
        twin = kernel.__dict__.get(TWIN)
        if twin is None:
            from servolab._jit import compiled_kernel  # (the module that imports this one)

            fn = kernel.py_func
            copy = types.FunctionType(
                fn.__code__, fn.__globals__, fn.__name__, fn.__defaults__, fn.__closure__
            )
            copy.__qualname__ = fn.__qualname__ + TWIN_SUFFIX
            copy.__module__, copy.__doc__ = fn.__module__, fn.__doc__
            twin = compiled_kernel(copy)
            setattr(kernel, TWIN, twin)
    return twin


def has_python_wrapper(cres) -> bool:
    """Whether the compiled overload ``cres`` (an entry of a dispatcher's ``overloads``) has
    numba's ``cpython`` wrapper in the JIT: a function Python can call."""
    return bool(cres.library.get_pointer_to_function(cres.fndesc.llvm_cpython_wrapper_name))


__all__ = ["NO_WRAPPER", "TWIN", "TWIN_SUFFIX", "Kernel", "has_python_wrapper", "python_twin"]
