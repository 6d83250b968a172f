"""servolab's python-control face: blocks of the closed loop, joined by name.

* :mod:`.subsystems` — the five blocks (reference, plant, filters, estimator,
  controller), each a ``ct.NonlinearIOSystem`` whose functions call the kernels.
* :mod:`.interconnection` — :func:`~servolab.blocks.interconnection.closed_loop` (the
  blocks joined with ``ct.interconnect``) and
  :func:`~servolab.blocks.interconnection.operating_point` (an equilibrium of it).
* :mod:`.sampled_loop` — the blocks of the sampled-data loop (the digital controller,
  Levant's differentiator, the plant behind a ZOH and an encoder).
* :mod:`.iosys` — the plumbing every block shares: ``params`` checks, packed data.

The names below are the public ones (``sl.blocks.closed_loop(sc)``, ``sl.blocks.plant()``);
each is documented in the module that defines it.
"""

from servolab.blocks.interconnection import (
    EQUILIBRIUM_TOL,
    closed_loop,
    initial_state,
    loop_scenario,
    operating_point,
    state_permutation,
)
from servolab.blocks.iosys import (
    SGN_BAND,
    ServoBlock,
    ServoLoop,
    check_params,
    one_pass,
)
from servolab.blocks.subsystems import (
    BLOCK_FRICTION_WIDTH,
    LOOP_INPUTS,
    PARAMS,
    SUBSYSTEMS,
    controller,
    estimator,
    filters,
    plant,
    reference,
    regressor_of,
    sticking_band,
)

__all__ = [
    "BLOCK_FRICTION_WIDTH",
    "EQUILIBRIUM_TOL",
    "LOOP_INPUTS",
    "PARAMS",
    "SGN_BAND",
    "SUBSYSTEMS",
    "ServoBlock",
    "ServoLoop",
    "check_params",
    "closed_loop",
    "controller",
    "estimator",
    "filters",
    "initial_state",
    "loop_scenario",
    "one_pass",
    "operating_point",
    "plant",
    "reference",
    "regressor_of",
    "state_permutation",
    "sticking_band",
]
