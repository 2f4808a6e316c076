"""The ``biped_gaits`` builder: a recipe of gaits and a standing posture -> a MotionLibrary."""

from __future__ import annotations

import dataclasses

import numpy as np

from cpgtool.core.errors import CpgtoolError
from cpgtool.core.motion import Motion
from cpgtool.core.names import name_key
from cpgtool.library.solver_budget import SolverBudget
from cpgtool.library.store import MotionLibrary
from cpgtool.walking.design.family_design import FamilyDesign, build_family
from cpgtool.walking.design.gait_check import acceptance_failures, verify_gait
from cpgtool.walking.design.gait_nlp import design_gait
from cpgtool.walking.design.standing import standing_posture
from cpgtool.walking.design.transition_check import transition_failures, verify_transition
from cpgtool.walking.design.transition_nlp import (
    TransitionDesign,
    design_transition,
    mirrored_motion,
)
from cpgtool.walking.gaits import GaitDesign
from cpgtool.walking.model import (
    GEOMETRY,
    biped_limits,
    biped_model,
)

DESIGN_FIELDS = {
    f.name: f
    for f in dataclasses.fields(GaitDesign)
    if f.name not in ("name", "step_length", "step_time", "extra")
}


#: The robot this builder designs for, and the default budget of one gait's IPOPT solve.
BIPED_ROBOT = "biped7"
GAIT_ITERATIONS, GAIT_SECONDS = 3000, 900.0

#: Ranges of the integer design fields (harmonics per joint, NLP samples per step).
INTEGER_RANGES: dict[str, tuple[int, int | None]] = {"harmonics": (1, 64), "samples": (8, 2000)}
#: Ranges of the design fields that are fractions or bounded by the robot (the rest: >= 0).
FLOAT_RANGES: dict[str, tuple[float, float | None]] = {
    "double_support": (0.05, 0.5),
    "speed_fraction": (0.1, 1.0),
    "condition16_margin": (0.0, 0.5),
    "bound_margin": (0.0, 0.5),
    "zmp_margin": (0.0, 0.1),
    "clearance": (0.0, 0.3),
    "clearance_floor": (0.0, 0.3),
}


def _design_values(table, defaults: dict) -> dict:
    values = dict(defaults)
    for key, f in DESIGN_FIELDS.items():
        if table.has(key):
            if f.type in (int, "int"):
                ilow, ihigh = INTEGER_RANGES.get(key, (0, None))
                values[key] = table.integer(key, minimum=ilow, maximum=ihigh)
            else:
                low, high = FLOAT_RANGES.get(key, (0.0, None))
                values[key] = table.number(key, minimum=low, maximum=high)
    return values


def _design(entry, defaults: dict) -> GaitDesign:
    entry.reject_unknown(set(DESIGN_FIELDS) | {"name", "step_length", "step_time", "description"})
    values = _design_values(entry, defaults)
    return GaitDesign(
        entry.name("name"),
        entry.number("step_length", positive=True),
        entry.number("step_time", positive=True),
        **values,
    )


