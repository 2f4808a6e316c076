"""An online CPG in a 1 kHz control loop: one guarded RK4 step per tick gives the joint
references (position, speed, acceleration); at 6 s the motion changes, blended over 3 s, so
the references stay continuous up to the acceleration and strictly inside the bounds (a
2 s blend is refused by ``precheck``: its target would pass the speed limit; it says the
shortest blend that works, 2.62 s).

    python examples/01_online_cpg_loop.py
"""

import numpy as np

from cpgtool import Gains, JointLimits, Motion, OnlineCPG

# two joints: bounds (rad) and speed limits (rad/s) the output never reaches
limits = JointLimits(lower=[-1.0, -0.5], upper=[1.0, 1.5], velocity=[1.2, 1.2])
circle = Motion.fourier("circle", 10.0, a0=[0.0, 0.5], a=[[0.5], [0.0]], b=[[0.0], [0.5]])
wave = Motion.fourier("wave", 4.0, a0=[0.2, 0.3], a=[[0.3], [0.2]], b=[[0.1], [0.0]])
gains = Gains(B=15, K=10, D=25, gamma=10)  # A3.2 (K D > B^2) is checked

# the robot starts wherever it is: here near the upper bound of joint 2
cpg = OnlineCPG(limits, gains, circle, period=10.0, y0=[0.9, 1.45])
cpg.precheck([(circle, 10.0, wave, 4.0)], blend=3.0)  # the switch's checks, ahead of time

dt, references = 0.001, []
for tick in range(12_000):  # 12 s at 1 kHz
    if tick == 6_000:
        cpg.switch(wave, period=4.0, blend=3.0)  # C2: yddot stays continuous
    y, ydot, yddot = cpg.step(dt, acceleration=True)
    references.append(np.concatenate([y, ydot, yddot]))  # send y (and ydot) to the drives

refs = np.array(references)
y, ydot, yddot = refs[:, :2], refs[:, 2:4], refs[:, 4:]
print(f"closest approach to a bound: {np.min([y - limits.lower, limits.upper - y]):.4f} rad")
print(f"peak |ydot| / limit:         {np.max(np.abs(ydot) / limits.velocity):.3f}")
near_switch = slice(5_900, 6_100)  # 0.1 s either side of the switch
jump = np.abs(np.diff(yddot[near_switch], axis=0)).max()
print(f"largest yddot change a tick at the switch: {jump:.5f} rad/s^2")
assert np.all((y > limits.lower) & (y < limits.upper))
assert np.all(np.abs(ydot) < limits.velocity)
