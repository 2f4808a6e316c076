/* A whole segment of the oscillator in one call: the Dormand-Prince 5(4) pair (Dormand and
 * Prince 1980; first same as last) with its fourth-order continuous extension (Hairer,
 * Norsett and Wanner, "Solving ODEs I", dopri5), on the generated right-hand side
 * DOPRI_RHS (x, p) -> xdot, compiled with it (cpgtool/engine/adaptive_run.py).
 *
 * The run stops, and says so, where an explicit method should not go on: a step shorter than
 * h_min (the oscillator is stiff there: next to a bound, or a gain too high for the speed),
 * or more than max_steps steps. The caller takes over there with the guarded stepper (RK4,
 * else L-stable RODAS3 substeps) and calls again after it. A step is accepted only when its
 * error estimate is within the tolerance and its state is finite (a NaN never compares <=);
 * every accepted state has |s1|, |s2| <= DOPRI_STATE_LIMIT, as every other engine's. */

#include <math.h>
#include <string.h>

#ifndef casadi_int
#define casadi_int long long int
#endif

int DOPRI_RHS(const double **arg, double **res, casadi_int *iw, double *w, int mem);

enum { DOPRI_DONE = 0, DOPRI_STIFF = 1, DOPRI_MAX_STEPS = 2, DOPRI_RHS_FAILED = 3 };

/* counts[0] accepted steps, [1] rejected steps, [2] right-hand side evaluations */
static int rhs_at(const double *x, const double *p, double *xdot, casadi_int *iw, double *w,
                  long *counts)
{
    const double *arg[2];
    double *res[1];
    arg[0] = x;
    arg[1] = p;
    res[0] = xdot;
    counts[2] += 1;
    return DOPRI_RHS(arg, res, iw, w, 0);
}

/* Integrates x (nx, with its first 2 n entries s1 and s2) from t0 through the output times
 * times[0 .. nt-1] (> t0, increasing), writing the state at each into out (nt x nx, row by
 * row). h_io: the first step to try (<= 0: one is chosen), on return the next step. On return
 * x is the state at *t_reached and *written outputs are in out. */
