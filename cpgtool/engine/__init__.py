"""Time integration of the core model: the compiled C functions, the guarded fixed step
(RK4, then RODAS3 substeps, then CVODES), the offline integrator (CVODES and RK4), the online
stepper (with its :class:`~cpgtool.engine.phase_planner.PhasePlanner` hook for commanded
gaits) and the batched integrator of sweeps. It imports only :mod:`cpgtool.core`."""
