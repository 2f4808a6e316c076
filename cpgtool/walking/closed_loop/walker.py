"""The closed loop of the planar biped: its CPG output in the paper's coordinates becomes,
through the walking view (stance foot, double support, stance position), a reference of the
URDF model (planar root and six joints) that the walker controller tracks on a floor.

Judged on: no fall (hip height and torso pitch against the reference, a foot sunk into the
floor, both feet off the floor for too long, a non-finite state), the centre of pressure of
the measured ground forces inside the support polygon of the feet that are down (by at least
``cop_edge``: on the edge a foot is tipping), each foot's slip while it is down (the smaller
of its heel's and its toe's travel along the floor, so a foot rolling over its toe or heel is
not slip), and the distance walked against the reference's.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import mujoco
import numpy as np
import pandas as pd

from cpgtool.closed_loop.result import (
    Actuation,
    ClosedLoopResult,
    ControllerClock,
    verdict_line,
    windows_of,
)
from cpgtool.engine.row_map import row_map
from cpgtool.plant.mujoco_model import ContactSettings, Plant, planar_walker_plant
from cpgtool.plant.native_rollout import Watched
from cpgtool.plant.reference import JointReference
from cpgtool.plant.rollout import Rollout
from cpgtool.plant.servo_gains import ServoGains, swing_stable_scale
from cpgtool.plant.settings import PlantSettings
from cpgtool.robots.dynamics import model_fingerprint
from cpgtool.robots.kinematics import CasadiKinematics, planar_root
from cpgtool.robots.shipped import urdf_path
from cpgtool.runs.simulation import SimulationResult
from cpgtool.walking.closed_loop.online_walker import OnlineWalkerReference
from cpgtool.walking.control.walker_control import (
    TorsoGains,
    WalkerController,
    leg_joints,
    load_shares,
)
from cpgtool.walking.model import biped_model
from cpgtool.walking.walks.walking_view import WalkingView, view_of, walking_view

FEET = ("foot1", "foot2")
#: Below this normal force (N) a foot does not count as on the floor.
CONTACT_FORCE = 5.0
SOLE_POINTS = ("heel1", "toe1", "heel2", "toe2")

KIND = "walker"
#: m: how far inside the sole the stance ankles' torque limit keeps the centre of pressure
ANKLE_MARGIN = 0.01


@dataclass
class WalkerSetup:
    result: SimulationResult
    settings: PlantSettings
    clock: ControllerClock
    view: WalkingView
    reference: JointReference  # URDF coordinates
    plant: Plant
    controller: WalkerController
    sole_points: ca.Function  # URDF q -> (x, y, z) of heel1, toe1, heel2, toe2
    #: the written run's reference (URDF coordinates): ``reference`` itself, or with the
    #: CPG in the loop what it would have played unheard (the distance the verdict asks)
    planned: JointReference
    #: the pinocchio model's fingerprint (what its generated functions are made from)
    model_key: str = ""

    def new_checks(self) -> tuple:
        return (
            FallCheck(self.plant, self.reference, self.settings),
            FloorCheck(self.plant, self.settings),
        )


class FallCheck:
    """The hip more than ``fall_height`` below the reference's, or the torso pitch more than
    ``fall_pitch`` off."""

    def __init__(self, plant: Plant, reference: JointReference, settings: PlantSettings):
        m = plant.model
        adr = [
            int(m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n)])
            for n in plant.root
        ]
        self.z, self.pitch = adr[1], adr[2]
        self.z_ref, self.pitch_ref = reference.q[:, self.z], reference.q[:, self.pitch]
        self.height, self.angle = settings.fall_height, settings.fall_pitch

    def __call__(self, k: int, d) -> str | None:
        z = d.qpos[self.z]
        if z < self.z_ref[k] - self.height:
            return f"fell: hip at {z:.3f} m, {self.z_ref[k] - z:.3f} m below the reference"
        e = d.qpos[self.pitch] - self.pitch_ref[k]
        if abs(e) > self.angle:
            return f"fell: torso pitch {e:+.3f} rad off the reference"
        return None

    def watch(self) -> Watched:
        z, pitch = self.z_ref - self.height, self.pitch_ref
        return Watched(
            (self.z, self.pitch),
            np.stack([z, pitch - self.angle], axis=1),
            np.stack([np.full(z.shape, np.inf), pitch + self.angle], axis=1),
        )

    def scan(self, k: int, qpos: np.ndarray, contacts: np.ndarray) -> tuple[int, str] | None:
        """:meth:`__call__` over the states after steps k, k + 1, ... at once."""
        rows = np.arange(k, k + qpos.shape[0])
        low = qpos[:, self.z] < self.z_ref[rows] - self.height
        tilted = np.abs(qpos[:, self.pitch] - self.pitch_ref[rows]) > self.angle
        bad = np.flatnonzero(low | tilted)
        if not bad.size:
            return None
        i = int(bad[0])
        z, e = qpos[i, self.z], qpos[i, self.pitch] - self.pitch_ref[k + i]
        if low[i]:
            return i, f"fell: hip at {z:.3f} m, {self.z_ref[k + i] - z:.3f} m below the reference"
        return i, f"fell: torso pitch {e:+.3f} rad off the reference"


class FloorCheck:
    """A foot deeper than ``max_penetration`` in the floor, or no contact at all for longer
    than ``max_flight`` (the gaits have no flight phase)."""

    def __init__(self, plant: Plant, settings: PlantSettings):
        self.depth = settings.max_penetration
        self.flight_steps = max(1, int(round(settings.max_flight / plant.timestep)))
        self.airborne = 0

    def __call__(self, k: int, d) -> str | None:
        n = d.ncon
        if n == 0:
            self.airborne += 1
            if self.airborne > self.flight_steps:
                return f"lost contact: both feet off the floor for {self.airborne - 1} steps"
            return None
        self.airborne = 0
        return self._deepest(float(d.contact.dist[:n].min()))

    def _deepest(self, deepest: float) -> str | None:
        if deepest < -self.depth:
            return f"penetration: a foot {-deepest * 1e3:.1f} mm into the floor"
        return None

    def watch(self) -> Watched:
        return Watched(depth=self.depth, flight=self.flight_steps)

    def scan(self, k: int, qpos: np.ndarray, contacts: np.ndarray) -> tuple[int, str] | None:
        """:meth:`__call__` over the steps k, k + 1, ... at once, from each step's contact
        count and deepest distance (the flight counter carried across blocks)."""
        count, deepest = contacts[:, 0], contacts[:, 1]
        if np.all(count > 0):  # the walker's usual block: on the floor throughout
            self.airborne = 0
            bad = np.flatnonzero(deepest < -self.depth)
            cause = self._deepest(float(deepest[bad[0]])) if bad.size else None
            return (int(bad[0]), cause) if cause else None
        for i in range(count.size):
            if count[i] == 0:
                self.airborne += 1
                if self.airborne > self.flight_steps:
                    return i, f"lost contact: both feet off the floor for {self.airborne - 1} steps"
                continue
            self.airborne = 0
            cause = self._deepest(float(deepest[i]))
            if cause:
                return i, cause
        return None


def setup(result: SimulationResult, settings: PlantSettings) -> WalkerSetup:
    bm = biped_model()
    model = bm.model
    clock = ControllerClock.of(result, settings.timestep)
    ref = clock.reference
    tr = result.trajectory
    view = view_of(
        ref.t,
        ref.q,
        ref.qd,
        ref.qdd,
        clock.phi,
        clock.segment,
        tr.segments,
        clock.blend_progress,
        tr.blends,
        zmp=False,
    )
    # the load shares' zero moment point: the run's, on its grid, linearly interpolated
    zmp = np.interp(ref.t, tr.t, walking_view(result).zmp_full)
    qp, vp, ap = bm.pinocchio_trajectory(ref.q, ref.qd, ref.qdd, view.stance, view.stance_x)
    reference = planned = JointReference(ref.t, qp, vp, ap)
    shares = load_shares(
        view.t,
        view.stance,
        view.double_support,
        zmp,
        view.frames["ankle1"][:, 0],
        view.frames["ankle2"][:, 0],
        settings.load_share_ramp,
    )
    feet = {}
    for i, foot in enumerate(FEET, start=1):
        heel = model.frames[model.getFrameId(f"heel{i}")].placement.translation[0]
        toe = model.frames[model.getFrameId(f"toe{i}")].placement.translation[0]
        feet[foot] = (float(-heel), float(toe))
    n_root = len(planar_root(model))
    dofs = np.arange(n_root, model.nv)
    g = ServoGains.from_settings(settings, model, qp[0], dofs)
    plant = planar_walker_plant(
        urdf_path(result.schedule.library.urdf()),
        g.kp,
        g.kd,
        feet=feet,
        frames=SOLE_POINTS,
        timestep=settings.timestep,
        contact=ContactSettings(
            friction=settings.friction, time_constant=settings.contact_time_constant
        ),
        servo=settings.servo,
        unmodelled=settings.unmodelled(),
    )
    swing = None
    if plant.explicit:
        legs = [np.asarray(leg) for leg in leg_joints(model, plant)]
        swing = swing_stable_scale(
            g.kp, g.kd, model, qp, legs, n_root, settings.timestep, settings.delay_steps
        )
    source = None
    if settings.cpg == "online":
        # the CPG in the loop: the controller's tables are written step by step
        source = OnlineWalkerReference(
            result,
            bm,
            ref.t.size,
            settings.timestep,
            settings.load_share_ramp,
            settings.phase_reset_gain,
            bm.mass * float(np.linalg.norm(model.gravity.linear)),
            settings.phase_correction,
            settings.tempo_feedback,
            plant.model,
            plant.root[-1],
        )
        source.start(0)
        reference, shares = source.reference, source.shares
        played = source.y
        clock = ControllerClock(
            JointReference(ref.t, played[:, 0], played[:, 1], played[:, 2]),
            source.phi,
            source.segment,
            source.blend_progress,
            clock.motion_names,
        )
    controller = WalkerController(
        plant,
        model,
        reference,
        shares,
        TorsoGains(settings.torso_kp, settings.torso_kd),
        swing_scale=swing,
        weight_feedback=settings.weight_feedback,
        soles=tuple(feet.values()),
        ankle_margin=ANKLE_MARGIN if settings.ankle_limit else None,
        source=source,
        cop_feedback=settings.cop_feedback,
        capture_point=source is not None and settings.tempo_feedback > 0,
        swing_feedback=settings.swing_feedback,
        step_feedback=settings.step_feedback,
    )
    if source is not None:
        source.attach(controller)
    kin = CasadiKinematics(model)
    q = ca.SX.sym("q", model.nq)
    sole = ca.Function(
        "sole_points", [q], [ca.vertcat(*[kin.placement(q, name)[1] for name in SOLE_POINTS])]
    )
    return WalkerSetup(
        result,
        settings,
        clock,
        view,
        reference,
        plant,
        controller,
        sole,
        planned,
        model_fingerprint(model),
    )


def centre_of_pressure(feet: np.ndarray) -> np.ndarray:
    """(N,): the centre of pressure x of all feet together (their own centres weighted by
    their normal forces), NaN where no foot carries a force."""
    fz = np.where(feet[..., 1] > 0, feet[..., 1], 0.0)
    moment = np.where(fz > 0, fz * np.nan_to_num(feet[..., 2]), 0.0).sum(axis=1)
    total = fz.sum(axis=1)
    return np.divide(moment, total, out=np.full(total.shape, np.nan), where=total > 1e-9)


def step_slips(
    t: np.ndarray, down: np.ndarray, heel_x: np.ndarray, toe_x: np.ndarray
) -> tuple[list[tuple[float, float, float]], np.ndarray]:
    """Per contact period of one foot: (start, end, slip) with slip the smaller of the heel's
    and the toe's x range over it; and per sample the slip so far in the current period."""
    so_far = np.zeros(t.size)
    periods = []
    edges = np.flatnonzero(np.diff(np.r_[0, down.astype(int), 0]))
    for a, b in zip(edges[::2], edges[1::2], strict=True):
        h, p = heel_x[a:b], toe_x[a:b]
        run = np.minimum(
            np.maximum.accumulate(h) - np.minimum.accumulate(h),
            np.maximum.accumulate(p) - np.minimum.accumulate(p),
        )
        so_far[a:b] = run
        periods.append((float(t[a]), float(t[b - 1]), float(run[-1])))
    return periods, so_far


