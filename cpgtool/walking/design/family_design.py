"""``[family]`` of a biped recipe: the nodes of a gait family solved by continuation, and the
family checked on a grid twice as dense as its nodes (:mod:`cpgtool.walking.gait_family`).

Each node is the gait NLP of ``docs/biped_gaits.md`` at (L_i, T_j), started from the solved
neighbour at the next slower tempo (or, for the slowest, the next shorter step): a
continuation keeps the nodes on one branch of solutions, which is what makes the
coefficients interpolate (seeded independently, two neighbouring solutions can be different
local optima whose average is not a gait). Nodes faster than ``max_speed`` (L / T) are not
built; a member must lie in a cell whose four corners are built.

The check evaluates every cell's edge midpoints and centre (and the nodes) with the gait
acceptance code: both zero moment points (in double support also in the rear foot's frame),
how far the rear foot slides and how deep a sole goes in double support, mid-swing clearance,
bounds, speeds and condition (16). The thresholds are the transitions' (1.5 cm, 1 mm,
0.5 mm, 2 cm), the figures the issue asks of a walk through changes of gait.
"""

from __future__ import annotations

import contextlib
import ctypes
import dataclasses
import multiprocessing
import multiprocessing.pool
import time
from collections.abc import Iterator, Sequence
from pathlib import Path

import casadi
import numpy as np

from cpgtool.core.errors import CpgtoolError
from cpgtool.core.motion import Motion
from cpgtool.walking.design.gait_check import acceptance_failures, stride_kinematics, verify_gait
from cpgtool.walking.design.gait_nlp import design_gait
from cpgtool.walking.gait_family import GaitFamily, PlanarLegs, stride_coefficients
from cpgtool.walking.gaits import GaitDesign
from cpgtool.walking.model import GEOMETRY

#: what every node and every checked member must keep (the issue's walk-through figures)
FAMILY_ACCEPTANCE = {
    "zmp_min_margin_m": (">=", 0.015),
    "zmp_full_min_margin_m": (">=", 0.015),
    "zmp_double_support_other_frame_min_margin_m": (">=", 0.015),
    "zmp_full_double_support_other_frame_min_margin_m": (">=", 0.015),
    "double_support_slide_m": ("<=", 0.001),
    "sole_depth_m": ("<=", 0.0005),
    "swing_foot_mid_swing_clearance_m": (">=", 0.02),
    "bound_min_margin_deg": (">", 0.0),
    "max_speed_deg_s": ("<", 180.0),
    "condition16_min_margin": (">=", 0.0),
}


@dataclasses.dataclass(frozen=True)
class FamilyDesign:
    name: str
    step_lengths: tuple[float, ...]
    step_times: tuple[float, ...]  # slowest first after sorting by frequency
    max_speed: float
    max_step_length_change: float
    max_step_frequency_change: float
    step_length_change_per_s2: float
    gait: dict  # GaitDesign fields shared by every node
    workers: int = 2

    @property
    def frequencies(self) -> np.ndarray:
        return np.sort(1.0 / np.asarray(self.step_times))

    def built(self, L: float, f: float) -> bool:
        return L * f <= self.max_speed * (1 + 1e-12)

    def node_name(self, L: float, f: float) -> str:
        return f"{self.name}_L{L:g}_T{1.0 / f:.4g}"

    def design(self, L: float, T: float, name: str) -> GaitDesign:
        return GaitDesign(name, float(L), float(T), **self.gait)


def member_report(motion: Motion, design: GaitDesign, samples: int = 2000) -> dict[str, float]:
    """The gait's acceptance report plus what a walk needs of a member: the rear foot's slide
    in double support (the x range of its ankle, so a foot put down a little off L and kept
    there does not count) and the deepest sole point (m, >= 0)."""
    k = stride_kinematics(motion, design, samples)
    report = verify_gait(motion, design, samples, k)
    local = np.mod(k["t"], design.step_time)
    ds = local <= design.double_support * design.step_time
    slide = 0.0
    for second in (False, True):
        rows = ds & (k["second_step"] == second)
        slide = max(slide, float(np.ptp(k["foot_motion"][rows, 0, 0])))
    report["double_support_slide_m"] = slide
    report["sole_depth_m"] = float(max(0.0, -report["swing_foot_min_height_m"]))
    return report


