"""A controller's step as data: one generated CasADi function a control step, a table of what
it reads along the reference, and the state it carries from step to step.

A controller that can say its whole step this way (:class:`ControllerTick`) is run by the
closed loop without Python between steps (:mod:`cpgtool.plant.native_rollout`); the same
function, called once a step from Python (:class:`~cpgtool.plant.native_rollout.TickCall`),
is its ``apply``, so the two paths compute the same numbers. The function's signature:

    (qpos (nq), qvel (nv), feet (3 x feet), row (width), parameters (p), state (n))
        -> (ctrl (nu), state (n))

``qpos``, ``qvel`` and ``feet`` are what the controller measures at the step (the whole
model's coordinates, the feet's ground force x, z and centre of pressure x, column by foot;
see :mod:`cpgtool.plant.measurement`), ``row`` the table's row of the step, ``parameters``
the run's settings the step reads (gains, feedback factors, switches as 0 or 1: one
generated code serves every setting of a robot, compiled once), ``state`` the controller's
memory before the step and after it.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

#: the generated function's name (the native rollout's C calls it by this name)
TICK_NAME = "cpgtool_plant_tick"


@dataclass
class ControllerTick:
    """A controller step: ``function`` (named :data:`TICK_NAME`), ``table`` (N, width), one
    row per controller step of the reference, ``parameters`` and ``state``, the memory the
    next step starts from (updated in place by whoever runs the steps)."""

    name: str  # what the compiled library is called in the cache
    function: ca.Function
    table: np.ndarray
    parameters: np.ndarray
    state: np.ndarray

    def __post_init__(self):
        fn = self.function
        if fn.name() != TICK_NAME or fn.n_in() != 6 or fn.n_out() != 2:
            raise ValueError(f"a controller tick is a function {TICK_NAME}(6 inputs) -> 2")
        self.parameters = np.ascontiguousarray(self.parameters, dtype=float)
        if self.parameters.size != fn.numel_in(4):
            raise ValueError("the tick's parameters are its input 4")
        self.table = np.ascontiguousarray(self.table, dtype=float)
        if self.table.ndim != 2 or self.table.shape[1] != fn.numel_in(3):
            raise ValueError("the tick's table must have one row of its input 3 per step")
        if self.state.size != fn.numel_in(5) or fn.numel_out(1) != fn.numel_in(5):
            raise ValueError("the tick's state has one size in and out")
