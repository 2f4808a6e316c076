"""Switching between motions three ways, offline on the adaptive integrator: the paper's
instantaneous switch (blend = 0: the acceleration steps), a blended switch (blend = 3 s: C2)
and an aligned blended switch (the new motion enters at the phase of least Lyapunov value
V3 from the state at the switch). Prints each one's acceleration step at the switch and when
the output is on the new motion's orbit.

    python examples/02_switching_blends_alignment.py
"""

import numpy as np

from cpgtool import Gains, JointLimits, Motion, Segment, integrate, state_from_robot

limits = JointLimits(lower=[-1.0, -1.0], upper=[1.0, 1.0], velocity=[2.0, 2.0])
slow = Motion.fourier("slow", 8.0, a0=[0.0, 0.0], a=[[0.6], [0.0]], b=[[0.0], [0.6]])
fast = Motion.fourier("fast", 3.0, a0=[0.1, 0.0], a=[[0.0], [0.4]], b=[[0.4], [0.0]])
gains = Gains(B=15, K=10, D=25, gamma=10)
x0 = state_from_robot(y0=[0.6, 0.0], ydot0=[0.0, 0.0], limits=limits)
t = np.linspace(0.0, 30.0, 3001)

for name, blend, align in (
    ("instant", 0.0, False),
    ("blended", 3.0, False),
    ("aligned", 3.0, True),
):
    segments = [Segment(0.0, slow, 8.0), Segment(12.0, fast, 3.0, blend=blend, align=align)]
    traj = integrate(segments, limits, gains, x0, t_grid=t)
    near = (t > 11.9) & (t < 12.1)
    jump = np.abs(np.diff(traj.yddot[near], axis=0)).max()  # per output sample (10 ms)
    f, _, _ = fast.evaluate(traj.phi, 3.0)  # the new motion at the oscillator's phase
    error = np.abs(traj.y - f).max(axis=1)
    off = np.flatnonzero((t >= 12.0) & (error > 1e-3))
    settled = t[off[-1] + 1] - 12.0 if off.size else 0.0
    print(
        f"{name:8s} largest yddot step near the switch {jump:8.4f} rad/s^2, "
        f"on the new orbit (1 mrad) {settled:5.2f} s after it"
    )
    assert np.all(traj.bound_distance > 0)
