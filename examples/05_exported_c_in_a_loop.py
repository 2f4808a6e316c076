"""The exported C in a control loop: ``export_c`` writes the online generator of a library
as standalone C99 (no allocation, no dependency but libm), generated from the same CasADi
model. This compiles it with the machine's C compiler beside a small control loop that
switches motion at 5 s, runs it, and checks it against the Python ``OnlineCPG`` stepped alike.

    python examples/05_exported_c_in_a_loop.py [FOLDER]
"""

import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from cpgtool import Gains, OnlineCPG
from cpgtool.export.c_export import export_c
from cpgtool.library.store import MotionLibrary

folder = Path(sys.argv[1] if len(sys.argv) > 1 else tempfile.mkdtemp(prefix="cpgtool-c-"))
library = MotionLibrary.load(Path(__file__).parents[1] / "libraries" / "iiwa.h5")
gains = Gains(B=15, K=10, D=25, gamma=10)
export_c(library, folder, gains=gains, progress=lambda m: None)  # cpg.h, cpg.c, README.md

(folder / "loop.c").write_text(r"""
#include <stdio.h>
#include "cpg.h"
int main(void) {
    cpg_t cpg;
    double y[CPG_JOINTS], ydot[CPG_JOINTS], yddot[CPG_JOINTS];
    int circle = cpg_motion_index("horizontal_circle"), other = cpg_motion_index("vertical_circle");
    if (cpg_init(&cpg, circle, 10.0, 0.0) != CPG_OK) return 1;
    for (long k = 1; k <= 10000; ++k) {                      /* 10 s at 1 kHz */
        if (k == 5001 && cpg_switch(&cpg, other, 7.0, 5.0) != CPG_OK) return 1;
        if (cpg_step(&cpg, 0.001, y, ydot, yddot) != CPG_OK) return 1;
        if (k % 1000 != 0) continue;
        for (int j = 0; j < CPG_JOINTS; ++j) printf("%.17g ", y[j]);
        printf("\n");
    }
    return 0;
}
""")
cc = shutil.which("cc") or shutil.which("gcc")
if cc is None:
    sys.exit("no C compiler on this machine")
subprocess.run(
    [cc, "-std=c99", "-O2", "loop.c", "cpg.c", "-lm", "-o", "loop"], cwd=folder, check=True
)
c_rows = np.loadtxt(
    subprocess.run(
        ["./loop"], cwd=folder, capture_output=True, text=True, check=True
    ).stdout.splitlines()
)

circle, other = library["horizontal_circle"], library["vertical_circle"]
q0 = circle.evaluate([0.0])[0][0]
cpg = OnlineCPG(library.limits, gains, circle, period=10.0, y0=q0)
py_rows = []
for k in range(1, 10_001):
    if k == 5001:
        cpg.switch(other, period=7.0, blend=5.0)
    y = cpg.step(0.001)[0]
    if k % 1000 == 0:
        py_rows.append(y)
print(f"C and Python agree to {np.abs(c_rows - np.array(py_rows)).max():.1e} rad over 10 s")
