"""The ``[plant]`` table of a schedule: how a closed-loop run simulates the robot, with
documented defaults (``docs/closed_loop.md``). Read without importing MuJoCo, so a schedule's
plant settings are checked when the schedule is loaded."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cpgtool.core.fields import Fields

ENGINES = ("mujoco",)


@dataclass(frozen=True)
class PlantSettings:
    engine: str = "mujoco"
    timestep: float = 0.001  # s: physics and control step (1 kHz)
    kp: tuple[float, ...] | None = None  # N m / rad per actuated joint (URDF order), or ...
    kd: tuple[float, ...] | None = None  # N m s / rad
    bandwidth: float = 5.0  # Hz ... kp = I w^2, kd = 2 zeta I w (see servo_gains)
    damping_ratio: float = 1.0
    torso_kp: float = 400.0  # N m / rad, walkers: torso pitch through the hips
    torso_kd: float = 40.0  # N m s / rad
    friction: float = 1.0
    contact_time_constant: float = 0.004  # s
    load_share_ramp: float = 0.25  # s
    fall_height: float = 0.15  # m: hip this far below the reference is a fall
    fall_pitch: float = 0.5  # rad: torso pitch this far off is a fall
    max_penetration: float = 0.025  # m: a foot deeper in the floor is a failure
    max_flight: float = 0.05  # s: no foot on the floor for longer is a failure
    # verdict thresholds (the acceptance figures of issue 12)
    max_flange_error: float = 0.001  # m, arms
    min_cop_inside: float = 0.99  # fraction of samples, walkers
    cop_edge: float = 0.005  # m: closer to the polygon's edge counts as outside
    max_slip: float = 0.010  # m per step, walkers
    distance_tolerance: float = 0.05  # relative, walkers

    @classmethod
    def from_fields(cls, f: Fields | None, n_joints: int | None = None) -> PlantSettings:
        """The ``[plant]`` table; ``n_joints``: how many joints the plant actuates (the
        library's), so a kp or kd of another length is refused with the schedule."""
        if f is None:
            return cls()
        f.reject_unknown(set(cls.__dataclass_fields__))
        engine = f.string("engine", "mujoco")
        if engine not in ENGINES:
            raise f.error(f"expected one of {', '.join(ENGINES)}", "engine")
        gains: dict[str, tuple[float, ...]] = {}
        for key in ("kp", "kd"):
            if f.has(key):
                vec = f.vector(key, allow_scalar=True)
                if vec.size == 0 or np.any(vec <= 0) or np.any(vec > 1e7):
                    raise f.error(
                        "expected a positive number, or one per actuated joint, up to 1e7", key
                    )
                gains[key] = tuple(float(v) for v in vec)
        if ("kp" in gains) != ("kd" in gains):
            raise f.error(
                "give both kp and kd, or neither (then bandwidth sets them)",
                "kp" if "kp" not in gains else "kd",
            )
        for key, given in gains.items():
            if n_joints is not None and len(given) not in (1, n_joints):
                raise f.error(
                    f"expected 1 or {n_joints} numbers (one per actuated joint), got {len(vec)}",
                    key,
                )
        d = cls()
        num = {}
        ranges = {
            "timestep": (1e-5, 0.002),
            "bandwidth": (0.1, 100.0),
            "damping_ratio": (0.05, 10.0),
            "torso_kp": (0.0, 1e6),
            "torso_kd": (0.0, 1e5),
            "friction": (0.05, 5.0),
            "contact_time_constant": (1e-4, 0.1),
            "load_share_ramp": (0.0, 2.0),
            "fall_height": (0.01, 10.0),
            "fall_pitch": (0.01, 3.0),
            "max_penetration": (1e-4, 0.1),
            "max_flight": (0.0, 10.0),
            "max_flange_error": (0.0, 1.0),
            "min_cop_inside": (0.0, 1.0),
            "cop_edge": (0.0, 0.1),
            "max_slip": (0.0, 1.0),
            "distance_tolerance": (0.0, 1.0),
        }
        for key, (lo, hi) in ranges.items():
            num[key] = f.number(key, getattr(d, key), minimum=lo, maximum=hi)
        if num["contact_time_constant"] < 2 * num["timestep"]:
            raise f.error(
                "must be at least two timesteps (MuJoCo's contacts need it)",
                "contact_time_constant",
            )
        return cls(engine=engine, kp=gains.get("kp"), kd=gains.get("kd"), **num)

    def to_dict(self) -> dict:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}
