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


def _design(entry, defaults: dict) -> GaitDesign:
    values = dict(defaults)
    for key, f in DESIGN_FIELDS.items():
        if entry.has(key):
            values[key] = entry.integer(key) if f.type in (int, "int") else entry.number(key)
    return GaitDesign(entry.string("name"), entry.number("step_length", positive=True),
                      entry.number("step_time", positive=True), **values)


def build_biped_gait_library(recipe, text: str, progress=print) -> MotionLibrary:
    lib = recipe.subtable("library")
    defaults = {}
    if recipe.has("design"):
        d = recipe.subtable("design")
        d.reject_unknown(set(DESIGN_FIELDS))
        for key, f in DESIGN_FIELDS.items():
            if d.has(key):
                defaults[key] = d.integer(key) if f.type in (int, "int") else d.number(key)
    motions: list[Motion] = []
    gaits = {}
    summary = []
    for entry in recipe.tables("gait"):
        design = _design(entry, defaults)
        progress(f"solving {design.name} (L = {design.step_length} m, T = {design.step_time} s)")
        sol = design_gait(design)
        report = verify_gait(sol.motion, design)
        failures = acceptance_failures(report)
        meta = {
            "method": "IPOPT over symmetric Fourier coefficients (casadi.nlpsol, exact Hessian)"
                      ", seeded by the paper's construction (hip and swing-foot paths, "
                      "two-link inverse kinematics, eq. 20)",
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
                 f"{report['zmp_min_margin_m'] * 100:.2f} cm, clearance "
                 f"{report['swing_foot_mid_swing_clearance_m'] * 100:.2f} cm, landing error "
                 f"{report['landing_error_m'] * 1e3:.2f} mm, condition (16) margin "
                 f"{report['condition16_min_margin']:.3f}"
                 + (f"; FAILS: {'; '.join(meta['acceptance_failures'])}"
                    if meta["acceptance_failures"] else ""))
    stand = recipe.subtable("stand")
    name = stand.string("name")
    near = stand.string("near")
    if near not in gaits:
        raise stand.error(f"no gait named {near!r}", "near")
    progress(f"solving {name} (posture near the mean of {near})")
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
