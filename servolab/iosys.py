"""python-control systems whose ``params`` are named scenario values.

:class:`ServoBlock` is the ``ct.NonlinearIOSystem`` of every servolab block (continuous,
:mod:`servolab.blocks`, and sampled, :mod:`servolab.sampled_blocks`); :class:`ServoLoop`
the ``ct.InterconnectedSystem`` of servolab's closed loops. See :mod:`servolab.blocks`
for what their params are and how overrides work.

A block's ``updfcn`` and ``outfcn`` take python-control's arguments, ``(t, x, u,
params)`` with ``params`` any dict of its named values (``P.updfcn(t, x, u, P.params)``
works); simulations call the kernels directly with the scenario packed once per run.
"""

from __future__ import annotations

import dataclasses
import difflib
import sys
import warnings
from collections.abc import Callable, Iterable, Sequence

import control as ct
import numpy as np

from servolab import model as md
from servolab.errors import ScenarioError
from servolab.params import Scenario

#: Below this |qdot| [rad/s] a linearisation of the exact sgn(qdot) differences across it.
SGN_BAND = 1e-3
_MODEL = "_servolab_model"  # the packed scenario, in a block's internal params only
_SCALARS = "_servolab_scalars"  # its ints and epar as Python numbers (see block_scalars)


def block_model(params: dict) -> md.Model:
    """The packed scenario a :class:`ServoBlock` hands its update and output functions."""
    return params[_MODEL]


def block_scalars(params: dict) -> tuple[tuple[int, ...], tuple[float, ...]]:
    """``Model.ints`` and ``Model.epar`` of the packed scenario as Python ints and floats.

    numba types a NumPy scalar argument (``m.epar[i]``) about 20 times slower than a
    Python float, so the blocks pass these (made once per simulation) to the kernels.
    """
    return params[_SCALARS]


def _pack_into(params: dict, sc: Scenario) -> None:
    m = md.pack(sc)
    params[_MODEL] = m
    params[_SCALARS] = (tuple(int(v) for v in m.ints), tuple(float(v) for v in m.epar))


def _suggest(key: str, known: Iterable[str]) -> str:
    close = difflib.get_close_matches(key, sorted(known), n=1)
    if close:
        return f" (did you mean {close[0]!r}?)"
    fields = [f.name for f in dataclasses.fields(Scenario)]
    close = difflib.get_close_matches(key, fields, n=1)
    return f" (did you mean {close[0]!r}? no block of this system has it)" if close else ""


def unknown_params_message(params: dict, known: Iterable[str]) -> str | None:
    """One line naming the keys of ``params`` not in ``known`` (None when all are known)."""
    known = set(known)
    unknown = sorted(k for k in params if k not in known)
    if not unknown:
        return None
    hints = "".join(_suggest(k, known) for k in unknown[:1])
    return f"unknown parameter(s) {unknown}{hints}; the blocks know {sorted(known)}"


def _unknown_keys(params: dict, known) -> None:
    message = unknown_params_message(params, known)
    if message:
        raise ScenarioError(message)


def known_params(system: ct.InputOutputSystem) -> set[str]:
    """Every param key that ``system`` or one of its subsystems declares."""
    keys = set(getattr(system, "params", {}) or {})
    for sub in getattr(system, "syslist", ()):
        keys |= known_params(sub)
    return keys