def build_biped_gait_library(recipe, text: str, progress=print) -> MotionLibrary:
    recipe.reject_unknown({"library", "design", "gait", "stand", "transition", "family"})
    lib = recipe.subtable("library")
    lib.reject_unknown(
        {
            "name",
            "builder",
            "robot",
            "description",
            "allow_failures",
            "max_solver_iterations",
            "max_solver_seconds",
        }
    )
    # everything is checked before the first solve
    library_name = lib.name("name")
    if lib.string("robot") != BIPED_ROBOT:
        raise lib.error(
            f"the biped_gaits builder designs gaits for the shipped seven-link "
            f"biped: robot must be {BIPED_ROBOT!r}",
            "robot",
        )
    budget = SolverBudget.from_fields(lib, GAIT_ITERATIONS, GAIT_SECONDS)
    allow_failures = lib.boolean("allow_failures", False)
    defaults = {}
    if recipe.has("design"):
        d = recipe.subtable("design")
        d.reject_unknown(set(DESIGN_FIELDS))
        defaults = _design_values(d, {})
    entries = recipe.tables("gait")
    designs = [_design(entry, defaults) for entry in entries]
    seen: set[str] = set()
    for entry, design in zip(entries, designs, strict=True):
        if name_key(design.name) in seen:
            raise entry.error(f"a second motion named {design.name!r}", "name")
        seen.add(name_key(design.name))
    stand = recipe.subtable("stand")
    stand.reject_unknown({"name", "near", "description"})
    name = stand.name("name")
    if name_key(name) in seen:
        raise stand.error(f"a second motion named {name!r}", "name")
    near = stand.string("near")
    if near not in {design.name for design in designs}:
        raise stand.error(f"no gait named {near!r}", "near")
    transitions = _transitions_of(recipe, designs, seen | {name_key(name)})
    family = _family_of(recipe, defaults, seen | {name_key(name)})
    total = len(entries) + 1 + len(transitions) + (family is not None)
    motions: list[Motion] = []
    gaits = {}
    summary = []
    for k, (entry, design) in enumerate(zip(entries, designs, strict=True), 1):
        progress(
            f"[{k}/{total}] solving {design.name} (L = {design.step_length} m, "
            f"T = {design.step_time} s, IPOPT)"
        )
        sol = design_gait(design, progress, budget.ipopt_options())
        if not allow_failures:
            budget.check(sol.status, f"gait {design.name}", recipe.file)
        report = verify_gait(sol.motion, design)
        failures = acceptance_failures(report)
        meta = {
            "method": "IPOPT over symmetric Fourier coefficients, lifted with the samples "
            "(casadi.nlpsol, exact Hessian), seeded by the paper's construction (hip "
            "and swing-foot paths, two-link inverse kinematics, eq. 20); ZMP of eq. "
            "21 and with rotational inertia, double support as a closed chain "
            "(docs/biped_gaits.md)",
            "design": {k: v for k, v in dataclasses.asdict(design).items() if k != "extra"},
            "solver_status": sol.status,
            "iterations": sol.iterations,
            "achieved": report,
            "acceptance_failures": failures,
            "stance_rule": "step 1 (phase in [0, T)): foot 1 stance at x = 0; step 2: foot 2",
            "description": entry.string("description", ""),
        }
        if not sol.success:
            meta["acceptance_failures"] = [f"IPOPT: {sol.status}", *failures]
        m = sol.motion
        motions.append(Motion(m.name, m.kind, m.a0, m.a, m.b, m.nominal_period, meta))
        gaits[design.name] = m
        summary.append((design.name, report, meta["acceptance_failures"]))
        progress(
            f"  {design.name}: {sol.status}, {sol.iterations} iterations; ZMP margin "
            f"{report['zmp_min_margin_m'] * 100:.2f} cm (full inertia "
            f"{report['zmp_full_min_margin_m'] * 100:.2f} cm; other foot's frame "
            f"{report['zmp_full_double_support_other_frame_min_margin_m'] * 100:.2f} cm), "
            f"clearance {report['swing_foot_mid_swing_clearance_m'] * 100:.2f} cm, rear "
            f"foot in double support <= "
            f"{report['double_support_foot_acceleration_max_m_s2']:.3f} m/s^2, condition "
            f"(16) margin {report['condition16_min_margin']:.3f}"
            + (
                f"; FAILS: {'; '.join(meta['acceptance_failures'])}"
                if meta["acceptance_failures"]
                else ""
            )
        )
    progress(
        f"[{len(entries) + 1}/{total}] solving {name} (posture near the mean of {near}, IPOPT)"
    )
    q, info = standing_posture(gaits[near].a0, solver_options=budget.ipopt_options())
    budget.check(info["solver_status"], f"posture {name}", recipe.file)
    if not info["success"]:
        raise stand.error(f"IPOPT did not converge ({info['solver_status']})")
    bm = biped_model()
    zero = np.zeros((1, 6))
    zmp = float(bm.zmp_point_mass(q[None, :], zero, zero, 1)[0])
    g = GEOMETRY
    motions.append(
        Motion.constant(
            name,
            q,
            {
                "method": "IPOPT: feet flat side by side, centre of mass over the middle of "
                f"the feet, closest to the mean posture of {near}",
                "solver_status": info["solver_status"],
                "iterations": info["iterations"],
                "achieved": {
                    "zmp_x_m": zmp,
                    "zmp_min_margin_m": min(zmp + g.heel, g.toe - zmp),
                    "knee_flexion_deg": float(np.degrees(np.pi - q[1])),
                },
                "description": stand.string("description", ""),
            },
        )
    )
    for k, (entry, tdesign) in enumerate(transitions, len(entries) + 2):
        progress(
            f"[{k}/{total}] solving {tdesign.name} ({tdesign.steps} step"
            f"{'s' if tdesign.steps > 1 else ''} from {tdesign.source.name} to "
            f"{tdesign.target.name}, IPOPT)"
        )
        # (a transition that misses its acceptance is refused there, unless allow_failures)
        motions.extend(
            _transition_motions(
                entry, tdesign, gaits, budget, allow_failures, recipe.file, progress
            )
        )
    families = {}
    if family is not None:
        progress(
            f"[{total}/{total}] solving gait family {family.name} "
            f"({len(family.step_lengths)} x {len(family.step_times)} nodes up to "
            f"{family.max_speed:g} m/s, IPOPT by continuation)"
        )
        nodes, record = build_family(family, budget.ipopt_options(), progress)
        if not record["check"]["members"]:
            raise CpgtoolError(
                f"gait family {family.name}: no cell of nodes passes its check (a denser grid "
                "of nodes, or a smaller range)",
                file=recipe.file,
                field="family",
            )
        motions.extend(nodes)
        families[family.name] = record
    library = MotionLibrary(
        library_name,
        lib.string("robot"),
        biped_limits(),
        motions,
        description=lib.string("description", ""),
        recipe=text,
        metadata={
            "builder": "biped_gaits",
            "coordinates": "q = [theta1..theta5, theta0], see scenarios.md section B",
            "geometry": dataclasses.asdict(GEOMETRY),
            **({"families": families} if families else {}),
        },
    )
    failed = [(n, f) for n, _, f in summary if f]
    if failed and not allow_failures:
        n, f = failed[0]
        raise CpgtoolError(
            f"gait {n} misses its acceptance criteria: {'; '.join(f)} "
            "(set library.allow_failures = true to store it marked)",
            file=recipe.file,
            field=f"gait.{n}",
        )
    return library


