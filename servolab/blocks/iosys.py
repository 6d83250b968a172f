"""The plumbing of servolab's python-control blocks, on python-control's public API only.

Every block of :mod:`servolab.blocks` and :mod:`servolab.blocks.sampled_loop` is a
:class:`ServoBlock`, a ``ct.NonlinearIOSystem`` built with python-control's public
constructor: its ``updfcn`` and ``outfcn`` are ``functools.partial`` objects of
module-level functions with a :class:`BlockData` (the block's scenario, the fields it
takes as params and the settings fixed by its signals), so a block and any loop of
blocks pickle and go to a process pool.

**Params.** As python-control's own blocks, a block reads the keys of ``params`` it
knows (its ``fields``) and ignores the rest: an interconnected system hands every
subsystem the merged params of all of them. A misspelt key is caught where servolab is
called: :func:`check_params` (also called by ``blocks.closed_loop(..., params=)``).

**Speed.** Packing the scenario (:func:`servolab.data.layout.pack`, with the validation of the
new values by :meth:`Scenario.replace <servolab.data.scenario.Scenario.replace>`) takes about
0.2 ms; a block's function runs several times per right-hand side. python-control hands
a block the same params dict for a whole simulation (linearisation, operating point), and
its copies of a dict hold the same objects, so :meth:`BlockData.packed` remembers the
packed scenario for the objects under the block's keys (compared by identity) and packs
again only when one of them changes. python-control's interconnect settles a loop's
signals by repeating passes over every block (four for the closed loop); :func:`one_pass`
makes the same loop as one system that evaluates each block once, in the order of its
connections (the blocks engine's).
"""

from __future__ import annotations

import dataclasses
import difflib
import operator
import warnings
from collections.abc import Iterable, Sequence
from functools import partial
from typing import Any, NamedTuple

import control as ct
import numpy as np

from servolab.data import layout as md
from servolab.data.scenario import Scenario
from servolab.errors import ScenarioError

#: Below this |qdot| [rad/s] a linearisation of the exact sgn(qdot) differences across it.
SGN_BAND = 1e-3
_MISSING = object()  # a field absent from a params dict: the block's own value


class Packed(NamedTuple):
    """A block's scenario packed for its kernels (see :meth:`BlockData.packed`)."""

    scenario: Scenario
    model: md.Model
    #: ``model.ints`` and ``model.epar`` as Python ints and floats: numba types a NumPy
    #: scalar argument (``m.epar[i]``) about 20 times slower than a Python float.
    ints: tuple[int, ...]
    epar: tuple[float, ...]
    #: plain tuples made from the model once per packing (``blocks._bundle``)
    bundles: dict


class BlockData:
    """What a block's update and output functions know besides ``(t, x, u, params)``.

    Pickles without its memo (:meth:`packed`, the last outputs), which is rebuilt.

    Parameters
    ----------
    scenario : Scenario
        The block's scenario: the values of its ``fields`` that ``params`` lacks, and
        what sets the block's size.
    fields : sequence of str
        The scenario fields the block takes as ``params``.
    **settings
        Fixed by the block's signals when it is built (which input carries ``Td``, ...).
    """

    def __init__(self, scenario: Scenario, fields: Sequence[str], **settings: Any):
        self.scenario = scenario
        self.fields = tuple(fields)
        self.settings = settings
        self.memo: dict = {}

    def __getstate__(self) -> dict:
        return {k: v for k, v in self.__dict__.items() if k != "_getter"} | {"memo": {}}

    def default_params(self) -> dict:
        """The block's ``params``: its fields' values in the scenario."""
        return {f: getattr(self.scenario, f) for f in self.fields}

    def scenario_of(self, params: dict | None) -> Scenario:
        """The block's scenario with the values of its fields in ``params`` (validated)."""
        if not params:
            return self.scenario
        return self.scenario.replace(**{f: params[f] for f in self.fields if f in params})

    def packed(self, params: dict | None, t: float | None = None) -> Packed:
        """The scenario of ``params`` packed, remembered while ``params`` holds the same
        objects under the block's fields (python-control's copies of a params dict do).

        ``t``: the time of the evaluation. python-control asks a block's functions
        several times at one ``t`` with one params dict per right-hand side; for those
        the objects are compared at the first call only (an in-place change of a dict
        between two calls at one ``t`` goes unseen: pass a new dict instead).
        """
        memo = self.memo
        last = memo.get("packed")
        if last is not None:
            if t is not None and t == memo["t"] and memo["params"] is params:
                return last
            values = self._values(params)
            if all(map(operator.is_, values, memo["values"])):
                memo["t"], memo["params"] = t, params
                return last
        else:
            values = self._values(params)
        sc = self.scenario_of(params)
        m = md.pack(sc)
        last = Packed(sc, m, tuple(int(v) for v in m.ints), tuple(float(v) for v in m.epar), {})
        memo.clear()  # outputs remembered for the old values are stale
        memo.update(packed=last, params=params, values=values, t=t)
        return last

    def _values(self, params: dict | None) -> tuple:
        """The objects under the block's fields in ``params`` (``_MISSING`` if absent)."""
        get = self.__dict__.get("_getter")
        if get is None:
            get = self._getter = operator.itemgetter(*self.fields, self.fields[0])
        try:
            return get(params)
        except (KeyError, TypeError):  # a field missing (a dict of yours), or None
            return tuple((params or {}).get(f, _MISSING) for f in self.fields)


