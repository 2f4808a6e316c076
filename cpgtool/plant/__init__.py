"""Physics plants for closed-loop runs: MuJoCo models built from the same URDFs pinocchio reads,
the controllers that drive them along a reference, and the rollout that steps them and reports
falls, slips and saturation as results. Imports the robots and the core, never the runs."""