def _family_of(recipe, defaults: dict, taken: set[str]) -> FamilyDesign | None:
    """``[family]``: the grid of nodes and the family's limits, checked before any solve."""
    if not recipe.has("family"):
        return None
    entry = recipe.subtable("family")
    entry.reject_unknown(
        {"name", "step_lengths", "step_times", "max_speed", "max_change", "workers", "description"}
        | set(DESIGN_FIELDS)
    )
    name = entry.name("name")
    grids = {}
    for key, low, high in (("step_lengths", 0.02, 1.5), ("step_times", 0.3, 20.0)):
        v = entry.vector(key)
        if v.size < 2 or v.size > 64:
            raise entry.error(f"expected 2 to 64 values, got {v.size}", key)
        if np.any(v < low) or np.any(v > high):
            raise entry.error(f"values must be in [{low:g}, {high:g}]", key)
        if np.unique(v).size != v.size:
            raise entry.error("values must be distinct", key)
        grids[key] = tuple(sorted(float(x) for x in v))
    change = entry.subtable("max_change")
    change.reject_unknown({"step_length", "step_frequency", "step_length_per_step_time_squared"})
    design = FamilyDesign(
        name,
        grids["step_lengths"],
        grids["step_times"],
        entry.number("max_speed", positive=True, maximum=10.0),
        change.number("step_length", positive=True, maximum=1.5),
        change.number("step_frequency", positive=True, maximum=10.0),
        change.number("step_length_per_step_time_squared", 1e3, positive=True, maximum=1e3),
        _design_values(entry, defaults),
        entry.integer("workers", 2, minimum=1, maximum=64),
    )
    for L in design.step_lengths:
        for f in design.frequencies:
            if name_key(design.node_name(L, f)) in taken:
                raise entry.error(f"a second motion named {design.node_name(L, f)!r}", "name")
    return design


#: how many steps a transition may take
MAX_TRANSITION_STEPS = 4