def block_data(system: ct.InputOutputSystem) -> BlockData | None:
    """The :class:`BlockData` of a servolab block (None for any other system)."""
    if isinstance(system, ServoBlock):
        return system.data
    for fcn in (getattr(system, "updfcn", None), getattr(system, "outfcn", None)):
        for arg in getattr(fcn, "args", ()):
            if isinstance(arg, BlockData):
                return arg
    return None


def _suggest(key: str, known: Iterable[str]) -> str:
    close = difflib.get_close_matches(key, sorted(known), n=1)
    if close:
        return f" (did you mean {close[0]!r}?)"
    fields = [f.name for f in dataclasses.fields(Scenario)]
    if key in fields:
        return f" ({key!r} is fixed when a block is built: pass it to servolab.scenarios.get)"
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


def known_params(system: ct.InputOutputSystem) -> set[str]:
    """Every param key that ``system`` or one of its subsystems declares."""
    keys = set(getattr(system, "params", {}) or {})
    for sub in getattr(system, "syslist", ()):
        keys |= known_params(sub)
    return keys


def check_params(system: ct.InputOutputSystem, params: dict | None) -> None:
    """Raise :class:`~servolab.errors.ScenarioError` for a key no block of ``system`` knows.

    python-control hands every block of an interconnected system every key of
    ``params`` and each block takes the ones it knows, so a misspelt ``{"kapa": 5}``
    would be ignored: call this first, and it fails naming the key and the nearest
    known one. Keys are those of ``system.params`` and of its subsystems' ``params``
    (at any depth: a loop of your own around servolab blocks too).
    """
    message = unknown_params_message(params or {}, known_params(system))
    if message:
        raise ScenarioError(message)


class ServoBlock(ct.NonlinearIOSystem):
    """A ``ct.NonlinearIOSystem`` whose params are named scenario values.

    Built with python-control's public constructor (``updfcn``, ``outfcn``, ``params``
    and the signal names); it adds :attr:`scenario` and :attr:`fields`, and its
    :meth:`linearize` warns when it would difference the plant's exact sgn(qdot).
    """

    def __init__(self, updfcn, outfcn, *, data: BlockData, **kw):
        if updfcn is None:  # a static block (python-control would put a lambda there)
            updfcn, kw["states"] = no_state_rate, 0
        super().__init__(updfcn, outfcn, params=data.default_params(), **kw)
        self.data = data  #: the block's :class:`BlockData`

    @property
    def scenario(self) -> Scenario:
        """The scenario the block was built from."""
        return self.data.scenario

    @property
    def fields(self) -> tuple[str, ...]:
        """The scenario fields the block takes as ``params``."""
        return self.data.fields

    def scenario_of(self, params: dict | None = None) -> Scenario:
        """The block's scenario with the values of its fields in ``params`` (validated)."""
        return self.data.scenario_of(params)

    def linearize(self, x0, u0=None, *args, **kwargs):  # noqa: D102 - python-control's
        x0, u0 = unpack_operating_point(x0, u0)
        if "qdot" in self.state_labels:  # a plant, whatever its name
            warn_at_sgn(self, np.atleast_1d(x0), kwargs.get("params"))
        kwargs.setdefault("copy_names", True)  # the linear system keeps the signal names
        return super().linearize(x0, u0, *args, **kwargs)