class ServoBlock(ct.NonlinearIOSystem):
    """A ``ct.NonlinearIOSystem`` whose params are named scenario values (module docstring).

    Before a simulation, linearisation or evaluation python-control hands the block its
    params (``_update_params``); the block then validates the new values through
    :meth:`Scenario.replace <servolab.params.Scenario.replace>` and packs the scenario
    once (:func:`servolab.model.pack`) for its update and output functions.
    """

    def __init__(
        self,
        updfcn,
        outfcn,
        *,
        scenario: Scenario,
        fields: Sequence[str],
        fixed: dict | None = None,
        **kw,
    ):
        self.scenario = scenario
        self.fields = tuple(fields)
        self._fixed = dict(fixed or {})  # settings fixed by the block's signals
        self._upd, self._outf = updfcn, outfcn  # kernels' callers, internal params
        super().__init__(
            None if updfcn is None else self._public(updfcn),
            None if outfcn is None else self._public(outfcn),
            params={f: getattr(scenario, f) for f in self.fields},
            **kw,
        )
        self._update_params(None)

    def _update_params(self, params):
        if params:
            frame = sys._getframe(1)
            if _from_interconnect(frame):
                _warn_unknown_in(frame.f_locals.get("self"), params)
            else:
                _unknown_keys(params, self.params)
        super()._update_params(params)
        self._last_key = None  # the outputs of the last (t, x, u) are stale
        cur = self._current_params
        self.current_scenario = self.scenario_of(cur)
        _pack_into(cur, self.current_scenario)
        cur.update(self._fixed)

    # python-control's fast paths, without its per-call asarray/reshape: the kernels'
    # callers return 1-D float arrays
    def _rhs(self, t, x, u):
        if self._upd is None:
            return np.zeros(0)
        return self._upd(t, x, u, self._current_params)

    def _out(self, t, x, u):
        if self._outf is None:
            return x
        # python-control settles an interconnect's outputs in up to len(syslist) + 1
        # passes per right-hand side, asking every block again with the same t, x, u
        key = (t, x.tobytes(), u.tobytes() if self._fixed.get("_out_reads_u", True) else b"")
        if key != self._last_key:
            self._last_key, self._last_out = key, self._outf(t, x, u, self._current_params)
        return self._last_out

    def _public(self, fcn: Callable) -> Callable:
        """``fcn`` as python-control calls it: ``(t, x, u, params)``, params a plain dict."""

        def call(t, x, u, params=None):
            x = np.asarray(x, dtype=float).reshape(-1)
            u = np.asarray(u, dtype=float).reshape(-1)
            return fcn(t, x, u, self.internal_params(params))

        call.__name__ = call.__qualname__ = fcn.__name__.lstrip("_")
        call.__doc__ = fcn.__doc__
        return call

    def internal_params(self, params: dict | None = None) -> dict:
        """The dict the kernels' callers read: ``params`` over the block's own, packed."""
        if params is not None and _MODEL in params:
            return params
        merged = dict(self.params)
        if params:  # python-control hands a block the keys of every block: take its own
            merged.update({k: v for k, v in params.items() if k in self.params})
        _pack_into(merged, self.scenario_of(merged))
        merged.update(self._fixed)
        return merged

    @property
    def current_params(self) -> dict:
        """The named params of the last simulation, evaluation or linearisation."""
        return {k: v for k, v in self._current_params.items() if not k.startswith("_")}

    @property
    def model(self) -> md.Model:
        """The packed scenario of the last simulation (:func:`servolab.model.pack`)."""
        return self._current_params[_MODEL]

    def scenario_of(self, params: dict) -> Scenario:
        """The block's scenario with the values of its fields in ``params`` (validated)."""
        return self.scenario.replace(**{f: params[f] for f in self.fields if f in params})

    def linearize(self, x0, u0=None, *args, **kwargs):  # noqa: D102 - python-control's
        x0, u0 = _unpack_operating_point(x0, u0)
        if "qdot" in self.state_labels:  # a plant, whatever its name
            _warn_at_sgn(self, np.atleast_1d(x0), kwargs.get("params"))
        kwargs.setdefault("copy_names", True)  # the linear system keeps the signal names
        return super().linearize(x0, u0, *args, **kwargs)


def _unpack_operating_point(x0, u0):
    """``(states, inputs)`` of a ``ct.OperatingPoint`` (as python-control's linearize)."""
    if isinstance(x0, ct.OperatingPoint):
        if x0.states is None:
            raise ScenarioError(
                "linearize: the OperatingPoint has no states (find_operating_point did not "
                "converge); use servolab.blocks.operating_point(loop, q=...)"
            )
        return np.asarray(x0.states, dtype=float), (x0.inputs if u0 is None else u0)
    return np.asarray(x0, dtype=float), u0


def _from_interconnect(frame) -> bool:
    """True when python-control's interconnect hands a block its merged params."""
    return frame.f_code is ct.InterconnectedSystem._update_params.__code__


def _warn_unknown_in(system, params: dict) -> None:
    """Warn when a key of ``params`` is declared by no block of ``system`` (a user's loop)."""
    if system is None or isinstance(system, ServoLoop):  # ServoLoop refuses them itself
        return
    message = unknown_params_message(params, known_params(system))
    if message:
        warnings.warn(
            f"{message}; python-control ignores such keys "
            "(servolab.blocks.check_params(sys, params) raises instead)",
            RuntimeWarning,
            stacklevel=4,
        )


def _warn_at_sgn(plant_block: ServoBlock, x: np.ndarray, params) -> None:
    """Warn when ``x`` puts the plant's exact sgn(qdot) friction inside a difference step."""
    sc = plant_block.scenario_of(params or {})
    qdot = float(x[1])
    exact = sc.friction in ("coulomb-viscous", "stribeck") and sc.friction_width == 0.0
    if exact and abs(qdot) < SGN_BAND and (sc.Tc > 0 or sc.friction == "stribeck"):
        warnings.warn(
            f"linearising the plant at qdot={qdot:g}, where its friction Tc*sgn(qdot) is not "
            "differentiable: the slope is a difference taken across the jump. Linearise with "
            "a smooth friction (params={'friction_width': 1e-3}, or "
            "servolab.analysis.linearize), or away from rest.",
            RuntimeWarning,
            stacklevel=3,
        )