def evaluate(s: WalkerSetup, ro: Rollout, planned: tuple[int, int]) -> ClosedLoopResult:
    """The table, summary and verdict of a rollout asked to cover steps ``planned``."""
    n, rows = ro.t.size, ro.rows
    ref = s.reference
    pts = (
        row_map("walker_sole_points", (s.model_key, SOLE_POINTS), lambda: s.sole_points).along(
            ro.qpos
        )[0]
        if n
        else np.empty((0, 3 * len(SOLE_POINTS)))
    )
    sole = {name: pts[:, 3 * i : 3 * i + 3] for i, name in enumerate(SOLE_POINTS)}
    fx, fz = ro.feet[..., 0], ro.feet[..., 1]
    cop = centre_of_pressure(ro.feet)
    down = fz > CONTACT_FORCE
    heel_x = np.stack([sole["heel1"][:, 0], sole["heel2"][:, 0]], axis=1)
    toe_x = np.stack([sole["toe1"][:, 0], sole["toe2"][:, 0]], axis=1)
    rear = np.where(down, heel_x, np.inf).min(axis=1)
    front = np.where(down, toe_x, -np.inf).max(axis=1)
    with np.errstate(invalid="ignore"):
        margin = np.minimum(cop - rear, front - cop)
    margin = np.where(np.isfinite(margin), margin, np.nan)  # NaN: no foot down
    inside = np.nan_to_num(margin, nan=-np.inf) >= s.settings.cop_edge
    slips, so_far = [], np.zeros((n, 2))
    for f in (0, 1):
        per, so_far[:, f] = step_slips(ro.t, down[:, f], heel_x[:, f], toe_x[:, f])
        slips += [(f + 1, *p) for p in per]
    ja = s.plant.qpos_index
    act = Actuation(ro, s.plant.actuated, s.plant.effort_limit, ro.qpos[:, ja] - ref.q[rows][:, ja])
    cols = s.clock.sample_columns(rows, ro.t)
    for j, label in enumerate(("base_x_m", "base_z_m", "base_pitch_rad")):
        cols[label] = ro.qpos[:, j]
        cols[label.replace("base", "ref_base")] = ref.q[rows, j]
    cols.update(act.error_columns())
    cols.update(act.torque_columns())
    for f in (0, 1):
        cols[f"foot{f + 1}_normal_force_N"] = fz[:, f]
        cols[f"foot{f + 1}_x_force_N"] = fx[:, f]
    cols["cop_x_m"] = cop
    cols["support_rear_m"] = np.where(np.isfinite(rear), rear, np.nan)
    cols["support_front_m"] = np.where(np.isfinite(front), front, np.nan)
    cols["cop_margin_m"] = margin
    for f in (0, 1):
        cols[f"foot{f + 1}_slip_m"] = so_far[:, f]
    cols.update(act.limit_columns())
    table = pd.DataFrame(cols)

    dist_sim = float(ro.qpos[-1, 0] - ro.qpos[0, 0]) if n else 0.0
    dist_ref = float(ref.q[rows[-1], 0] - ref.q[rows[0], 0]) if n else 0.0
    full_ref = float(s.planned.q[planned[-1], 0] - s.planned.q[planned[0], 0])
    lines = []
    for row, r in windows_of(s.result, ro.t):
        row.update(act.window(r))
        row["min_cop_margin_cm"] = 100 * _nanmin(margin[r])
        row["cop_inside_fraction"] = float(inside[r].mean())
        steps = [p[3] for p in slips if row["start_s"] <= p[1] < row["end_s"]]
        row["max_slip_per_step_mm"] = 1e3 * max(steps) if steps else 0.0
        idx = np.flatnonzero(r)
        row["walked_m"] = float(ro.qpos[idx[-1], 0] - ro.qpos[idx[0], 0])
        row["reference_walked_m"] = float(ref.q[rows[idx[-1]], 0] - ref.q[rows[idx[0]], 0])
        lines.append(row)
    summary = pd.DataFrame(lines)
    max_slip = max((p[3] for p in slips), default=0.0)
    rel = abs(dist_sim - full_ref) / abs(full_ref) if abs(full_ref) > 0.1 else 0.0
    headline = {
        "fell": ro.failure is not None,
        "failure": ro.failure,
        "failure_time_s": ro.failure_time,
        "cop_inside_fraction": float(inside.mean()) if n else 0.0,
        "min_cop_margin_cm": 100 * _nanmin(margin),
        "max_slip_per_step_mm": 1e3 * max_slip,
        "steps": len(slips),
        "walked_m": dist_sim,
        "reference_walked_m": full_ref,
        "reference_walked_until_stop_m": dist_ref,
        "distance_error": rel,
        **act.headline(),
    }
    src = s.controller.source
    if src is not None:  # the CPG in the loop: what it heard
        shifts = [abs(d) for _, d in src.resets]
        headline["touchdown_resets"] = len(shifts)
        headline["largest_touchdown_reset_s"] = max(shifts, default=0.0)
        headline["touchdown_lags_s"] = {
            f"{name}, foot {foot}": round(float(lag), 6)
            for (name, foot), (lag, _) in sorted(src.lags.items())
        }
    st = s.settings
    holds = (
        ro.completed
        and headline["cop_inside_fraction"] >= st.min_cop_inside
        and max_slip < st.max_slip
        and rel <= st.distance_tolerance
    )
    parts = [
        f"centre of pressure inside on {headline['cop_inside_fraction']:.2%} of samples "
        f"(needs {st.min_cop_inside:.0%})",
        f"max slip {1e3 * max_slip:.2f} mm per step (limit {1e3 * st.max_slip:g} mm)",
        f"walked {dist_sim:.3f} m of {full_ref:.3f} m ({rel:.1%} off, limit "
        f"{st.distance_tolerance:.0%})",
    ]
    verdict = verdict_line(holds, parts, ro.failure, ro.failure_time)
    extras = {"ratio": act.ratio, "names": act.names, "limit": act.limit, "reference": ref.q}
    return ClosedLoopResult(
        "walker", s.result, s.settings, ro, table, summary, headline, holds, verdict, extras
    )


def _nanmin(a: np.ndarray) -> float:
    a = a[np.isfinite(a)]
    return float(a.min()) if a.size else float("nan")