def no_state_rate(t, x, u, params) -> np.ndarray:
    """The update function of a static block: no state, no rate."""
    return np.zeros(0)


def unpack_operating_point(x0, u0):
    """``(states, inputs)`` of a ``ct.OperatingPoint`` (as python-control's linearize)."""
    if isinstance(x0, ct.OperatingPoint):
        if x0.states is None:
            raise ScenarioError(
                "linearize: the OperatingPoint has no states (find_operating_point did not "
                "converge); use servolab.blocks.operating_point(loop, q=...)"
            )
        return np.asarray(x0.states, dtype=float), (x0.inputs if u0 is None else u0)
    return np.asarray(x0, dtype=float), u0


def warn_at_sgn(plant_block: ServoBlock, x: np.ndarray, params, stacklevel: int = 3) -> None:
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
            stacklevel=stacklevel,
        )


class ServoLoop(ct.InterconnectedSystem):
    """A ``ct.InterconnectedSystem`` of servolab blocks that pickles.

    Made by :func:`servolab.blocks.closed_loop` from the connections python-control's
    ``ct.interconnect`` resolves by signal name (:meth:`from_interconnect`), through
    python-control's public constructor and ``set_connect_map``, ``set_input_map``,
    ``set_output_map``. It adds :attr:`scenario`, pickling (the blocks and the three
    maps: ``__reduce__``) and a :meth:`linearize` that warns when it would
    difference the plant's exact sgn(qdot). It simulates, linearises and composes as
    the interconnect it was made from.
    """

    scenario: Scenario | None = None

    @classmethod
    def from_interconnect(
        cls, system: ct.InterconnectedSystem, scenario: Scenario | None = None
    ) -> ServoLoop:
        """The same interconnection (subsystems, signals, maps, params) as a ServoLoop."""
        return _rebuild_loop(cls, *_loop_recipe(system), scenario)

    def __reduce__(self):
        return _rebuild_loop, (type(self), *_loop_recipe(self), self.scenario)

    def linearize(self, x0, u0=None, *args, **kwargs):  # noqa: D102 - python-control's
        x0, u0 = unpack_operating_point(x0, u0)
        x0 = np.atleast_1d(x0)
        start = 0
        merged = {**self.params, **(kwargs.get("params") or {})}
        for s in self.syslist:
            if isinstance(s, ServoBlock) and "qdot" in s.state_labels:
                warn_at_sgn(s, x0[start : start + s.nstates], merged)
            start += s.nstates
        kwargs.setdefault("copy_names", True)  # the linear system keeps the signal names
        return super().linearize(x0, u0, *args, **kwargs)


def _loop_recipe(system: ct.InterconnectedSystem) -> tuple:
    """What :func:`_rebuild_loop` needs to make ``system`` again (public attributes)."""
    labels = (list(system.input_labels), list(system.output_labels), list(system.state_labels))
    maps = (system.connect_map, system.input_map, system.output_map)
    return list(system.syslist), labels, maps, dict(system.params), system.name, system.dt


def _rebuild_loop(cls, syslist, labels, maps, params, name, dt, scenario):
    inputs, outputs, states = labels
    loop = cls(syslist, inputs=inputs, outputs=outputs, states=states, params=params,
               name=name, dt=dt)  # fmt: skip
    loop.set_connect_map(np.array(maps[0], dtype=float))
    loop.set_input_map(np.array(maps[1], dtype=float))
    loop.set_output_map(np.array(maps[2], dtype=float))
    loop.scenario = scenario
    return loop


