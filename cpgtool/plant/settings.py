"""The ``[plant]`` table of a schedule: how a closed-loop run simulates the robot, with
documented defaults (``docs/closed_loop.md``). Read without importing MuJoCo, so a schedule's
plant settings are checked when the schedule is loaded."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cpgtool.core.names import name_problem
from cpgtool.files.fields import Fields
from cpgtool.plant.measurement import SensorModel

ENGINES = ("mujoco",)
#: How the joint servos' torques are made: ``explicit``, by the controller from its measured
#: (delayed, noisy) signals, as a drive does; ``implicit``, MuJoCo's PD actuator on the true
#: state with the damping integrated implicitly (the ideal loop: no delay, no noise).
SERVOS = ("explicit", "implicit")
#: Where a walker's reference comes from: ``planned``, the written run (the CPG output
#: computed beforehand, on the controller's clock); ``online``, the oscillator stepped in
#: the loop (:class:`cpgtool.engine.online.OnlineCPG`), hearing the robot's touchdowns.
CPG_MODES = ("planned", "online")


@dataclass(frozen=True)
class Unmodelled:
    """What the simulated robot has and the controller's (pinocchio) model does not."""

    mass_scale: float = 1.0  # every link's mass and rotational inertia
    link_mass_scale: tuple[tuple[str, float], ...] = ()  # per link, instead
    payload: float = 0.0  # kg, a point mass at an arm's tool frame

    @property
    def none(self) -> bool:
        return self.mass_scale == 1.0 and not self.link_mass_scale and self.payload == 0.0


@dataclass(frozen=True)
class Push:
    """An impulse on the robot: ``impulse`` N s along world x (positive forward), spread
    evenly over ``duration`` s from ``time`` s, at the centre of mass of the walker's torso
    (the root body) or of the arm's tool link."""

    time: float
    impulse: float
    duration: float = 0.1

    @property
    def force(self) -> float:
        return self.impulse / self.duration

    def to_dict(self) -> dict:
        return {"time": self.time, "impulse": self.impulse, "duration": self.duration}


