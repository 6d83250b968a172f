"""Borrowed views: arrays that count no references, of constant shape where asked.

numba counts references to an array's memory atomically at every view, tuple unpacking
and call boundary. The fast engine's loop runs on the views made here (:func:`borrow`,
:func:`fixed`, :func:`square`), which share the data of arrays its caller holds; the
discrete controller's step takes P1 from its state with :func:`square`. With numba
disabled (``NUMBA_DISABLE_JIT=1``) they are NumPy's own views.
"""

from __future__ import annotations

import numba
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic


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

    For P1 and its rate in a state vector (row major): ``vec.reshape((p, p))`` without
    numba's reshape, whose implementation is compiled into every function that reshapes
    (a quarter of a second of the sampled-data engine's first compile). A compile-time
    constant ``p`` gives a view of constant shape (see :func:`fixed`), a run-time integer
    one of run-time shape. The caller guarantees ``vec`` has at least p*p entries and
    keeps it alive.
    """
    if not (isinstance(vec, types.Array) and vec.ndim == 1 and vec.layout == "C"):
        return None
    if not isinstance(p, types.Integer):
        return None
    size = _literal(p)
    ret = types.Array(vec.dtype, 2, "C")

    def codegen(context, builder, signature, args):
        src = context.make_array(vec)(context, builder, value=args[0])
        if size >= 0:
            dim = size
        else:
            dim = context.cast(builder, args[1], p, types.intp)
        return _borrowed_c_view(context, builder, src, ret, [dim, dim])

    return ret(vec, p), codegen


if numba.config.DISABLE_JIT:  # plain Python (NUMBA_DISABLE_JIT=1): views as NumPy makes them

    def borrow(arr):  # noqa: D103 - the compiled one's docstring says it
        return arr

    def fixed(arr, n):  # noqa: D103
        return arr[:n] if arr.ndim == 1 else arr[:, :n]

    def square(vec, p):  # noqa: D103
        return vec[: p * p].reshape((p, p))
