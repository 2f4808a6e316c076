"""A parameter sweep: one schedule run many times over a grid of CPG gains and random robot
states (seeded), batched into one compiled RK4 call per batch and spread over the cores; the
rows land in runs.parquet and runs.csv, and an interrupted sweep resumes where it stopped.
Here: the time the iiwa takes to reach its circle (1 mrad) from random states, against
the limit-cycle gain gamma (0: trajectory tracking, AS).

    python examples/06_sweep.py [FOLDER]
"""

import sys
import tempfile
from pathlib import Path

from cpgtool.runs.sweep import run_sweep

folder = Path(sys.argv[1] if len(sys.argv) > 1 else tempfile.mkdtemp(prefix="cpgtool-sweep-"))
library = Path(__file__).parents[1] / "libraries" / "iiwa.h5"
(folder / "schedule.toml").write_text(f"""
library = "{library}"
duration = 60.0
sample_rate = 100.0
[cpg]
B = 15.0
K = 10.0
D = 25.0
gamma = 10.0
[initial]
motion = "vertical_circle_center"
[[segment]]
start = 0.0
motion = "horizontal_circle"
period = 10.0
""")
(folder / "grid.toml").write_text("""
seed = 1
runs = "grid"
initial_states = 4          # random robot states inside the bounds, per grid point
initial_fraction = 0.9
dt = 0.005                  # RK4 step (s)
[parameters]
gamma = [0.0, 2.0, 5.0, 10.0, 20.0]
""")
table = run_sweep(
    folder / "schedule.toml",
    folder / "grid.toml",
    folder / "sweep",
    workers=2,
    progress=lambda m: None,
)
inside = bool((table["closest_bound_distance_rad"] > 0).all())
print(f"{len(table)} runs; every one strictly inside the bounds: {inside}")
print(table.groupby("gamma")["converge_time_s_0"].agg(["mean", "max"]).round(2).to_string())
