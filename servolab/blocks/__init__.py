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

from servolab.blocks.iosys import (
    BlockData,
    ServoBlock,
    ServoLoop,
    check_params,
    known_params,
    one_pass,
    unknown_params_message,
)
from servolab.blocks.subsystems import (
    BLOCK_FRICTION_WIDTH,
    EQUILIBRIUM_TOL,
    LOOP_INPUTS,
    PARAMS,
    SUBSYSTEMS,
    closed_loop,
    controller,
    estimator,
    filters,
    initial_state,
    loop_scenario,
    operating_point,
    plant,
    reference,
    regressor_of,
    state_permutation,
    sticking_band,
)

__all__ = [
    "BLOCK_FRICTION_WIDTH",
    "EQUILIBRIUM_TOL",
    "LOOP_INPUTS",
    "PARAMS",
    "SUBSYSTEMS",
    "BlockData",
    "ServoBlock",
    "ServoLoop",
    "check_params",
    "closed_loop",
    "controller",
    "estimator",
    "filters",
    "initial_state",
    "known_params",
    "loop_scenario",
    "one_pass",
    "operating_point",
    "plant",
    "reference",
    "regressor_of",
    "state_permutation",
    "sticking_band",
    "unknown_params_message",
]
