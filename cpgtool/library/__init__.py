"""Motion libraries: the self-describing HDF5 store, and the builders that make libraries from
recipes (task-space paths of an arm by inverse kinematics here; the builders of other robot
kinds, such as walking's biped gaits, found through :mod:`cpgtool.library.robot_kinds`). It
imports the robots, the engine, the files and the core, never the runs above it."""
