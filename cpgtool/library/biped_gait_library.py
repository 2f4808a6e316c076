"""The ``biped_gaits`` builder: a recipe of gaits and a standing posture -> a MotionLibrary."""

from __future__ import annotations

import dataclasses

import numpy as np

from cpgtool.core.errors import CpgtoolError
from cpgtool.core.limits import JointLimits
from cpgtool.core.motion import Motion
from cpgtool.library.biped_gaits import (
    LOWER,
    SPEED_LIMIT,
    UPPER,
    GaitDesign,
    acceptance_failures,
    design_gait,
    standing_posture,
    verify_gait,
)
from cpgtool.library.store import MotionLibrary
from cpgtool.robots.biped_model import GEOMETRY, JOINT_NAMES, biped_model

DESIGN_FIELDS = {f.name: f for f in dataclasses.fields(GaitDesign)
                 if f.name not in ("name", "step_length", "step_time", "extra")}


def biped_limits() -> JointLimits:
    """The paper's bounds of [theta1..theta5, theta0] and the 180 deg/s speed limit."""
    return JointLimits(LOWER, UPPER, np.full(6, SPEED_LIMIT), JOINT_NAMES)


#: Ranges of the integer design fields (harmonics per joint, NLP samples per step).
INTEGER_RANGES = {"harmonics": (1, 64), "samples": (8, 2000)}


def _design_values(table, defaults: dict) -> dict:
    values = dict(defaults)
    for key, f in DESIGN_FIELDS.items():
        if table.has(key):
            if f.type in (int, "int"):
                low, high = INTEGER_RANGES.get(key, (0, None))
                values[key] = table.integer(key, minimum=low, maximum=high)
            else:
                values[key] = table.number(key, minimum=0.0)
    return values


def _design(entry, defaults: dict) -> GaitDesign:
    entry.reject_unknown(set(DESIGN_FIELDS) | {"name", "step_length", "step_time",
                                               "description"})
    values = _design_values(entry, defaults)
    return GaitDesign(entry.string("name"), entry.number("step_length", positive=True),
                      entry.number("step_time", positive=True), **values)


def build_biped_gait_library(recipe, text: str, progress=print) -> MotionLibrary:
    recipe.reject_unknown({"library", "design", "gait", "stand"})
    lib = recipe.subtable("library")
    lib.reject_unknown({"name", "builder", "robot", "description", "allow_failures"})
    defaults = {}
    if recipe.has("design"):
        d = recipe.subtable("design")
        d.reject_unknown(set(DESIGN_FIELDS))
        defaults = _design_values(d, {})
    motions: list[Motion] = []
    gaits = {}
    summary = []
    entries = recipe.tables("gait")
    for k, entry in enumerate(entries, 1):
        design = _design(entry, defaults)
        progress(f"[{k}/{len(entries) + 1}] solving {design.name} (L = {design.step_length} m, "
                 f"T = {design.step_time} s, IPOPT)")
        sol = design_gait(design, progress)
        report = verify_gait(sol.motion, design)
        failures = acceptance_failures(report)
        meta = {
            "method": "IPOPT over symmetric Fourier coefficients, lifted with the samples "
                      "(casadi.nlpsol, exact Hessian), seeded by the paper's construction (hip "
                      "and swing-foot paths, two-link inverse kinematics, eq. 20); ZMP of eq. "
                      "21 and with rotational inertia, double support as a closed chain "
                      "(docs/biped_gaits.md)",
            "design": {k: v for k, v in dataclasses.asdict(design).items() if k != "extra"},
            "solver_status": sol.status, "iterations": sol.iterations,
            "achieved": report, "acceptance_failures": failures,
            "stance_rule": "step 1 (phase in [0, T)): foot 1 stance at x = 0; step 2: foot 2",
            "description": entry.string("description", ""),
        }
        if not sol.success:
            meta["acceptance_failures"] = [f"IPOPT: {sol.status}", *failures]
        m = sol.motion
        motions.append(Motion(m.name, m.kind, m.a0, m.a, m.b, m.nominal_period, meta))
        gaits[design.name] = m
        summary.append((design.name, report, meta["acceptance_failures"]))
        progress(f"  {design.name}: {sol.status}, {sol.iterations} iterations; ZMP margin "
                 f"{report['zmp_min_margin_m'] * 100:.2f} cm (full inertia "
                 f"{report['zmp_full_min_margin_m'] * 100:.2f} cm; other foot's frame "
                 f"{report['zmp_full_double_support_other_frame_min_margin_m'] * 100:.2f} cm), "
                 f"clearance {report['swing_foot_mid_swing_clearance_m'] * 100:.2f} cm, rear "
                 f"foot in double support <= "
                 f"{report['double_support_foot_acceleration_max_m_s2']:.3f} m/s^2, condition "
                 f"(16) margin {report['condition16_min_margin']:.3f}"
                 + (f"; FAILS: {'; '.join(meta['acceptance_failures'])}"
                    if meta["acceptance_failures"] else ""))
    stand = recipe.subtable("stand")
    stand.reject_unknown({"name", "near", "description"})
    name = stand.string("name")
    near = stand.string("near")
    if near not in gaits:
        raise stand.error(f"no gait named {near!r}", "near")
    progress(f"[{len(entries) + 1}/{len(entries) + 1}] solving {name} (posture near the mean "
             f"of {near}, IPOPT)")
    q, info = standing_posture(gaits[near].a0)
    if not info["success"]:
        raise stand.error(f"IPOPT did not converge ({info['solver_status']})")
    bm = biped_model()
    zero = np.zeros((1, 6))
    zmp = float(bm.zmp_point_mass(q[None, :], zero, zero, 1)[0])
    g = GEOMETRY
    motions.append(Motion.constant(name, q, {
        "method": "IPOPT: feet flat side by side, centre of mass over the middle of the feet, "
                  f"closest to the mean posture of {near}",
        "solver_status": info["solver_status"], "iterations": info["iterations"],
        "achieved": {"zmp_x_m": zmp, "zmp_min_margin_m": min(zmp + g.heel, g.toe - zmp),
                     "knee_flexion_deg": float(np.degrees(np.pi - q[1]))},
        "description": stand.string("description", "")}))
    library = MotionLibrary(lib.string("name"), lib.string("robot"), biped_limits(), motions,
                            description=lib.string("description", ""), recipe=text,
                            metadata={"builder": "biped_gaits",
                                      "coordinates": "q = [theta1..theta5, theta0], see "
                                                     "scenarios.md section B",
                                      "geometry": dataclasses.asdict(GEOMETRY)})
    failed = [(n, f) for n, _, f in summary if f]
    if failed and not recipe.subtable("library").raw("allow_failures", False):
        n, f = failed[0]
        raise CpgtoolError(f"gait {n} misses its acceptance criteria: {'; '.join(f)} "
                           "(set library.allow_failures = true to store it marked)",
                           file=recipe.file, field=f"gait.{n}")
    return library
