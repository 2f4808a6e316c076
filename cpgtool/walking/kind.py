"""The ``biped`` robot kind: what walking registers with the generic layers
(:mod:`cpgtool.library.robot_kinds`; the entry point ``cpgtool.robot_kinds: biped`` in
``pyproject.toml``). Only names: nothing of walking is imported until a run asks for it."""

from __future__ import annotations

from cpgtool.library.robot_kinds import RobotKind

BIPED = RobotKind(
    name="biped",
    builders={"biped_gaits": "cpgtool.walking.design.gait_library:build_biped_gait_library"},
    hooks={
        "commanded_motion": "cpgtool.walking.hooks:commanded_motion",
        "transition_rows": "cpgtool.walking.hooks:transition_rows",
        "joint_torques": "cpgtool.walking.hooks:joint_torques",
        "urdf_joint_samples": "cpgtool.walking.hooks:urdf_joint_samples",
        "switching_panels": "cpgtool.walking.hooks:switching_panels",
        "figures": "cpgtool.walking.figures.run_figures:biped_figures",
        "closed_loop": "cpgtool.walking.closed_loop.walker",
        "closed_loop_figures": "cpgtool.walking.figures.closed_loop_figures:walker_figures",
        "robustness_cases": "cpgtool.walking.robustness_cases:walker_cases",
        "push_ladder": "cpgtool.walking.robustness_cases:ladder_cases",
        "ladder_summary": "cpgtool.walking.robustness_cases:largest_pushes",
    },
)