# -- one pass per evaluation ---------------------------------------------------------
def reads_inputs(system: ct.InputOutputSystem) -> bool:
    """Whether the outputs of ``system`` may depend on its inputs (direct feedthrough).

    A servolab block says so itself (the estimator's outputs are its states, the
    plant's depend on t and x unless it has a ``noise`` input); any other system with
    inputs is taken to.
    """
    data = block_data(system)
    if data is not None:
        return system.outfcn is not None and data.settings.get("feedthrough", True)
    if isinstance(system, ct.StateSpace):
        return system.ninputs > 0 and bool(np.any(system.D))
    return system.ninputs > 0


class Wiring:
    """The connections of an interconnected system, per subsystem, in evaluation order.

    ``order``: subsystem indices such that each one's inputs are known before it is
    evaluated (:func:`evaluation_order`); state, input and output slices as
    python-control's. A subsystem's inputs are rows of ``[connect_map, input_map]``
    applied to the vector of all outputs and the system's inputs; where each row has
    one entry (a plain connection, python-control's usual) they are gathered by index,
    times the gain, the same numbers as the matrix product for finite signals.
    """

    def __init__(self, system: ct.InterconnectedSystem, order: list[int]):
        self.syslist = list(system.syslist)
        self.order = order
        cmap, imap = np.asarray(system.connect_map), np.asarray(system.input_map)
        self.output_map = np.asarray(system.output_map)
        self.n_out = cmap.shape[1]
        self.n_in = imap.shape[1]
        full = np.hstack([cmap, imap, np.zeros((cmap.shape[0], 1))])  # last: a constant 0
        self.slices, self.gather = [], []
        so = si = oo = 0
        for s in self.syslist:
            xs, us, ys = (
                slice(so, so + s.nstates),
                slice(si, si + s.ninputs),
                slice(oo, oo + s.noutputs),
            )
            self.slices.append((xs, us, ys))
            rows = full[us]
            if np.all(np.count_nonzero(rows, axis=1) <= 1):
                idx = np.where(rows.any(axis=1), np.argmax(rows != 0, axis=1), full.shape[1] - 1)
                gain = rows[np.arange(rows.shape[0]), idx]
                gain[~rows.any(axis=1)] = 1.0
                self.gather.append((idx, None if np.all(gain == 1.0) else gain, None))
            else:
                self.gather.append((None, None, rows))
            so, si, oo = so + s.nstates, si + s.ninputs, oo + s.noutputs
        self.early = [k for k in order if not reads_inputs(self.syslist[k])]

    def _inputs(self, k: int, z: np.ndarray) -> np.ndarray:
        idx, gain, rows = self.gather[k]
        if rows is not None:
            return rows @ z
        return z[idx] if gain is None else z[idx] * gain

    def static_io(self, t, x, u, params) -> tuple[list[np.ndarray], np.ndarray]:
        """Every subsystem's input vector and the vector of all their outputs."""
        z = np.zeros(self.n_out + self.n_in + 1)  # the outputs, the system's inputs, 0
        z[self.n_out : self.n_out + self.n_in] = u
        ins: list = [None] * len(self.syslist)
        for k in self.order:
            xs, _, ys = self.slices[k]
            uk = ins[k] = self._inputs(k, z)
            z[ys] = _subsystem_output(self.syslist[k], t, x[xs], uk, params)
        for k in self.early:  # the inputs of those evaluated early, which do not read them
            ins[k] = self._inputs(k, z)
        return ins, z[: self.n_out]


def _subsystem_output(s, t, x, u, params) -> np.ndarray:
    """The outputs of subsystem ``s`` through its public functions."""
    if not isinstance(s, ct.NonlinearIOSystem):  # a StateSpace: its params are its matrices
        return np.asarray(s.output(t, x, u), dtype=float).reshape(-1)
    if s.outfcn is None:
        return x[: s.noutputs]
    return np.asarray(s.outfcn(t, x, u, params), dtype=float).reshape(-1)


