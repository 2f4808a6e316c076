"""Robots as vendors ship them, end to end (run: python benchmarks/vendor_robots.py [ROBOT]).

UR5, Kinova Jaco2 (three continuous joints), Baxter's left arm and Tiago's arm (a prismatic
torso and continuous wheels held, antenna links with inertias MuJoCo refuses, URDF friction)
from example-robot-data, unedited. For each: a recipe written here (an ellipse and a figure
eight around the tool's position at a reference posture, its orientation held, and a
posture), then ``build-library``, ``validate --schedule``, the first ``simulate`` (a fresh
compile cache: its time includes compiling both models), ``report``, ``export ros2`` and
``closed-loop``, printed as a table of exit codes, seconds and the closed loop's verdict.
Baxter is built twice: first at a posture whose gravity load its shoulder cannot carry (the
builder refuses it, naming the torque), then where it can. Tiago's closed loop runs at the
default servo bandwidth (5 Hz, stiffened where its URDF has friction) and at 10 Hz.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from vendor_arms import ARMS, recipe  # noqa: E402  (the four arms and their recipes)

SCHEDULE = """library = "{library}"
duration = 60.0
sample_rate = 100.0
[switching]
blend = 8.0
[cpg]
B = 15.0
K = 10.0
D = 25.0
gamma = 10.0
{plant}
[initial]
motion = "rest"
[[segment]]
start = 0.0
motion = "ellipse"
[[segment]]
start = 30.0
motion = "eight"
"""


def cpgtool(*args, env=None) -> tuple[int, float, str]:
    t = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, "-m", "cpgtool", "--quiet", *map(str, args)],
        capture_output=True,
        text=True,
        env=env,
    )
    return proc.returncode, time.perf_counter() - t, (proc.stdout + proc.stderr).strip()


def main(names: list[str]) -> None:
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        env = {**__import__("os").environ, "CPGTOOL_CACHE": str(Path(tmp) / "cache")}
        for name in names:
            for attempt, posture in enumerate(ARMS[name][3]):
                folder = Path(tmp) / f"{name}{attempt}"
                folder.mkdir()
                lib = folder / f"{name}.h5"
                code, secs, text = cpgtool(
                    "build-library", recipe(folder, name, posture), "--out", lib, env=env
                )
                row = {"robot": name, "posture (deg)": posture, "build": f"{code} ({secs:.0f} s)"}
                if code != 0:
                    row["closed loop"] = text.splitlines()[-1][:150]
                    rows.append(row)
                    continue
                bandwidths = [None, 10.0] if name == "tiago" else [None]
                for bw in bandwidths:
                    sched = folder / f"run{bw or ''}.toml"
                    sched.write_text(
                        SCHEDULE.format(
                            library=lib, plant="" if bw is None else f"[plant]\nbandwidth = {bw}"
                        )
                    )
                    run = folder / f"run{bw or ''}"
                    steps = {
                        "validate": cpgtool("validate", lib, "--schedule", sched, env=env),
                        "simulate": cpgtool("simulate", "--schedule", sched, "--out", run, env=env),
                        "report": cpgtool("report", run, env=env),
                        "export ros2": cpgtool(
                            "export", "ros2", run, "--out", folder / "t.yaml", env=env
                        ),
                        "closed-loop": cpgtool("closed-loop", run, env=env),
                    }
                    out = dict(row)
                    for step, (code, secs, _) in steps.items():
                        out[step] = f"{code} ({secs:.0f} s)"
                    verdict = json.loads((run / "closed_loop.json").read_text())
                    out["bandwidth (Hz)"] = bw or 5.0
                    out["closed loop"] = verdict["verdict"].split(";")[0]
                    out["plant notes"] = len(verdict.get("plant_notes", []))
                    rows.append(out)
    import pandas as pd

    print(pd.DataFrame(rows).astype(object).fillna("").to_string(index=False))


if __name__ == "__main__":
    main(sys.argv[1:] or list(ARMS))
