/* example.c: cpgtool's exported CPG from rest at the first motion's phase-0 position,
 * played at its nominal period. Usage: example SECONDS DT
 * Prints one CSV line per step: t, y..., ydot..., yddot... (radians, no header). */
#include <stdio.h>
#include <stdlib.h>
#include <math.h>
#include "cpg.h"

int main(int argc, char **argv)
{
    cpg_t cpg;
    double y[CPG_JOINTS], ydot[CPG_JOINTS], yddot[CPG_JOINTS], seconds, dt;
    long k, steps;
    int j;
    if (argc != 3) {
        fprintf(stderr, "usage: %s SECONDS DT\n", argv[0]);
        return 2;
    }
    seconds = atof(argv[1]);
    dt = atof(argv[2]);
    if (!(seconds >= 0.0) || !(dt > 0.0)) {
        fprintf(stderr, "SECONDS must be >= 0 and DT > 0\n");
        return 2;
    }
    if (cpg_init(&cpg, 0, 0.0, 0.0) != CPG_OK) return 1;
    steps = (long)floor(seconds / dt + 0.5);
    for (k = 1; k <= steps; ++k) {
        if (cpg_step(&cpg, dt, y, ydot, yddot) != CPG_OK) {
            fprintf(stderr, "step %ld failed\n", k);
            return 1;
        }
        printf("%.17g", k * dt);
        for (j = 0; j < CPG_JOINTS; ++j) printf(",%.17g", y[j]);
        for (j = 0; j < CPG_JOINTS; ++j) printf(",%.17g", ydot[j]);
        for (j = 0; j < CPG_JOINTS; ++j) printf(",%.17g", yddot[j]);
        printf("\n");
    }
    return 0;
}
