"""``simulate(scenario, engine)``: one closed-loop run through an engine, as a Result."""

from __future__ import annotations

import math
import os
import sys
import time
import warnings

import numpy as np

from servolab._jit import NOTICE_VARIABLE, announce_first_use
from servolab.data import layout as md
from servolab.data.result import Result
from servolab.data.scenario import Scenario
from servolab.errors import ScenarioError, SimulationDiverged, divergence_reason

ENGINES = ("fast", "blocks", "sampled")
#: What a diverging sampled-data run says to do.
SAMPLED_HINT = (
    "the scenario's gains must suit the sampled loop: the exp-* presets are tuned for it, "
    "the sim-* gains are for the continuous loop (use --engine fast or blocks for them)"
)
#: Wall seconds after which the blocks engine prints a progress line per simulated second.
PROGRESS_AFTER = 3.0
#: Simulated seconds between two progress lines.
PROGRESS_EVERY = 1.0


def simulate(scenario: Scenario, engine: str = "fast", **options) -> Result:
    """Simulate ``scenario`` and return its :class:`~servolab.data.result.Result`.

    Parameters
    ----------
    scenario : Scenario
        From :func:`servolab.scenarios.get` (or built directly).
    engine : {"fast", "blocks", "sampled"}
        ``"fast"``: the compiled fused right-hand side with fixed-step RK4
        (:mod:`servolab.engines.fast`). ``"blocks"``: the python-control blocks joined by
        ``interconnect`` and ``ct.input_output_response`` (RK45 at the scenario's
        ``rtol``, ``atol``, ``max_step``); slow, for teaching and cross-checks (option
        ``progress``: a line on stderr per simulated second once a run takes longer
        than :data:`PROGRESS_AFTER` seconds; default True).
        ``"sampled"``: the digital controller at its period driving the continuous
        plant through a ZOH, as on the rig (:func:`servolab.engines.sampled.simulate_sampled`,
        which takes the ``options``: ``period``, ``substeps``, ``velocity``, ...).
    **options
        Of the engine (above). The fast engine's: ``loop``, ``"shared"`` (default: one
        compiled loop serves the five gradient-type laws and the controllers (10), (30)
        on the scenario's basis) or ``"own"`` (a loop of the scenario's law and
        controller alone: about two thirds of the first compile, but the other laws
        compile again; for a process that runs one law). Their results are the same to
        the bit (:func:`servolab.engines.fast.compiled`).

    Raises
    ------
    SimulationDiverged
        If a state becomes non-finite or exceeds ``scenario.divergence_bound``; the
        message says when and in which signal.
    """
    if not isinstance(scenario, Scenario):
        raise TypeError(f"scenario must be a servolab Scenario, not {type(scenario).__name__}")
    if engine not in ENGINES:
        raise ScenarioError(f"engine={engine!r} is not known; choose one of {list(ENGINES)}")
    if engine == "sampled":
        from servolab.engines.sampled import simulate_sampled  # announces its compiles itself

        try:
            return simulate_sampled(scenario, **options)
        except SimulationDiverged as exc:
            reason = str(exc).split(" (", 1)[-1].removesuffix(")")
            hint = f"{reason}; {SAMPLED_HINT}"
            raise SimulationDiverged(exc.time, exc.signal, exc.value, hint) from None

    progress = options.pop("progress", True) if engine == "blocks" else True
    loop = options.pop("loop", "shared") if engine == "fast" else "shared"
    if options:
        allowed = "progress" if engine == "blocks" else "loop"
        raise ScenarioError(
            f"engine={engine!r} does not take options {sorted(options)}; it takes {allowed!r} "
            "(period, substeps, velocity, ... are options of engine='sampled')"
        )
    if engine == "fast":
        return _simulate_fast(scenario, loop)
    return _simulate_blocks(scenario, bool(progress))


def _raise_diverged(sc: Scenario, time: float, index: int, value: float, reason: str):
    name = md.state_names(md.n_plant(sc), sc.n_params)[index]
    raise SimulationDiverged(time, name, value, reason)