def member_failures(report: dict[str, float]) -> list[str]:
    return acceptance_failures(report, FAMILY_ACCEPTANCE)


def solve_row(
    design: FamilyDesign, i: int, start, options: dict, columns: Sequence[int]
) -> list[tuple]:
    """The nodes of row i (one step length) in ``columns`` (tempo indices, slowest first) by
    continuation: (j, motion or None, status, iterations, seconds, failures) per node not
    too fast; a node the NLP does not make, or that misses :data:`FAMILY_ACCEPTANCE`, is
    left out (None) and the next starts from the last one made."""
    Li = design.step_lengths[i]
    frequencies = design.frequencies
    out = []
    for j in columns:
        fj = frequencies[j]
        if not design.built(Li, fj):
            continue
        name = design.node_name(Li, fj)
        gait = design.design(Li, 1.0 / fj, name)
        t0 = time.perf_counter()
        sol = design_gait(gait, None, options, start)
        seconds = time.perf_counter() - t0
        m = sol.motion
        report = member_report(m, gait)
        failures = ([] if sol.success else [f"IPOPT: {sol.status}"]) + member_failures(report)
        motion = None
        if not failures:
            meta = {
                "method": "IPOPT, the gait NLP started from the family's neighbouring node "
                "(docs/biped_gaits.md, Gait family)",
                "design": {k: v for k, v in dataclasses.asdict(gait).items() if k != "extra"},
                "family": {"name": design.name, "step_length": Li, "step_time": 1.0 / fj},
                "solver_status": sol.status,
                "iterations": sol.iterations,
                "achieved": report,
                "acceptance_failures": [],
                "stance_rule": "step 1 (phase in [0, T)): foot 1 stance at x = 0; step 2: foot 2",
            }
            motion = Motion(name, m.kind, m.a0, m.a, m.b, m.nominal_period, meta)
            start = stride_coefficients(m)
        out.append((j, motion, sol.status, sol.iterations, seconds, failures))
    return out


def solve_nodes(design: FamilyDesign, options: dict, progress, workers: int = 1) -> dict:
    """The nodes: the slowest tempo of every step length first, each started from the one
    below; then each row from its slowest node, rows on ``workers`` processes."""
    nodes: dict[tuple[int, int], Motion] = {}
    failed: list[dict] = []

    def take(i, results):
        for j, motion, status, iterations, seconds, failures in results:
            name = design.node_name(design.step_lengths[i], design.frequencies[j])
            progress(
                f"  {name}: {status}, {iterations} iterations, {seconds:.1f} s"
                + (f"; left out: {'; '.join(failures)}" if failures else "")
            )
            if motion is None:
                failed.append({"node": name, "failures": failures})
            else:
                nodes[(i, j)] = motion

    rows = range(len(design.step_lengths))
    # each row starts from its slowest node, or where that was not made, from the last
    # slowest node made below it
    starts: dict[int, np.ndarray | None] = {}
    previous = None
    for i in rows:
        first = solve_row(design, i, previous, options, [0])
        take(i, first)
        if first and first[0][1] is not None:
            previous = stride_coefficients(first[0][1])
        starts[i] = previous
    columns = range(1, len(design.step_times))
    jobs = [(design, i, starts[i], options, columns) for i in rows]
    if workers > 1:
        with _process_pool(workers) as pool:
            for i, results in pool.imap_unordered(_solve_row_job, jobs):
                take(i, results)
    else:
        for job in jobs:
            take(job[1], solve_row(*job))
    return {"nodes": nodes, "failed": failed}