class ServoLoop(ct.InterconnectedSystem):
    """``ct.InterconnectedSystem`` of servolab blocks that refuses unknown params.

    ``scenario`` is the scenario it was built from. For an equilibrium use
    :func:`servolab.blocks.operating_point` (``ct.find_operating_point`` alone, with
    every state free, does not converge on the adaptive loop).
    """

    scenario: Scenario

    def _update_params(self, params):
        if params:
            _unknown_keys(params, known_params(self))
        super()._update_params(params)

    def _compute_static_io(self, t, x, u):
        """The subsystems' inputs and outputs at (t, x, u), in one pass in :meth:`order`.

        python-control settles them by repeating passes over every subsystem until the
        inputs stop changing (up to ``len(syslist) + 1`` passes per call, for any
        feedthrough); here each subsystem is evaluated once, after every subsystem its
        outputs depend on: the same values (the tests compare them bit for bit), about
        half the time of a right-hand side. Falls back to python-control's passes where
        no such order exists (a loop of blocks that all read their inputs).
        """
        order = self.order()
        if order is None:
            return super()._compute_static_io(t, x, u)
        n_out = self.connect_map.shape[1]
        external = self.input_map @ u
        ylist = np.zeros(n_out + external.shape[0])
        for k in order:
            so, si, oo, ns, ni, no = self._offsets[k]
            uk = self.connect_map[si : si + ni] @ ylist[:n_out] + external[si : si + ni]
            ylist[oo : oo + no] = self.syslist[k]._out(t, x[so : so + ns], uk).reshape(-1)
        # every input, those of the subsystems that do not read them (evaluated early) too
        ulist = self.connect_map @ ylist[:n_out] + external
        ylist[n_out:] = ulist
        return ulist, ylist

    def order(self) -> list[int] | None:
        """The subsystems (indices of ``syslist``) in an order in which each one's inputs
        are known before it is evaluated; None if the feedthrough forms a loop.

        A servolab block whose outputs are its states (the estimator) or depend on t and
        x only (a plant without a ``noise`` input) does not pass its inputs through;
        every other subsystem, a user's own included, is taken to.
        """
        if getattr(self, "_order_of", None) is not self.connect_map:
            self._offsets = _subsystem_offsets(self.syslist)
            self._order, self._order_of = _evaluation_order(self, self._offsets), self.connect_map
        return self._order

    def linearize(self, x0, u0=None, *args, **kwargs):  # noqa: D102 - python-control's
        x0, u0 = _unpack_operating_point(x0, u0)
        x0 = np.atleast_1d(x0)
        start = 0
        for s in self.syslist:
            if isinstance(s, ServoBlock) and "qdot" in s.state_labels:
                merged = {**self.params, **(kwargs.get("params") or {})}
                _warn_at_sgn(s, x0[start : start + s.nstates], merged)
            start += s.nstates
        kwargs.setdefault("copy_names", True)  # the linear system keeps the signal names
        return super().linearize(x0, u0, *args, **kwargs)


def _reads_inputs(block) -> bool:
    """Whether the outputs of ``block`` may depend on its inputs (see ``ServoLoop.order``)."""
    if isinstance(block, ServoBlock):
        return block._outf is not None and block._fixed.get("_out_reads_u", True)
    return block.ninputs > 0


def _subsystem_offsets(syslist) -> list[tuple[int, ...]]:
    """Per subsystem: offsets of its states, inputs and outputs, and their numbers."""
    offsets, so, si, oo = [], 0, 0, 0
    for s in syslist:
        offsets.append((so, si, oo, s.nstates, s.ninputs, s.noutputs))
        so, si, oo = so + s.nstates, si + s.ninputs, oo + s.noutputs
    return offsets


def _evaluation_order(loop, offsets) -> list[int] | None:
    """A topological order of ``loop.syslist`` by the feedthrough of ``connect_map``
    (``offsets``: :func:`_subsystem_offsets` of the subsystems)."""
    cmap = np.asarray(loop.connect_map)
    needs = []
    for k, s in enumerate(loop.syslist):
        _, si, _, _, ni, _ = offsets[k]
        rows = cmap[si : si + ni]
        feeds = {j for j, (_, _, oo, _, _, no) in enumerate(offsets) if rows[:, oo : oo + no].any()}
        needs.append(feeds if _reads_inputs(s) else set())
    order, done = [], set()
    while len(order) < len(needs):
        ready = [k for k in range(len(needs)) if k not in done and needs[k] <= done]
        if not ready:
            return None
        order += ready
        done.update(ready)
    return order
