"""Physics plants for closed-loop runs: MuJoCo models built from the same URDFs pinocchio reads,
the arm's controller and what every controller uses (references, measurements, servo gains,
settings), and the rollout that steps them and reports
falls, slips and saturation as results. Imports the robots and the core, never the runs."""