def _transitions_of(recipe, designs: list[GaitDesign], taken: set[str]) -> list:
    """``[[transition]]``: (table, design) per transition, checked before the first solve:
    ``from`` and ``to`` name two different gaits of the recipe, ``steps`` in [1, 4], and the
    names the transition's two motions get (``name``, default ``FROM_to_TO``, and
    ``NAME_mirrored``) are new."""
    by_name = {d.name: d for d in designs}
    out = []
    for entry in recipe.tables("transition") if recipe.has("transition") else []:
        entry.reject_unknown({"name", "from", "to", "steps", "description"})
        source, target = entry.string("from"), entry.string("to")
        for key, gait in (("from", source), ("to", target)):
            if gait not in by_name:
                raise entry.error(f"no gait named {gait!r}", key)
        if source == target:
            raise entry.error("a transition connects two different gaits", "to")
        name = entry.name("name") if entry.has("name") else f"{source}_to_{target}"
        for motion_name in (name, f"{name}_mirrored"):
            if name_key(motion_name) in taken:
                raise entry.error(f"a second motion named {motion_name!r}", "name")
            taken.add(name_key(motion_name))
        steps = entry.integer("steps", 1, minimum=1, maximum=MAX_TRANSITION_STEPS)
        out.append((entry, TransitionDesign(name, by_name[source], by_name[target], steps)))
    return out


def _transition_motions(
    entry, design: TransitionDesign, gaits: dict, budget, allow_failures, file, progress
) -> list[Motion]:
    """The transition solved and checked, as two motions: from the start of the source's
    step 1 (foot 1 standing) and its mirror image from the start of its step 2. Their
    metadata say where each is entered and left (the source's phase, the window, the
    target's phase) and which foot stands in each step."""
    source, target = gaits[design.source.name], gaits[design.target.name]
    sol = design_transition(design, source, target, progress, budget.ipopt_options())
    if not allow_failures:
        budget.check(sol.status, f"transition {design.name}", file)
    report = verify_transition(sol.motion, design, source, target)
    failures = transition_failures(report)
    if not sol.success:
        failures = [f"IPOPT: {sol.status}", *failures]
    progress(
        f"  {design.name}: {sol.status}, {sol.iterations} iterations; ZMP margin "
        f"{report['zmp_min_margin_m'] * 100:.2f} cm (rear foot's frame "
        f"{report['zmp_double_support_other_frame_min_margin_m'] * 100:.2f} cm), clearance "
        f"{report['swing_foot_mid_swing_clearance_m'] * 100:.2f} cm, torque "
        f"{report['torque_peak_ratio']:.2f}x and |qdd| {report['acceleration_peak_ratio']:.2f}x "
        "the gaits' peaks" + (f"; FAILS: {'; '.join(failures)}" if failures else "")
    )
    if failures and not allow_failures:
        raise CpgtoolError(
            f"transition {design.name} misses its acceptance criteria: {'; '.join(failures)} "
            f"(try more steps, or an intermediate gait between {design.source.name} and "
            f"{design.target.name})",
            file=file,
            field=f"transition.{design.name}",
        )
    T_a = design.source.step_time
    starts = np.r_[0.0, np.cumsum(design.step_times)[:-1]]
    common = {
        "method": "IPOPT over Fourier coefficients of a non-periodic window, lifted with the "
        "samples (the gait NLP), q, qd and qdd equal to both gaits' at the window's ends; "
        "each step under the gait constraints seen from its stance foot "
        "(docs/biped_gaits.md, Transitions)",
        "transition": {
            "from": design.source.name,
            "to": design.target.name,
            "steps": design.steps,
            "window": design.duration,
            "target_phase": design.target_phase,
            "step_starts": starts.tolist(),
            "step_times": design.step_times.tolist(),
            "step_lengths": design.step_lengths.tolist(),
            "double_support": design.source.double_support,
        },
        "solver_status": sol.status,
        "iterations": sol.iterations,
        "achieved": report,
        "acceptance_failures": failures,
        "description": entry.string("description", ""),
    }
    out = []
    for mirrored, source_phase in ((False, 0.0), (True, T_a)):
        stances = [1 + (j + mirrored) % 2 for j in range(design.steps)]
        target_phase = (design.target_phase + mirrored * design.target.step_time) % (
            design.target.stride
        )
        meta = dict(common)
        meta["transition"] = {
            **common["transition"],
            "source_phase": source_phase,
            "target_phase": target_phase,
            "stances": stances,
        }
        if mirrored:
            out.append(mirrored_motion(sol.motion, f"{design.name}_mirrored", meta))
        else:
            m = sol.motion
            out.append(Motion(design.name, m.kind, m.a0, m.a, m.b, m.nominal_period, meta))
    return out