def _subsystem_rate(s, t, x, u, params) -> np.ndarray:
    """The state rates (or next states) of subsystem ``s`` through its public functions."""
    if not isinstance(s, ct.NonlinearIOSystem):
        return np.asarray(s.dynamics(t, x, u), dtype=float).reshape(-1)
    return np.asarray(s.updfcn(t, x, u, params), dtype=float).reshape(-1)


def evaluation_order(system: ct.InterconnectedSystem) -> list[int] | None:
    """A topological order of ``system.syslist`` by the feedthrough of its connections
    (:func:`reads_inputs`), or None when the feedthrough forms a loop."""
    cmap = np.asarray(system.connect_map)
    sizes = [(s.ninputs, s.noutputs) for s in system.syslist]
    starts_in = np.cumsum([0] + [n for n, _ in sizes])
    starts_out = np.cumsum([0] + [n for _, n in sizes])
    needs = []
    for k, s in enumerate(system.syslist):
        rows = cmap[starts_in[k] : starts_in[k + 1]]
        feeds = {j for j in range(len(sizes)) if rows[:, starts_out[j] : starts_out[j + 1]].any()}
        needs.append(feeds if reads_inputs(s) else set())
    order: list[int] = []
    done: set[int] = set()
    while len(order) < len(needs):
        ready = [k for k in range(len(needs)) if k not in done and needs[k] <= done]
        if not ready:
            return None
        order += ready
        done.update(ready)
    return order


def _remembered_io(wiring: Wiring, t, x, u, params):
    """:meth:`Wiring.static_io`, remembered for the last (t, x, u) (python-control asks
    for the outputs at the times where it also asks for the rates)."""
    x = np.asarray(x, dtype=float).reshape(-1)
    u = np.asarray(u, dtype=float).reshape(-1)
    key = (t, x.tobytes(), u.tobytes(), id(params))
    last = wiring.__dict__.get("last")
    if last is None or last[0] != key:
        last = wiring.__dict__["last"] = (key, x, u, *wiring.static_io(t, x, u, params))
    return last[1:]


def one_pass_update(wiring: Wiring, t, x, u, params) -> np.ndarray:
    """The rates of every subsystem, its inputs settled in one pass."""
    x, u, ins, y = _remembered_io(wiring, t, x, u, params)
    dx = np.zeros(x.shape[0])
    for k, s in enumerate(wiring.syslist):
        xs = wiring.slices[k][0]
        if s.nstates:
            dx[xs] = _subsystem_rate(s, t, x[xs], ins[k], params)
    return dx


def one_pass_output(wiring: Wiring, t, x, u, params) -> np.ndarray:
    """The system's outputs (its ``output_map`` of every subsystem output and input)."""
    x, u, ins, y = _remembered_io(wiring, t, x, u, params)
    ulist = np.concatenate(ins) if ins else np.zeros(0)
    return wiring.output_map @ np.concatenate([y, ulist])


def one_pass(system: ct.InterconnectedSystem) -> ct.NonlinearIOSystem:
    """``system`` as one ``ct.nlsys`` that evaluates each subsystem once per call.

    python-control's interconnect settles the subsystems' inputs by repeating passes
    over all of them (until they stop changing, up to ``len(syslist) + 1``); this
    evaluates each subsystem once, after those its outputs depend on
    (:func:`evaluation_order`), through the subsystems' public ``updfcn`` and
    ``outfcn``: the same values (the tests compare them bit for bit) in about half the
    time. Same states, inputs, outputs, params and name; the params of a call reach
    every subsystem as python-control's do (each takes the keys it knows). Returns
    ``system`` itself when no such order exists (feedthrough around a loop).
    """
    order = evaluation_order(system)
    if order is None:
        return system
    wiring = Wiring(system, order)
    return ct.nlsys(partial(one_pass_update, wiring), partial(one_pass_output, wiring),
                    inputs=list(system.input_labels), outputs=list(system.output_labels),
                    states=list(system.state_labels), params=dict(system.params),
                    name=system.name, dt=system.dt)  # fmt: skip
