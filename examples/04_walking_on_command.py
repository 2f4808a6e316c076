"""Walking on command: the paper's seven-link biped walks a gait family (any step length L
and step time T in its range), changed on command while it walks. Each command becomes swing
blends, one per step, from a lift-off to the next touchdown, so the stance foot changes only
at step boundaries and the joint references stay C2 and inside the bounds. Nothing here solves
an optimisation: a member is an interpolation of stored coefficients.

    python examples/04_walking_on_command.py
"""

from pathlib import Path

import numpy as np

from cpgtool import Gains, OnlineCPG
from cpgtool.library.store import MotionLibrary
from cpgtool.walking.gait_family import GaitFamily

library = MotionLibrary.load(Path(__file__).parents[1] / "libraries" / "biped_family.h5")
family = GaitFamily.from_library(library)
print(f"step lengths {family.step_length_range} m, step times {family.step_time_range} s")

gait = family.gait(0.5, 2.0)  # L = 0.5 m, T = 2 s a step (the gait's period is 2 T)
q0, qd0, _ = (v[0] for v in gait.evaluate([0.0]))
cpg = OnlineCPG(library.limits, Gains(B=40, K=30, D=60, gamma=10), gait, y0=q0, ydot0=qd0)

dt, commands = 0.001, {10.0: (0.6, 1.5), 25.0: (0.3, 2.5)}  # t (s): (L, T)
y = []
for tick in range(60_000):  # 60 s at 1 kHz
    t = tick * dt
    if round(t, 6) in commands:
        steps = cpg.command_gait(family, *commands[round(t, 6)])
        print(f"t = {t:4.1f} s: command L, T = {commands[round(t, 6)]}, reached in {steps} steps")
    y.append(cpg.step(dt)[0])

y = np.array(y)
lower, upper = library.limits.lower, library.limits.upper
print(
    f"playing {cpg.motion.name} at the end; closest approach to a bound "
    f"{np.degrees(np.min([y - lower, upper - y])):.1f} deg"
)
