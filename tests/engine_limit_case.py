"""Issue 45's online case: four joints with bounds from 1.4e-3 to 1.4 rad wide, a posture
1.0e-6 rad inside a bound of q3, and a blend out of it that just broke condition (16) at the
start of the blend (sigma about 1e-3 to 1e-2), which the check's uniform grid did not see.
The numbers are the drawn case's, as the issue states them."""

from __future__ import annotations

import numpy as np

from cpgtool import Gains, JointLimits, Motion, OnlineCPG

LIMITS = JointLimits(
    [-0.11690411937702193, -0.0006209707706503396, -0.038920757070276944, -124.3168422787121],
    [0.14547707536952947, 0.0023185488062696913, 0.044154769219167826, -122.91919929446891],
    [0.725378784051311, 0.21099008814756418, 15.77223662542536, 7.388925967837269],
)
GAINS = Gains(5.154568086325197, 11.330011646744497, 86.77831987439565, 0.1, None)
M0 = Motion.fourier(
    "m0",
    219.92292978457883,
    [-0.0608485816070321, 0.0008633901950591286, -0.03892044903197989, -123.34338062148895],
    np.array(
        [
            [-0.013529143918983756, -0.01934455848773574, -0.015718193564410374],
            [-0.0005965454968402684, -3.9383305677495264e-05, -9.373425880357739e-05],
            [2.7601753485303082e-08, -1.0431355172886223e-07, -5.0814640102470975e-08],
            [-0.3337242145222258, -0.06524978620006511, -0.033325948616107125],
        ]
    ),
    np.array(
        [
            [0.02113310375971727, 0.013142637738872235, 0.004134238808289138],
            [-0.0008632559135583326, 0.0004999277774741705, 0.00033869250283794845],
            [-8.236180317051866e-08, 1.1500239465345441e-08, -8.920782638527726e-08],
            [-0.25921431395090233, -0.01819852112352731, -0.05183330034288178],
        ]
    ),
)
M1 = Motion.fourier(
    "m1",
    81.37833102946857,
    [0.027402971686878705, 0.0019443820743813933, 0.012232472790688557, -124.30914305693398],
    np.array(
        [
            [0.07096381881184476, 0.027919097336742287, 0.016431350080068186],
            [0.0, 0.0, 0.0],
            [0.03293618145787653, -0.006562937299604933, -0.00029091089208043515],
            [-0.007190608925430129, 0.0035907179145600525, 0.001034902633412642],
        ]
    ),
    np.array(
        [
            [0.051274489884364526, -0.004657305251463131, 0.00018081953636991103],
            [0.0, 0.0, 0.0],
            [-0.010488590163698517, 0.0063991883575385015, 0.0061031732467321026],
            [-0.002853958465026514, 0.0037596648583682725, 4.252780485573213e-05],
        ]
    ),
)
M2 = Motion.constant(
    "m2", [-0.11690311937702193, 0.0005480554989356876, -0.03891975707027694, -122.91920029446891]
)
DT = 0.0037955831547380157
STEPS = 90949
#: the blend out of the posture m2 into m1 at step 40832: 17.745 s broke condition (16)
LAST_SWITCH = 40832
BROKEN_BLEND = 17.745


def online_case(last_blend: float = BROKEN_BLEND) -> tuple[OnlineCPG, dict]:
    cpg = OnlineCPG(
        LIMITS,
        GAINS,
        M0,
        period=297.2807774514727,
        y0=[
            -0.04960071016674568,
            -5.700979595446294e-05,
            -0.01734058145383079,
            -123.82831096646966,
        ],
        ydot0=[-0.6197549942781073, -0.21098529821743814, -15.77223662538469, -5.97241558422587],
        harmonics=8,
    )
    switches = {
        18337: (M1, 81.37833102946857, 17.910592975940034),
        24822: (M2, None, 76.95369576858212),
        LAST_SWITCH: (M1, 81.37833102946857, last_blend),
    }
    return cpg, switches


def run_online_case(cpg: OnlineCPG, switches: dict) -> float:
    """Runs the case to its end; returns the least distance of y to its bounds and of ydot to
    its limits over every step (rad, rad/s)."""
    lower, upper = np.asarray(LIMITS.lower), np.asarray(LIMITS.upper)
    velocity = np.asarray(LIMITS.velocity)
    least = np.inf
    for k in range(STEPS):
        if k in switches:
            motion, period, blend = switches[k]
            cpg.switch(motion, period=period, blend=blend, align=False)
        y, ydot = cpg.step(DT)[:2]
        least = min(least, (y - lower).min(), (upper - y).min(), (velocity - np.abs(ydot)).min())
    return float(least)
