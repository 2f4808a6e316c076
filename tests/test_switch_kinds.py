"""One description of a switch, played by every integrator (issue 28): a kind of switch
defined once, here, in a few lines, is seen by CVODES and RK4 (``Integrator.run``), by the
batched sweep integrator, by the online stepper and by the exported C, and they agree on
it."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from cpgtool.core.gains import Gains
from cpgtool.core.initial_state import state_from_robot
from cpgtool.core.reference_timeline import Segment
from cpgtool.engine.integrator import Integrator
from cpgtool.engine.online import OnlineCPG
from cpgtool.engine.switches import AlignedSwitch, Switch, switch_of
from cpgtool.library.store import MotionLibrary
from cpgtool.runs.schedule import Schedule
from cpgtool.runs.sweep_batch import run_schedule_batch
from cpgtool.runs.sweep_plan import SweepSettings

ROOT = Path(__file__).resolve().parents[1]
LIB = MotionLibrary.load(ROOT / "libraries" / "iiwa.h5")
GAINS = Gains(15.0, 10.0, 25.0, 0.0)  # AS: phidot = 1, the phase a clean witness
SWITCH = 4.0


class PhaseReset(Switch):
    """The dummy kind: at the switch the phase restarts at ``phase`` (what a CPG's phase
    resetting does on a sensory event such as a touchdown); the rest as the paper's switch."""

    name = "phase_reset"

    def __init__(self, phase: float):
        self.phase = phase

    def enter(self, ctx, timeline, i, x):
        entry = super().enter(ctx, timeline, i, x)
        return dataclasses.replace(entry, state=np.r_[entry.state[:-1], self.phase])

    def c_entry(self) -> str:
        return (
            "static int cpg_enter_phase_reset(cpg_t *c, int motion, double played, double blend)\n"
            "{\n    (void)motion; (void)played; (void)blend;\n"
            f"    c->z[CPG_NX - 1] = {self.phase!r};\n    return CPG_OK;\n}}\n"
        )


def _segments(kind) -> list[Segment]:
    return [
        Segment(0.0, LIB["horizontal_circle"], 10.0),
        Segment(SWITCH, LIB["vertical_circle"], 10.0, switch=kind),
    ]


def _x0() -> np.ndarray:
    lim = LIB.limits
    y0 = LIB["horizontal_circle"].evaluate([0.0], 10.0)[0][0]
    return state_from_robot(y0, np.zeros(lim.n), lim, 0.0)


T = np.round(np.arange(0, 6.0 + 1e-9, 0.01), 10)


@pytest.fixture(scope="module")
def offline():
    integ = Integrator(LIB.limits, GAINS, LIB.max_harmonics)
    return {
        (method, reset): integ.run(
            _segments(PhaseReset(0.0) if reset else None), _x0(), T, method=method, dt=1e-3
        )
        for method in ("cvodes", "rk4")
        for reset in (False, True)
    }


def test_the_kind_is_chosen_once_from_the_segment():
    seg = _segments(PhaseReset(0.0))[1]
    assert isinstance(switch_of(seg, 1), PhaseReset)
    assert type(switch_of(dataclasses.replace(seg, switch=None), 1)) is Switch


@pytest.mark.parametrize("method", ["cvodes", "rk4"])
def test_cvodes_and_rk4_play_the_new_kind(offline, method):
    plain, reset = offline[(method, False)], offline[(method, True)]
    before = T < SWITCH
    np.testing.assert_array_equal(plain.phi[before], reset.phi[before])
    after = (T >= SWITCH) & (T <= SWITCH + 0.5)
    # the phase restarts at 0 at the switch and runs on at about 1 s/s
    assert abs(reset.phi[T == SWITCH][0]) < 1e-12
    np.testing.assert_allclose(reset.phi[after], T[after] - SWITCH, atol=0.05)
    np.testing.assert_allclose(plain.phi[after], T[after], atol=0.05)


def test_cvodes_and_rk4_agree_through_the_new_kind(offline):
    np.testing.assert_allclose(offline[("rk4", True)].y, offline[("cvodes", True)].y, atol=1e-6)


def test_the_online_stepper_plays_the_new_kind(offline):
    lim = LIB.limits
    cpg = OnlineCPG(lim, GAINS, LIB["horizontal_circle"], 10.0, state=_x0())
    steps_before = int(round(SWITCH / 1e-3))
    for _ in range(steps_before):
        cpg.step(1e-3)
    cpg.switch(LIB["vertical_circle"], 10.0, kind=PhaseReset(0.0))
    assert cpg.phi == 0.0
    for _ in range(2000):
        y, _ = cpg.step(1e-3)
    rk4 = offline[("rk4", True)]
    k = int(np.flatnonzero(np.isclose(T, SWITCH + 2.0))[0])
    np.testing.assert_allclose(y, rk4.y[k], atol=1e-9)
    assert abs(cpg.phi - rk4.phi[k]) < 1e-9


def test_the_batched_sweep_plays_the_new_kind(offline):
    sched = Schedule.load(ROOT / "experiments" / "iiwa_rehab_instant.toml")
    rows = {}
    for reset in (False, True):
        s = dataclasses.replace(
            sched,
            segments=_segments(PhaseReset(0.0) if reset else None),
            x0=_x0(),
            duration=6.0,
            sample_rate=100.0,
        )
        spec = {**GAINS.to_dict(), "period_scale": 1.0, "run": 0, "key": "k"}
        rows[reset] = run_schedule_batch(s, SweepSettings(batch=2, dt=1e-3), [spec])[0]
    for reset in (False, True):
        rk4 = offline[("rk4", reset)]
        assert abs(rows[reset]["final_phi_minus_t"] - (rk4.phi[-1] - T[-1])) < 1e-9
    assert rows[True]["final_phi_minus_t"] - rows[False]["final_phi_minus_t"] == pytest.approx(
        -SWITCH, abs=0.1
    )


