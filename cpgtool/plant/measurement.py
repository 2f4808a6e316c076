"""What a controller measures: the plant's state and its feet's ground forces as a real loop
sees them, some whole control steps late and with noise on the joint encoders.

At control step k the controller reads the sample taken ``delay`` steps earlier: the joint
positions and rates at the start of step k - delay, and the feet's ground wrenches of the
step before that (a force sensor reads the contact of the step that just ended). Noise is
Gaussian, drawn per sample and per actuated joint from one seeded generator (so a run is
reproducible): ``joint_noise`` rad on the measured angles, ``joint_rate_noise`` rad/s on the
measured rates. The root (a walker's base, its torso pitch from an IMU) is measured without
noise but with the same delay. With no delay and no noise this is the true state.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class SensorModel:
    delay_steps: int = 0
    joint_noise: float = 0.0  # rad, standard deviation
    joint_rate_noise: float = 0.0  # rad/s
    seed: int = 0

    @property
    def ideal(self) -> bool:
        return self.delay_steps == 0 and self.joint_noise == 0 and self.joint_rate_noise == 0


@dataclass(frozen=True)
class Measured:
    """One sample as the controller reads it: qpos, qvel of the whole model, and per foot
    (ground force x, z, centre of pressure x), NaN where a foot carries no force."""

    qpos: np.ndarray
    qvel: np.ndarray
    feet: np.ndarray


class Sensors:
    """The delay line and the noise of :class:`SensorModel` for one rollout."""

    def __init__(self, model: SensorModel, qpos_index: np.ndarray, dof_index: np.ndarray):
        self.model = model
        self._q, self._v = np.asarray(qpos_index), np.asarray(dof_index)
        self._line: deque[Measured] = deque(maxlen=model.delay_steps + 1)
        self._rng = np.random.default_rng(model.seed)

    def start(self, qpos: np.ndarray, qvel: np.ndarray, feet: np.ndarray) -> None:
        """Before the first step: the robot stood in this state for as long as the delay."""
        first = Measured(qpos.copy(), qvel.copy(), feet.copy())
        self._line.clear()
        self._line.extend([first] * (self.model.delay_steps + 1))

    def read(self, qpos: np.ndarray, qvel: np.ndarray, feet: np.ndarray) -> Measured:
        """Take this step's sample; return the one the controller sees now."""
        self._line.append(Measured(qpos.copy(), qvel.copy(), feet.copy()))
        seen = self._line[0]
        m = self.model
        if m.joint_noise == 0 and m.joint_rate_noise == 0:
            return seen
        qpos, qvel = seen.qpos.copy(), seen.qvel.copy()
        if m.joint_noise > 0:
            qpos[self._q] += m.joint_noise * self._rng.standard_normal(self._q.size)
        if m.joint_rate_noise > 0:
            qvel[self._v] += m.joint_rate_noise * self._rng.standard_normal(self._v.size)
        return Measured(qpos, qvel, seen.feet)