@dataclass(frozen=True)
class PlantSettings:
    engine: str = "mujoco"
    timestep: float = 0.001  # s: physics and control step (1 kHz)
    servo: str = "explicit"  # or "implicit" (the ideal loop; see SERVOS)
    delay: float = 0.001  # s: on every feedback path (whole timesteps)
    joint_noise: float = 0.0  # rad: standard deviation on the measured joint angles
    joint_rate_noise: float = 0.0  # rad/s: on the measured joint rates
    noise_seed: int = 0
    mass_scale: float = 1.0  # every link's mass and rotational inertia, times this ...
    link_mass_scale: tuple[tuple[str, float], ...] = ()  # ... or per link (a table)
    payload: float = 0.0  # kg at the tool frame (arms)
    push: tuple[Push, ...] = ()
    kp: tuple[float, ...] | None = None  # N m / rad per actuated joint (URDF order), or ...
    kd: tuple[float, ...] | None = None  # N m s / rad
    bandwidth: float = 5.0  # Hz ... kp = I w^2, kd = 2 zeta I w (see servo_gains)
    damping_ratio: float = 1.0
    torso_kp: float = 400.0  # N m / rad, walkers: torso pitch through the hips
    torso_kd: float = 40.0  # N m s / rad
    weight_feedback: bool = True  # walkers: the feedforward scaled by the measured weight
    ankle_limit: bool = True  # walkers, explicit servo: stance ankles held to their soles
    load_estimation: bool = True  # arms, explicit servo: payload and inertia scale online
    cpg: str = "planned"  # walkers: the written run's reference, or the CPG in the loop
    phase_reset_gain: float = 1.0  # walkers, cpg = "online": of the way to a touchdown's phase
    phase_correction: float = 2.0  # 1/s, walkers, cpg = "online": phase toward the torso's
    tempo_feedback: float = 40.0  # 1/m, walkers, cpg = "online": phase rate by capture error
    cop_feedback: float = 2.0  # walkers: the stance CoP moved by this x the capture point error
    swing_feedback: float = 1.0  # walkers: the swinging foot's height and pitch held in the world
    step_feedback: float = 0.0  # walkers: the swinging foot moved by this x the capture error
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
        f.reject_unknown(set(cls.__dataclass_fields__) - {"link_mass_scale"})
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
            "phase_reset_gain": (0.0, 1.0),
            "phase_correction": (0.0, 100.0),
            "tempo_feedback": (0.0, 1000.0),
            "cop_feedback": (0.0, 10.0),
            "swing_feedback": (0.0, 2.0),
            "step_feedback": (0.0, 3.0),
        }
        for key, (lo, hi) in ranges.items():
            num[key] = f.number(key, getattr(d, key), minimum=lo, maximum=hi)
        servo = f.string("servo", d.servo)
        if servo not in SERVOS:
            raise f.error(f"expected one of {', '.join(SERVOS)}", "servo")
        num["delay"] = f.number("delay", 0.0 if servo == "implicit" else d.delay, minimum=0.0)
        steps = num["delay"] / num["timestep"]
        if num["delay"] > MAX_DELAY or abs(steps - round(steps)) > 1e-6:
            raise f.error(
                f"expected a whole number of timesteps ({num['timestep']:g} s) up to "
                f"{MAX_DELAY:g} s, got {num['delay']:g}",
                "delay",
            )
        for key in ("joint_noise", "joint_rate_noise"):
            num[key] = f.number(key, 0.0, minimum=0.0, maximum=1.0)
        if servo == "implicit":
            for key in ("delay", "joint_noise", "joint_rate_noise"):
                if num[key] > 0:
                    raise f.error(
                        "the implicit servo is the ideal loop: it reads the true state, so it "
                        'has no delay or noise (use servo = "explicit")',
                        key,
                    )
        flags = {key: f.boolean(key, getattr(d, key)) for key in FLAGS}
        cpg = f.string("cpg", d.cpg)
        if cpg not in CPG_MODES:
            raise f.error(f"expected one of {', '.join(CPG_MODES)}", "cpg")
        seed = f.integer("noise_seed", 0, minimum=0, maximum=2**32 - 1)
        num["payload"] = f.number("payload", 0.0, minimum=0.0, maximum=1000.0)
        scale = 1.0
        per_link: tuple[tuple[str, float], ...] = ()
        if f.has("mass_scale") and isinstance(f.raw("mass_scale"), dict):
            links = f.subtable("mass_scale")
            for name in links.table:  # link names follow the one rule for names
                problem = name_problem(name)
                if problem:
                    raise links.error(problem, name)
            per_link = tuple(
                (str(name), links.number(name, minimum=0.1, maximum=10.0))
                for name in sorted(links.table)
            )
        else:
            scale = f.number("mass_scale", 1.0, minimum=0.1, maximum=10.0)
        pushes = tuple(_push(p) for p in f.tables("push")) if f.has("push") else ()
        if num["contact_time_constant"] < 2 * num["timestep"]:
            raise f.error(
                "must be at least two timesteps (MuJoCo's contacts need it)",
                "contact_time_constant",
            )
        return cls(
            engine=engine,
            kp=gains.get("kp"),
            kd=gains.get("kd"),
            servo=servo,
            cpg=cpg,
            noise_seed=seed,
            mass_scale=scale,
            link_mass_scale=per_link,
            push=pushes,
            **flags,
            **num,
        )

    @property
    def delay_steps(self) -> int:
        return int(round(self.delay / self.timestep))

    def sensors(self) -> SensorModel:
        return SensorModel(
            self.delay_steps, self.joint_noise, self.joint_rate_noise, self.noise_seed
        )

    def unmodelled(self) -> Unmodelled:
        return Unmodelled(self.mass_scale, self.link_mass_scale, self.payload)

    def link_scales(self) -> dict[str, float]:
        """Per link named in the table form of ``mass_scale``, its factor."""
        return dict(self.link_mass_scale)

    def to_dict(self) -> dict:
        out = {k: getattr(self, k) for k in self.__dataclass_fields__}
        out["push"] = [p.to_dict() for p in self.push]
        out["mass_scale"] = self.link_scales() or self.mass_scale
        del out["link_mass_scale"]
        return out


#: The on/off parts of the controllers (see the fields' comments and docs/closed_loop.md).
FLAGS = ("weight_feedback", "ankle_limit", "load_estimation")
#: s: the longest feedback delay a schedule may ask for
MAX_DELAY = 0.1


def _push(f: Fields) -> Push:
    f.reject_unknown({"time", "impulse", "duration"})
    return Push(
        time=f.number("time", minimum=0.0),
        impulse=f.number("impulse", minimum=-1e4, maximum=1e4),
        duration=f.number("duration", 0.1, minimum=1e-3, maximum=10.0),
    )