int DOPRI_RUN(int nx, int n, const double *p, double t0, double *x, int nt, const double *times,
              double *out, double rtol, double atol, double h_min, long max_steps,
              double *h_io, double *t_reached, int *written, long *counts, casadi_int *iw,
              double *w)
{
    static const double c2 = 1.0 / 5, c3 = 3.0 / 10, c4 = 4.0 / 5, c5 = 8.0 / 9;
    static const double a21 = 1.0 / 5;
    static const double a31 = 3.0 / 40, a32 = 9.0 / 40;
    static const double a41 = 44.0 / 45, a42 = -56.0 / 15, a43 = 32.0 / 9;
    static const double a51 = 19372.0 / 6561, a52 = -25360.0 / 2187, a53 = 64448.0 / 6561,
                        a54 = -212.0 / 729;
    static const double a61 = 9017.0 / 3168, a62 = -355.0 / 33, a63 = 46732.0 / 5247,
                        a64 = 49.0 / 176, a65 = -5103.0 / 18656;
    static const double a71 = 35.0 / 384, a73 = 500.0 / 1113, a74 = 125.0 / 192,
                        a75 = -2187.0 / 6784, a76 = 11.0 / 84;
    static const double e1 = 71.0 / 57600, e3 = -71.0 / 16695, e4 = 71.0 / 1920,
                        e5 = -17253.0 / 339200, e6 = 22.0 / 525, e7 = -1.0 / 40;
    static const double d1 = -12715105075.0 / 11282082432.0, d3 = 87487479700.0 / 32700410799.0,
                        d4 = -10690763975.0 / 1880347072.0, d5 = 701980252875.0 / 199316789632.0,
                        d6 = -1453857185.0 / 822651844.0, d7 = 69997945.0 / 29380423.0;
    double k1[nx], k2[nx], k3[nx], k4[nx], k5[nx], k6[nx], k7[nx], y[nx], xn[nx];
    double t = t0, h = *h_io, err, fac, theta, ydiff, bspl;
    double t_end = times[nt - 1];
    long steps = 0;
    int i, j = 0, last, first_reject = 1;
    *written = 0;
    *t_reached = t0;
    if (rhs_at(x, p, k1, iw, w, counts)) return DOPRI_RHS_FAILED;
    if (!(h > 0)) {
        /* the first step as Hairer's dopri5 guesses it (from the sizes of x, f and an
         * estimate of f'), at least h_min: the error control takes it from there */
        double d0 = 0, d1 = 0, d2 = 0, sc, h0, h1;
        for (i = 0; i < nx; ++i) {
            sc = atol + rtol * fabs(x[i]);
            d0 += (x[i] / sc) * (x[i] / sc);
            d1 += (k1[i] / sc) * (k1[i] / sc);
        }
        d0 = sqrt(d0 / nx);
        d1 = sqrt(d1 / nx);
        h0 = (d0 < 1e-5 || d1 < 1e-5) ? 1e-6 : 0.01 * d0 / d1;
        if (h0 > t_end - t0) h0 = t_end - t0;
        for (i = 0; i < nx; ++i) y[i] = x[i] + h0 * k1[i];
        if (rhs_at(y, p, k2, iw, w, counts)) return DOPRI_RHS_FAILED;
        for (i = 0; i < nx; ++i) {
            sc = atol + rtol * fabs(x[i]);
            d2 += ((k2[i] - k1[i]) / sc) * ((k2[i] - k1[i]) / sc);
        }
        d2 = sqrt(d2 / nx) / h0;
        h1 = (fmax(d1, d2) <= 1e-15) ? fmax(1e-6, h0 * 1e-3) : pow(0.01 / fmax(d1, d2), 0.2);
        h = fmin(100 * h0, h1);
        if (!(h >= h_min)) h = h_min; /* also for a NaN */
    }
    while (j < nt) {
        if (steps >= max_steps) {
            *h_io = h;
            return DOPRI_MAX_STEPS;
        }
        if (h < h_min) {
            *h_io = h_min;
            return DOPRI_STIFF;
        }
        last = t + h >= t_end;
        if (last) h = t_end - t;
        for (i = 0; i < nx; ++i) y[i] = x[i] + h * a21 * k1[i];
        if (rhs_at(y, p, k2, iw, w, counts)) return DOPRI_RHS_FAILED;
        for (i = 0; i < nx; ++i) y[i] = x[i] + h * (a31 * k1[i] + a32 * k2[i]);
        if (rhs_at(y, p, k3, iw, w, counts)) return DOPRI_RHS_FAILED;
        for (i = 0; i < nx; ++i) y[i] = x[i] + h * (a41 * k1[i] + a42 * k2[i] + a43 * k3[i]);
        if (rhs_at(y, p, k4, iw, w, counts)) return DOPRI_RHS_FAILED;
        for (i = 0; i < nx; ++i)
            y[i] = x[i] + h * (a51 * k1[i] + a52 * k2[i] + a53 * k3[i] + a54 * k4[i]);
        if (rhs_at(y, p, k5, iw, w, counts)) return DOPRI_RHS_FAILED;
        for (i = 0; i < nx; ++i)
            y[i] = x[i] + h * (a61 * k1[i] + a62 * k2[i] + a63 * k3[i] + a64 * k4[i] +
                               a65 * k5[i]);
        if (rhs_at(y, p, k6, iw, w, counts)) return DOPRI_RHS_FAILED;
        for (i = 0; i < nx; ++i)
            xn[i] = x[i] + h * (a71 * k1[i] + a73 * k3[i] + a74 * k4[i] + a75 * k5[i] +
                                a76 * k6[i]);
        for (i = 0; i < 2 * n; ++i) {
            if (xn[i] > DOPRI_STATE_LIMIT) xn[i] = DOPRI_STATE_LIMIT;
            if (xn[i] < -DOPRI_STATE_LIMIT) xn[i] = -DOPRI_STATE_LIMIT;
        }
        if (rhs_at(xn, p, k7, iw, w, counts)) return DOPRI_RHS_FAILED;
        err = 0;
        for (i = 0; i < nx; ++i) {
            double e = h * (e1 * k1[i] + e3 * k3[i] + e4 * k4[i] + e5 * k5[i] + e6 * k6[i] +
                            e7 * k7[i]);
            double sc = atol + rtol * fmax(fabs(x[i]), fabs(xn[i]));
            double r = fabs(e) / sc;
            if (!(r <= err)) err = r; /* a NaN makes err NaN: rejected below */
            if (!(xn[i] - xn[i] == 0)) err = INFINITY;
        }
        if (!(err <= 1.0)) {
            counts[1] += 1;
            fac = (err < INFINITY) ? 0.9 * pow(err, -0.2) : 0.1;
            h *= first_reject ? fmax(0.2, fac) : fmax(0.1, fac);
            first_reject = 0;
            continue;
        }
        first_reject = 1;
        /* the outputs inside (t, t + h]: the continuous extension at theta */
        while (j < nt && times[j] <= t + h) {
            theta = (times[j] - t) / h;
            for (i = 0; i < nx; ++i) {
                double r5 = h * (d1 * k1[i] + d3 * k3[i] + d4 * k4[i] + d5 * k5[i] +
                                 d6 * k6[i] + d7 * k7[i]);
                ydiff = xn[i] - x[i];
                bspl = h * k1[i] - ydiff;
                out[(long)j * nx + i] =
                    x[i] + theta * (ydiff + (1 - theta) *
                                                (bspl + theta * (ydiff - h * k7[i] - bspl +
                                                                 (1 - theta) * r5)));
            }
            if (last && j == nt - 1) memcpy(out + (long)j * nx, xn, sizeof(double) * nx);
            for (i = 0; i < 2 * n; ++i) {
                double *o = out + (long)j * nx + i;
                if (*o > DOPRI_STATE_LIMIT) *o = DOPRI_STATE_LIMIT;
                if (*o < -DOPRI_STATE_LIMIT) *o = -DOPRI_STATE_LIMIT;
            }
            ++j;
        }
        t = last ? t_end : t + h;
        memcpy(x, xn, sizeof(double) * nx);
        memcpy(k1, k7, sizeof(double) * nx);
        counts[0] += 1;
        ++steps;
        *t_reached = t;
        *written = j;
        fac = (err > 0) ? 0.9 * pow(err, -0.2) : 5.0;
        h *= fmin(5.0, fmax(0.2, fac));
        if (last) break;
    }
    *h_io = h;
    return DOPRI_DONE;
}
