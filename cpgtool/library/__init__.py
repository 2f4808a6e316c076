"""Motion libraries: the self-describing HDF5 store, and the builders that make libraries from
recipes (task-space circles of an arm by inverse kinematics, ZMP-constrained biped gaits by
optimal control). It imports the robots, the engine and the core, never the runs above it."""
