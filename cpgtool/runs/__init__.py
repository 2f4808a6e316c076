"""Runs of a schedule: parsing schedules, simulating and writing a run, validating a schedule
against its library, changes placed through transitions, parameter sweeps and the AS/AOS
comparison; what is a robot kind's own (a commanded gait, its transitions' check, its joint
torques) comes through its hooks (:mod:`cpgtool.library.robot_kinds`). Figures and reports sit
above this layer."""