def _simulate_fast(sc: Scenario, loop: str = "shared") -> Result:
    from servolab.engines import fast

    model = md.pack(sc)
    compiled = fast.compiled(md.config_of(model), loop)  # checks loop
    announce_first_use("fast", [compiled.march])
    X, S, PSI, status, t_bad, i_bad, v_bad, n_redone = fast.integrate(
        md.initial_state(sc), sc.t_final, md.fast_settings(sc), model, loop
    )
    if status:
        _raise_diverged(sc, t_bad, i_bad, v_bad, divergence_reason(status, sc.divergence_bound))
    t = np.arange(X.shape[0]) * sc.sample_dt
    sig = {name: S[:, j] for j, name in enumerate(fast.SIGNALS)}
    result = Result.from_states(sc, "fast", t, X, sig, PSI)
    result.extra["steps_redone"] = int(n_redone)  # for their error estimate (engine.integrate)
    return result


class _Progress:
    """A line on stderr per :data:`PROGRESS_EVERY` simulated seconds, once a run has taken
    :data:`PROGRESS_AFTER` wall seconds; none where ``SERVOLAB_COMPILE_NOTICE=0`` silences
    servolab's notices (the book build: a page must not show its build machine's times)."""

    def __init__(self, sc: Scenario, on: bool):
        on = on and os.environ.get(NOTICE_VARIABLE) != "0"
        self.t_final, self.on, self.every = sc.t_final, on, PROGRESS_EVERY
        self.start = time.perf_counter()
        self.next = self.every

    def __call__(self, t: float) -> None:
        if not self.on or t < self.next:
            return
        mark = math.floor(t / self.every + 1e-9) * self.every
        self.next = mark + self.every
        elapsed = time.perf_counter() - self.start
        if elapsed >= PROGRESS_AFTER:
            print(f"servolab: blocks engine at t = {mark:.6g} s of {self.t_final:g} s "
                  f"({elapsed:.0f} s so far)", file=sys.stderr, flush=True)  # fmt: skip


def _simulate_blocks(sc: Scenario, progress: bool = True) -> Result:
    import control as ct  # python-control (and scipy.signal, matplotlib) load on first use

    from servolab import blocks

    loop = blocks.closed_loop(sc)
    sys = blocks.one_pass(loop)  # the same loop, each block evaluated once per call
    perm = md.block_order(sc)
    x0_blocks = blocks.initial_state(sc)
    n_out = int(round(sc.t_final / sc.sample_dt)) + 1
    t = np.linspace(0.0, sc.t_final, n_out)
    bound = sc.divergence_bound
    report = _Progress(sc, progress)

    def blow_up(_t, y):  # called once per solver step
        report(_t)
        m = np.max(np.abs(y))
        return bound - m if np.isfinite(m) else -1.0

    blow_up.terminal = True
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # solve_ivp stopped by the event
        resp = ct.input_output_response(
            sys,
            t,
            0.0,
            x0_blocks,
            solve_ivp_method="RK45",
            solve_ivp_kwargs={
                "rtol": sc.rtol,
                "atol": sc.atol,
                "max_step": sc.max_step,
                "events": blow_up,
            },
            return_x=True,
        )
    Xb = np.atleast_2d(resp.states).T
    ok = resp.success if hasattr(resp, "success") else True
    if not ok or Xb.shape[0] < n_out or not np.all(np.isfinite(Xb)):
        bad = np.flatnonzero(~np.isfinite(Xb).all(axis=1) | (np.abs(Xb) > bound).any(axis=1))
        k = int(bad[0]) if bad.size else Xb.shape[0] - 1
        j = int(np.argmax(np.where(np.isfinite(Xb[k]), np.abs(Xb[k]), np.inf)))
        X = np.empty_like(Xb[k : k + 1])
        X[0, perm] = Xb[k]
        jj = int(perm[j])
        _raise_diverged(
            sc,
            float(resp.time[min(k, resp.time.size - 1)]),
            jj,
            X[0, jj],
            "non-finite or beyond divergence_bound (blocks engine)",
        )
    X = np.empty_like(Xb)
    X[:, perm] = Xb
    out = {name: resp.outputs[i] for i, name in enumerate(resp.output_labels)}
    p = sc.n_params
    psi = np.empty((n_out, p))
    filters = loop.syslist[blocks.SUBSYSTEMS.index("filters")]
    for i in range(n_out):  # the regressor at the applied input, as the filters block sees it
        psi[i] = blocks.regressor_of([out["q_meas"][i], X[i, 1], out["u"][i]], filters)
    sig = {"q_ref": out["q_ref"], "q_meas": out["q_meas"], "s": out["s"], "u": out["u"]}
    return Result.from_states(sc, "blocks", t, X, sig, psi)
