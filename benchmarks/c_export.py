"""Exported C benchmark: ns per step (run: python benchmarks/c_export.py).

Exports the iiwa library (7 joints, 8 harmonics), compiles cpg.c with -O2 and a timing
driver, and measures one ``cpg_step`` at dt = 1 ms: on a circle, inside a 5 s blend, and
from 1e-9 rad inside a bound (where the guard refuses RK4 and takes RODAS3 substeps). The
baseline, in the same run: ``OnlineCPG.step`` from Python on the same library (the generated
C behind ctypes). Medians of 5 repeats. Both models: eq. 11 and the bounded-acceleration
variant (a_max = 1 rad/s^2 on every joint, docs/oscillator.md "Bounded acceleration").
"""

from __future__ import annotations

import platform
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

from cpgtool.core.gains import Gains
from cpgtool.engine.online import OnlineCPG
from cpgtool.export.c_export import export_c
from cpgtool.library.store import MotionLibrary

LIBRARY = Path(__file__).resolve().parents[1] / "libraries" / "iiwa.h5"

DRIVER = r"""
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include "cpg.h"
static double now(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return ts.tv_sec + 1e-9 * ts.tv_nsec;
}
int main(int argc, char **argv)
{
    cpg_t c;
    double y[CPG_JOINTS], yd[CPG_JOINTS], ydd[CPG_JOINTS], y0[CPG_JOINTS], v0[CPG_JOINTS];
    long k, n;
    int j, mode;
    double t0, sink = 0.0;
    if (argc < 3) return 2;
    mode = atoi(argv[1]);
    n = atol(argv[2]);
    cpg_init(&c, 0, 0.0, 0.0);
    if (mode == 1) cpg_switch(&c, 1, 0.0, 1e9);           /* a blend that never ends */
    if (mode == 2) {
        for (j = 0; j < CPG_JOINTS; ++j) { y0[j] = atof(argv[3 + j]); v0[j] = 0.0; }
        cpg_init_state(&c, 0, 0.0, y0, v0, 0.0);
    }
    t0 = now();
    for (k = 0; k < n; ++k) {
        cpg_step(&c, 0.001, y, yd, ydd);
        sink += y[0];
    }
    printf("%.3f %g\n", 1e9 * (now() - t0) / n, sink);
    return 0;
}
"""


def main():
    cc = shutil.which("cc")
    lib = MotionLibrary.load(LIBRARY)
    m = [lib[name] for name in lib.names]
    y_edge = m[0].evaluate([0.0])[0][0]
    y_edge[1] = lib.limits.upper[1] - 1e-9
    rows, compile_s = [], {}
    for model, gains in (
        ("eq. 11", Gains(15.0, 10.0, 25.0, 10.0, n=7)),
        ("bounded acceleration", Gains(15.0, 10.0, 25.0, 10.0, a_max=1.0, n=7)),
    ):
        with tempfile.TemporaryDirectory() as tmp:
            out = Path(tmp)
            export_c(lib, out, gains=gains, progress=lambda s: None)
            (out / "bench.c").write_text(DRIVER)
            t0 = time.perf_counter()
            subprocess.run(
                [cc, "-std=c99", "-O2", "bench.c", "cpg.c", "-lm", "-o", "bench"],
                cwd=out,
                check=True,
            )
            compile_s[model] = time.perf_counter() - t0
            for mode, label, n, extra in (
                (0, "circle", 2_000_000, []),
                (1, "inside a blend", 1_000_000, []),
                (2, "1e-9 rad inside a bound (2 s)", 2000, [repr(float(v)) for v in y_edge]),
            ):
                c_ns = np.median(
                    [
                        float(
                            subprocess.run(
                                [str(out / "bench"), str(mode), str(n), *extra],
                                capture_output=True,
                                text=True,
                                check=True,
                            ).stdout.split()[0]
                        )
                        for _ in range(5)
                    ]
                )
                py = []
                for _ in range(5):
                    cpg = OnlineCPG(lib.limits, gains, m[0], y0=y_edge if mode == 2 else None)
                    if mode == 1:
                        cpg.switch(m[1], blend=1e6)
                    steps = 2000 if mode == 2 else 20000
                    t0 = time.perf_counter()
                    for _ in range(steps):
                        cpg.step(0.001, acceleration=True)
                    py.append(1e9 * (time.perf_counter() - t0) / steps)
                rows.append((model, label, c_ns, float(np.median(py))))
    print(
        f"exported C, iiwa library (7 joints, 8 harmonics), dt = 1 ms, "
        f"{platform.processor() or platform.machine()}; cpg.c compiled in "
        + ", ".join(f"{s:.1f} s ({k})" for k, s in compile_s.items())
    )
    print("| model | step | C cpg_step (ns) | Python OnlineCPG.step (ns) | ratio |")
    print("|---|---|---|---|---|")
    for model, label, c_ns, py_ns in rows:
        print(f"| {model} | {label} | {c_ns:.0f} | {py_ns:.0f} | {py_ns / c_ns:.1f}x |")


if __name__ == "__main__":
    main()
