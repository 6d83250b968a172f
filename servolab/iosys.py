"""python-control systems whose ``params`` are named scenario values.

:class:`ServoBlock` is the ``ct.NonlinearIOSystem`` of every servolab block (continuous,
:mod:`servolab.blocks`, and sampled, :mod:`servolab.sampled_blocks`); :class:`ServoLoop`
the ``ct.InterconnectedSystem`` of servolab's closed loops. See :mod:`servolab.blocks`
for what their params are and how overrides work.
"""

from __future__ import annotations

import sys
import warnings
from collections.abc import Sequence

import control as ct
import numpy as np

from servolab import model as md
from servolab.errors import ScenarioError
from servolab.params import Scenario

#: Below this |qdot| [rad/s] a linearisation of the exact sgn(qdot) differences across it.
SGN_BAND = 1e-3
_MODEL = "_servolab_model"  # the packed scenario, in a block's current params only


def block_model(params: dict) -> md.Model:
    """The packed scenario a :class:`ServoBlock` hands its update and output functions."""
    return params[_MODEL]


def _unknown_keys(params: dict, known) -> None:
    unknown = sorted(set(params) - set(known))
    if unknown:
        raise ScenarioError(f"unknown parameter(s) {unknown}; the blocks know {sorted(known)}")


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
        super().__init__(
            updfcn, outfcn, params={f: getattr(scenario, f) for f in self.fields}, **kw
        )
        self._update_params(None)

    def _update_params(self, params):
        if params and not _from_interconnect(sys._getframe(1)):
            _unknown_keys(params, self.params)
        super()._update_params(params)
        cur = self._current_params
        self.current_scenario = self.scenario_of(cur)
        cur[_MODEL] = md.pack(self.current_scenario)
        cur.update(self._fixed)

    @property
    def current_params(self) -> dict:
        """The params of the last simulation (with the packed scenario its functions read)."""
        return self._current_params

    def scenario_of(self, params: dict) -> Scenario:
        """The block's scenario with the values of its fields in ``params`` (validated)."""
        return self.scenario.replace(**{f: params[f] for f in self.fields if f in params})

    def linearize(self, x0, u0=None, *args, **kwargs):  # noqa: D102 - python-control's
        if "qdot" in self.state_labels:  # a plant, whatever its name
            _warn_at_sgn(self, np.atleast_1d(x0), kwargs.get("params"))
        return super().linearize(x0, u0, *args, **kwargs)


def _from_interconnect(frame) -> bool:
    """True when python-control's interconnect hands a block its merged params."""
    return frame.f_code is ct.InterconnectedSystem._update_params.__code__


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
    """``ct.InterconnectedSystem`` of servolab blocks that refuses unknown params."""

    def _update_params(self, params):
        if params:
            known = set(self.params).union(*(s.params for s in self.syslist))
            _unknown_keys(params, known)
        super()._update_params(params)

    def linearize(self, x0, u0=None, *args, **kwargs):  # noqa: D102 - python-control's
        x0 = np.atleast_1d(np.asarray(x0, dtype=float))
        start = 0
        for s in self.syslist:
            if isinstance(s, ServoBlock) and "qdot" in s.state_labels:
                merged = {**self.params, **(kwargs.get("params") or {})}
                _warn_at_sgn(s, x0[start : start + s.nstates], merged)
            start += s.nstates
        return super().linearize(x0, u0, *args, **kwargs)


def _model(params) -> md.Model:
    return params[_MODEL]