def family_of(design: FamilyDesign, nodes: dict[tuple[int, int], Motion]) -> GaitFamily:
    """The family over the built nodes (zeros stand in for the nodes too fast to build;
    no member is interpolated from them)."""
    L, f = np.asarray(design.step_lengths), design.frequencies
    shape = next(iter(nodes.values())).a.shape
    zero = np.zeros((shape[0], 2 * shape[1] + 1))
    C = [
        [stride_coefficients(m) if (m := nodes.get((i, j))) else zero for j in range(f.size)]
        for i in range(L.size)
    ]
    names = tuple(
        tuple(nodes[(i, j)].name if (i, j) in nodes else None for j in range(f.size))
        for i in range(L.size)
    )
    return GaitFamily(
        design.name,
        L,
        f,
        np.asarray(C),
        float(design.gait.get("double_support", 0.3)),
        design.max_step_length_change,
        design.max_step_frequency_change,
        design.max_speed,
        PlanarLegs(GEOMETRY.shank, GEOMETRY.thigh),
        names,
        step_length_change_per_s2=design.step_length_change_per_s2,
    )


def check_family(family: GaitFamily, design: FamilyDesign, progress) -> tuple[GaitFamily, dict]:
    """Every node, edge midpoint and cell centre inside the range, checked. A cell with a
    point that misses :data:`FAMILY_ACCEPTANCE` (on its edge or inside) is left out of the
    range; the family without those cells, and the check: the worst of each figure over the
    points that stay members, where it is, and the points that failed."""
    L, f = family.step_lengths, family.step_frequencies
    Ls = np.empty(2 * L.size - 1)
    Ls[::2], Ls[1::2] = L, (L[1:] + L[:-1]) / 2
    fs = np.empty(2 * f.size - 1)
    fs[::2], fs[1::2] = f, (f[1:] + f[:-1]) / 2
    grid = [(a, b) for a in range(Ls.size) for b in range(fs.size)]
    points = [(a, b) for a, b in grid if family.walks(Ls[a], 1.0 / fs[b])]
    t0 = time.perf_counter()
    reports = _map(
        design.workers, _member_at, [(family, design, (Ls[a], fs[b])) for a, b in points]
    )
    failing, excluded = [], set()
    for (a, b), report in zip(points, reports, strict=True):
        fails = member_failures(report)
        if fails:
            failing.append({"step_length": Ls[a], "step_time": 1.0 / fs[b], "failures": fails})
            # the cells this check point lies in: one inside, two on an edge, four at a node
            for ci in {max(a - 1, 0) // 2, min(a, 2 * L.size - 3) // 2}:
                for cj in {max(b - 1, 0) // 2, min(b, 2 * f.size - 3) // 2}:
                    excluded.add((ci, cj))
    kept = dataclasses.replace(family, excluded=frozenset(excluded))
    worst: dict[str, list] = {}
    members = 0
    for (a, b), report in zip(points, reports, strict=True):
        Li, T = float(Ls[a]), float(1.0 / fs[b])
        if not kept.walks(Li, T):
            continue
        members += 1
        for key, (op, _) in FAMILY_ACCEPTANCE.items():
            v = report[key]
            better_low = op in ("<=", "<")
            if key not in worst or (v > worst[key][0] if better_low else v < worst[key][0]):
                worst[key] = [v, Li, T]
    progress(
        f"  checked {len(points)} members ({Ls.size} x {fs.size} grid) in "
        f"{time.perf_counter() - t0:.1f} s; {len(failing)} fail: {len(excluded)} cells left "
        "out of the range"
    )
    return kept, {
        "grid": {"step_lengths": Ls.tolist(), "step_frequencies": fs.tolist()},
        "points": len(points),
        "members": members,
        "worst": {
            k: {"value": v[0], "step_length": v[1], "step_time": v[2]} for k, v in worst.items()
        },
        "failing": failing,
        "acceptance": {k: [op, lim] for k, (op, lim) in FAMILY_ACCEPTANCE.items()},
    }


#: samples a stride of the check (the gaits' own check: 2000; a stride of 2 to 8 s)
CHECK_SAMPLES = 1000


def _member_at(args) -> dict[str, float]:
    family, design, (L, f) = args
    gait = design.design(L, 1.0 / f, "member")
    return member_report(family.gait(L, 1.0 / f), gait, CHECK_SAMPLES)


def _map(workers: int, fn, items: list) -> list:
    """fn over items, on ``workers`` forked processes (in order)."""
    if workers <= 1 or len(items) < 2:
        return [fn(x) for x in items]
    with _process_pool(workers) as pool:
        return list(pool.imap(fn, items, chunksize=max(1, len(items) // (4 * workers))))


def _solve_row_job(args) -> tuple[int, list[tuple]]:
    return args[1], solve_row(*args)


@contextlib.contextmanager
def _process_pool(workers: int) -> Iterator[multiprocessing.pool.Pool]:
    """Forked worker processes (they inherit the compiled NLP blocks), each with CasADi's
    OpenBLAS on one thread (two workers on two cores would otherwise run four threads that
    spin against each other). Leaving the block by an exception (a Ctrl-C) terminates the
    workers at once instead of waiting for the rows under way."""
    pool = multiprocessing.get_context("fork").Pool(workers, initializer=_one_blas_thread)
    try:
        yield pool
    except BaseException:
        pool.terminate()
        raise
    else:
        pool.close()
    finally:
        pool.join()


def _one_blas_thread() -> None:
    library = Path(casadi.__file__).parent / "libcasadi-tp-openblas.so"
    try:
        ctypes.CDLL(str(library)).openblas_set_num_threads(1)
    except (OSError, AttributeError):
        pass  # another BLAS: its own threads


def family_record(design: FamilyDesign, family: GaitFamily, check: dict) -> dict:
    """The library's record of the family (its ``families`` metadata entry)."""
    return {
        "step_lengths": family.step_lengths.tolist(),
        "step_frequencies": family.step_frequencies.tolist(),
        "nodes": [list(row) for row in family.node_names],
        "max_speed": design.max_speed,
        "excluded_cells": sorted([int(i), int(j)] for i, j in family.excluded),
        "legs": {"shank": family.legs.shank, "thigh": family.legs.thigh},
        "double_support": family.double_support,
        "max_change": {
            "step_length": design.max_step_length_change,
            "step_frequency": design.max_step_frequency_change,
            "step_length_per_step_time_squared": design.step_length_change_per_s2,
        },
        "method": "nodes: the gait NLP by continuation (each from its slower neighbour); "
        "members: the nodes' hip, swing ankle, swing sole and torso over step 1 interpolated "
        "bilinearly in (L, 1/T), two-link inverse kinematics, the mirror for step 2, a DFT; "
        "changes: swing blends of at most max_change a step (docs/biped_gaits.md, Gait family)",
        "check": check,
    }


def build_family(design: FamilyDesign, options: dict, progress) -> tuple[list[Motion], dict]:
    """The family's nodes (library motions) and its record, checked on the dense grid."""
    t0 = time.perf_counter()
    solved = solve_nodes(design, options, progress, design.workers)
    nodes = solved["nodes"]
    if not nodes:
        raise CpgtoolError(
            f"gait family {design.name}: the NLP made none of its nodes", field="family"
        )
    family = family_of(design, nodes)
    progress(f"  {len(nodes)} nodes in {time.perf_counter() - t0:.1f} s")
    family, check = check_family(family, design, progress)
    record = family_record(design, family, check)
    record["left_out"] = solved["failed"]
    order = sorted(nodes)
    return [nodes[k] for k in order], record