def test_every_model_output_is_a_named_attribute_of_a_trajectory(offline):
    """No ``__getattr__``: each of the model's outputs is a property tools and readers see."""
    import inspect

    from cpgtool.core.oscillator import OUTPUT_NAMES
    from cpgtool.engine.integrator import Trajectory

    members = dict(inspect.getmembers(Trajectory))
    traj = offline[("cvodes", False)]
    for name in OUTPUT_NAMES:
        assert isinstance(members.get(name), property), name
        assert getattr(traj, name) is traj.outputs[name]
    assert "__getattr__" not in Trajectory.__dict__


def test_the_online_stepper_aligns_an_instantaneous_switch_as_the_offline_run_does():
    """``align`` with blend 0: the phase of least Lyapunov value, online as offline (the
    online stepper ignored it before the switch kinds were one description)."""
    lim = LIB.limits
    gains = Gains(15.0, 10.0, 25.0, 10.0)
    segs = [
        Segment(0.0, LIB["horizontal_circle"], 10.0),
        Segment(SWITCH, LIB["vertical_circle"], 10.0, align=True),
    ]
    rk4 = Integrator(lim, gains, LIB.max_harmonics).run(segs, _x0(), T, method="rk4", dt=1e-3)
    cpg = OnlineCPG(lim, gains, LIB["horizontal_circle"], 10.0, state=_x0())
    for _ in range(int(round(SWITCH / 1e-3))):
        cpg.step(1e-3)
    before = cpg.phi
    cpg.switch(LIB["vertical_circle"], 10.0, align=True)
    k = int(np.flatnonzero(np.isclose(T, SWITCH))[0])
    assert abs(cpg.phi - rk4.phi[k]) < 1e-9 and abs(cpg.phi - before) > 1e-3  # it moved
    for _ in range(2000):
        y, _ = cpg.step(1e-3)
    np.testing.assert_allclose(
        y, rk4.y[int(np.flatnonzero(np.isclose(T, SWITCH + 2.0))[0])], atol=1e-9
    )


C_DRIVER = r"""
#include <stdio.h>
#include "cpg.h"
/* the horizontal circle from rest at its phase 0, the new kind into the vertical circle at
 * 4 s; y per 1 ms step */
int main(void)
{
    cpg_t c;
    double y[CPG_JOINTS], yd[CPG_JOINTS];
    long k;
    int j;
    if (cpg_init(&c, cpg_motion_index("horizontal_circle"), 10.0, 0.0) != CPG_OK) return 3;
    for (k = 0; k < 6000; ++k) {
        if (k == 4000)
            cpg_switch_as(&c, CPG_SWITCH_PHASE_RESET, cpg_motion_index("vertical_circle"), 10.0,
                          0.0);
        if (cpg_step(&c, 0.001, y, yd, NULL) != CPG_OK) return 1;
        for (j = 0; j < CPG_JOINTS; ++j) printf("%.17g%s", y[j], j + 1 < CPG_JOINTS ? "," : "\n");
    }
    return 0;
}
"""


@pytest.mark.slow
def test_the_exported_c_plays_the_new_kind(offline, tmp_path):
    """The kind exported with the library (``export_c(..., switches=[kind])``): the C walk
    calls its entry through ``CPG_SWITCH_PHASE_RESET`` and follows the RK4 run to 1e-9."""
    import c_build

    from cpgtool.export.c_export import export_c

    export_c(LIB, tmp_path / "c", gains=GAINS, switches=[PhaseReset(0.0)], progress=lambda _: None)
    assert "#define CPG_SWITCH_PHASE_RESET 5" in (tmp_path / "c" / "cpg.h").read_text()
    rows, _ = c_build.rows(c_build.build(tmp_path / "c", {"driver": C_DRIVER}), "driver")
    rk4 = offline[("rk4", True)]
    steps = np.round(T[1:] / 1e-3).astype(int) - 1  # row s is the output at (s + 1) ms
    assert np.abs(rows[steps] - rk4.y[1:]).max() < 1e-9


def test_a_kind_whose_name_is_not_a_c_identifier_is_refused(tmp_path):
    from cpgtool.core.errors import CpgtoolError
    from cpgtool.export.c_export import export_c

    class Hostile(PhaseReset):
        name = 'x); system("rm -rf /"); ('

    class WithoutC(Switch):
        name = "without_c"

    with pytest.raises(CpgtoolError, match="lower-case letters"):
        export_c(LIB, tmp_path / "c", gains=GAINS, switches=[Hostile(0.0)], progress=print)
    with pytest.raises(CpgtoolError, match="'without_c' has no C entry"):
        export_c(LIB, tmp_path / "c", gains=GAINS, switches=[WithoutC()], progress=print)
    with pytest.raises(CpgtoolError, match="two kinds of switch are named 'aligned'"):
        export_c(LIB, tmp_path / "c", gains=GAINS, switches=[AlignedSwitch()], progress=print)
    assert not (tmp_path / "c").exists()
