"""The engines that run a scenario's closed loop (``simulate(sc, engine=...)``).

* :mod:`.fast` — ``engine="fast"``: the kernels composed into one compiled loop (RK4).
* :mod:`.sampled` — ``engine="sampled"``: the digital controller at its period driving
  the continuous plant, as the rig runs it.
* :mod:`.digital` — the digital controller itself (estimator, law and control at a
  sampling period, Levant's differentiator), which the hardware runner also steps.

``engine="blocks"`` is python-control's simulation of :mod:`servolab.blocks`.
"""
