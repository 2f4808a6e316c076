
/* ---- stepping and switching (cpgtool.engine.online.OnlineCPG in C) ---- */
#define CPG_PI 3.14159265358979323846

typedef int (*cpg_fn)(const double **, double **, long long int *, double *, int);

static double cpg_w[CPG_W_SIZE];
static long long int cpg_iw[CPG_IW_SIZE];

static int cpg_call(cpg_fn f, const double **arg, double **res)
{
    return f(arg, res, cpg_iw, cpg_w, 0);
}

int cpg_motion_count(void) { return CPG_MOTIONS; }

const char *cpg_motion_name(int motion)
{
    return (motion >= 0 && motion < CPG_MOTIONS) ? cpg_names[motion] : NULL;
}

int cpg_motion_index(const char *name)
{
    int i;
    for (i = 0; i < CPG_MOTIONS; ++i)
        if (strcmp(name, cpg_names[i]) == 0) return i;
    return -1;
}

double cpg_nominal_period(int motion)
{
    return (motion >= 0 && motion < CPG_MOTIONS) ? cpg_periods[motion] : 0.0;
}

static double cpg_played_period(int motion, double period)
{
    if (cpg_periods[motion] == 0.0) return 0.0;             /* a posture */
    return period > 0.0 ? period : cpg_periods[motion];
}

static double cpg_omega(double period) { return period > 0.0 ? 2.0 * CPG_PI / period : 0.0; }

/* the motion's series, its rate and tempo into p at the offsets of a (plain) layout */
static void cpg_pack(double *p, int a0, int a, int b, int motion)
{
    const int nh = CPG_JOINTS * CPG_HARMONICS;
    memcpy(p + a0, cpg_a0 + motion * CPG_JOINTS, sizeof(double) * CPG_JOINTS);
    if (nh > 0) {
        memcpy(p + a, cpg_a + motion * nh, sizeof(double) * nh);
        memcpy(p + b, cpg_b + motion * nh, sizeof(double) * nh);
    }
}

static void cpg_rhs(cpg_fn f, const double *x, const double *p, double *xdot)
{
    const double *arg[2];
    double *res[1];
    arg[0] = x; arg[1] = p; res[0] = xdot;
    cpg_call(f, arg, res);
}

/* one guarded interval of length dt from z = (x, rhs(x)): RK4, else RODAS3 substeps */
static int cpg_advance(cpg_t *c, int blended, double dt, double *y, double *ydot)
{
    const int nx = blended ? CPG_NXB : CPG_NX;
    double *z = blended ? c->zb : c->z;
    const double *p = blended ? c->pb : c->p;
    cpg_fn step = blended ? cpg_blend_step : cpg_plain_step;
    cpg_fn rodas3 = blended ? cpg_blend_rodas3 : cpg_plain_rodas3;
    cpg_fn rhs = blended ? cpg_blend_rhs : cpg_plain_rhs;
    double z_next[2 * CPG_NXB], x[CPG_NXB], x_next[CPG_NXB], err, h, done;
    const double *arg[3];
    double *res[4];
    int attempts = 0, last;
    arg[0] = z; arg[1] = p; arg[2] = &dt;
    res[0] = z_next; res[1] = y; res[2] = ydot; res[3] = &err;
    cpg_call(step, arg, res);
    if (err <= 1.0) {                       /* false for NaN too */
        memcpy(z, z_next, sizeof(double) * 2 * nx);
        return CPG_OK;
    }
    c->rk4_rejected += 1;
    memcpy(x, z, sizeof(double) * nx);
    done = 0.0;
    h = blended ? c->hb : c->h;
    h = h < dt ? h : dt;
    for (;;) {
        last = h >= (dt - done) * (1.0 - 1e-12);
        if (last) h = dt - done;
        arg[0] = x; arg[2] = &h;
        res[0] = x_next;
        cpg_call(rodas3, arg, res);
        if (++attempts > CPG_MAX_SUBSTEPS) return CPG_NO_STEP;
        if (err <= 1.0) {
            memcpy(x, x_next, sizeof(double) * nx);
            c->substeps += 1;
            if (blended) c->hb = h; else c->h = h;
            if (last) break;
            done += h;
            h *= fmin(5.0, 0.9 / cbrt(fmax(err, 1e-10)));
        } else {
            h *= fmax(0.1, 0.9 / cbrt(err));
            if (!(h >= dt * CPG_SMALLEST_SUBSTEP)) return CPG_NO_STEP;
        }
    }
    memcpy(z, x, sizeof(double) * nx);
    cpg_rhs(rhs, z, p, z + nx);
    return CPG_OK;
}

static void cpg_outputs(cpg_fn out, const double *x, const double *p, double *y, double *ydot)
{
    const double *arg[2];
    double *res[2];
    arg[0] = x; arg[1] = p; res[0] = y; res[1] = ydot;
    cpg_call(out, arg, res);
}

static void cpg_finish_blend(cpg_t *c)
{
    memcpy(c->z, c->zb, sizeof(double) * CPG_NX);          /* s1, s2, phi */
    cpg_rhs(cpg_plain_rhs, c->z, c->p, c->z + CPG_NX);
    c->in_blend = 0;
}

/* (s1, s2) of a robot state (y, ydot) into z: s1 = atanh((y - centre) / dy), s2 =
 * atanh((ydot - middle) / half) in the speed frame at y (0 and dv; the bounded-acceleration
 * model's braking envelope); CPG_OUTSIDE (z untouched) where there is no preimage. */
static int cpg_robot_state(const double *y, const double *ydot, const double *p, double *z)
{
    double middle[CPG_JOINTS], half[CPG_JOINTS], r[CPG_JOINTS], rv[CPG_JOINTS];
    const double *arg[2];
    double *res[2];
    int j;
    for (j = 0; j < CPG_JOINTS; ++j) {
        r[j] = (y[j] - cpg_center[j]) / cpg_half_range[j];
        if (!(fabs(r[j]) < 1.0) || !isfinite(ydot[j])) return CPG_OUTSIDE;
    }
    arg[0] = y; arg[1] = p; res[0] = middle; res[1] = half;
    cpg_call(cpg_speed_frame, arg, res);
    for (j = 0; j < CPG_JOINTS; ++j) {
        rv[j] = (ydot[j] - middle[j]) / half[j];
        if (!(fabs(rv[j]) < 1.0)) return CPG_OUTSIDE;
    }
    for (j = 0; j < CPG_JOINTS; ++j) {
        z[j] = atanh(r[j]);
        z[CPG_JOINTS + j] = atanh(rv[j]);
    }
    return CPG_OK;
}

static int cpg_start(cpg_t *c, int motion, double period, const double *y,
                     const double *ydot, double phi)
{
    memset(c, 0, sizeof(*c));
    c->h = c->hb = INFINITY;
    memcpy(c->p, cpg_p_template, sizeof(cpg_p_template));
    memcpy(c->pb, cpg_pb_template, sizeof(cpg_pb_template));
    if (cpg_robot_state(y, ydot, c->p, c->z) != CPG_OK) return CPG_OUTSIDE;
    c->z[2 * CPG_JOINTS] = phi;
    c->motion = motion;
    return cpg_switch(c, motion, period, 0.0);
}

int cpg_init_state(cpg_t *cpg, int motion, double period, const double *y,
                   const double *ydot, double phi)
{
    if (!cpg || motion < 0 || motion >= CPG_MOTIONS || !isfinite(phi)) return CPG_BAD_ARGUMENT;
    return cpg_start(cpg, motion, period, y, ydot, phi);
}

int cpg_init(cpg_t *cpg, int motion, double period, double phi0)
{
    double y[CPG_JOINTS], ydot[CPG_JOINTS];
    double w;
    int j, k;
    if (!cpg || motion < 0 || motion >= CPG_MOTIONS || !isfinite(phi0)) return CPG_BAD_ARGUMENT;
    w = cpg_omega(cpg_played_period(motion, period));
    for (j = 0; j < CPG_JOINTS; ++j) {
        y[j] = cpg_a0[motion * CPG_JOINTS + j];
        ydot[j] = 0.0;
        for (k = 0; k < CPG_HARMONICS && w > 0.0; ++k) {
            const int i = motion * CPG_JOINTS * CPG_HARMONICS + k * CPG_JOINTS + j;
            y[j] += cpg_a[i] * cos((k + 1) * w * phi0) + cpg_b[i] * sin((k + 1) * w * phi0);
        }
    }
    return cpg_start(cpg, motion, period, y, ydot, phi0);
}

/* the least-V3 phase (s, in [0, period)) to enter the motion of p from the state z:
 * cpgtool.engine.switches.lowest_lyapunov_phase */
static double cpg_lowest_lyapunov_phase(const double *z, const double *p, double period)
{
    double x[CPG_NX], v[CPG_ALIGNMENT_PHASES], lo, mid, hi, curv, shift, phase;
    const double *arg[2];
    double *res[1];
    int k, best = 0;
    memcpy(x, z, sizeof(double) * CPG_NX);
    arg[0] = x; arg[1] = p;
    for (k = 0; k < CPG_ALIGNMENT_PHASES; ++k) {
        x[CPG_NX - 1] = k * period / CPG_ALIGNMENT_PHASES;
        res[0] = v + k;
        cpg_call(cpg_plain_lyapunov, arg, res);
        if (v[k] < v[best]) best = k;
    }
    lo = v[(best + CPG_ALIGNMENT_PHASES - 1) % CPG_ALIGNMENT_PHASES];
    mid = v[best];
    hi = v[(best + 1) % CPG_ALIGNMENT_PHASES];
    curv = lo - 2 * mid + hi;
    shift = curv > 0 ? 0.5 * (lo - hi) / curv : 0.0;
    shift = shift < -1.0 ? -1.0 : (shift > 1.0 ? 1.0 : shift);
    phase = fmod(best * period / CPG_ALIGNMENT_PHASES + shift * period / CPG_ALIGNMENT_PHASES,
                 period);
    return phase < 0.0 ? phase + period : phase;
}

/* ---- the kinds of switch (cpgtool.engine.switches: each kind's C entry) ---- */
@{switch_entries}
typedef int (*cpg_entry_fn)(cpg_t *, int, double, double);
static const cpg_entry_fn cpg_entries[CPG_SWITCH_KINDS] = {@{switch_table}};

int cpg_switch_as(cpg_t *c, int kind, int motion, double period, double blend)
{
    double played, kept[CPG_NP];
    int status;
    if (!c || kind < 0 || kind >= CPG_SWITCH_KINDS || motion < 0 || motion >= CPG_MOTIONS
        || !(blend >= 0.0) || !isfinite(blend) || !isfinite(period))
        return CPG_BAD_ARGUMENT;
    played = cpg_played_period(motion, period);
    if (c->in_blend) cpg_finish_blend(c);
    memcpy(kept, c->p, sizeof kept);
    cpg_pack(c->p, CPG_P_A0, CPG_P_A, CPG_P_B, motion);
    c->p[CPG_P_W] = cpg_omega(played);
    status = cpg_entries[kind](c, motion, played, blend);
    if (status != CPG_OK) {  /* an entry refuses before it changes the state */
        memcpy(c->p, kept, sizeof kept);
        return status;
    }
    cpg_rhs(cpg_plain_rhs, c->z, c->p, c->z + CPG_NX);
    c->motion = motion;
    c->period = played;
    return status;
}

double cpg_phase_to_entry(const cpg_t *c, int transition)
{
    double s0, P, phi;
    if (!c || transition < 0 || transition >= CPG_MOTIONS
        || !(cpg_transition_window[transition] > 0.0) || c->in_blend || !(c->period > 0.0))
        return -1.0;
    s0 = cpg_transition_source_phase[transition];
    P = c->period;
    phi = c->z[CPG_NX - 1];
    return s0 + P * ceil((phi - s0) / P - 1e-9) - phi;
}

double cpg_transition_window_of(int transition)
{
    return transition >= 0 && transition < CPG_MOTIONS ? cpg_transition_window[transition] : 0.0;
}

int cpg_switch(cpg_t *c, int motion, double period, double blend)
{
    return cpg_switch_as(c, blend > 0.0 ? CPG_SWITCH_BLENDED : CPG_SWITCH_INSTANT, motion,
                         period, blend);
}

/* yddot of the live state z (its rate kept beside it): dv sech^2(s2) s2dot, or the
 * bounded-acceleration model's own (saturated) output. */
static void cpg_acceleration(const double *z, int nx, const double *p, double *yddot)
{
#if CPG_ACCEL
    const double *arg[2];
    double *res[1];
    (void)cpg_velocity;  /* the model holds the limits in p */
    arg[0] = z; arg[1] = p; res[0] = yddot;
    cpg_call(nx == CPG_NX ? cpg_plain_acc : cpg_blend_acc, arg, res);
#else
    int j;
    (void)p;
    for (j = 0; j < CPG_JOINTS; ++j) {
        const double th = tanh(z[CPG_JOINTS + j]);
        yddot[j] = cpg_velocity[j] * (1.0 - th * th) * z[nx + CPG_JOINTS + j];
    }
#endif
}

int cpg_step(cpg_t *c, double dt, double *y, double *ydot, double *yddot)
{
    const double *zk, *pk;
    int nx = CPG_NX, status = CPG_OK;
    if (!c || !(dt > 0.0) || !isfinite(dt)) return CPG_BAD_ARGUMENT;
    zk = c->z;
    pk = c->p;
    if (!c->in_blend) {
        status = cpg_advance(c, 0, dt, y, ydot);
    } else {
        const double left = c->blend_end - c->t;
        if (dt < left * (1.0 - 1e-12)) {
            status = cpg_advance(c, 1, dt, y, ydot);
            zk = c->zb;
            pk = c->pb;
            nx = CPG_NXB;
        } else {
            const double rest = dt - (left > 0.0 ? left : 0.0);
            if (left > 0.0) status = cpg_advance(c, 1, left, y, ydot);
            if (status != CPG_OK) return status;
            cpg_finish_blend(c);
            if (rest > dt * 1e-12) status = cpg_advance(c, 0, rest, y, ydot);
            else cpg_outputs(cpg_plain_out, c->z, c->p, y, ydot);
        }
    }
    if (status != CPG_OK) return status;
    c->t += dt;
    if (yddot) cpg_acceleration(zk, nx, pk, yddot);
    return CPG_OK;
}

/* The state of the running model: the blend's while one runs. */
static double *cpg_live(cpg_t *c, int *nx, const double **p, cpg_fn *rhs)
{
    *nx = c->in_blend ? CPG_NXB : CPG_NX;
    *p = c->in_blend ? c->pb : c->p;
    *rhs = c->in_blend ? cpg_blend_rhs : cpg_plain_rhs;
    return c->in_blend ? c->zb : c->z;
}

int cpg_shift_phase(cpg_t *c, double delta)
{
    int nx;
    const double *p;
    cpg_fn rhs;
    double *z;
    if (!c || !isfinite(delta)) return CPG_BAD_ARGUMENT;
    z = cpg_live(c, &nx, &p, &rhs);
    z[2 * CPG_JOINTS] += delta;
    cpg_rhs(rhs, z, p, z + nx);
    return CPG_OK;
}

int cpg_phase_reset(cpg_t *c, double event_phase, double gain, double period, double *shift)
{
    int nx;
    const double *p;
    cpg_fn rhs;
    double gap;
    if (!c || !isfinite(event_phase) || !(gain > 0.0 && gain <= 1.0)) return CPG_BAD_ARGUMENT;
    if (!(period > 0.0)) period = c->period;
    if (!(period > 0.0) || !isfinite(period)) return CPG_BAD_ARGUMENT;
    gap = event_phase - cpg_live(c, &nx, &p, &rhs)[2 * CPG_JOINTS];
    gap -= period * nearbyint(gap / period);
    if (shift) *shift = gain * gap;
    return cpg_shift_phase(c, gain * gap);
}

int cpg_nearest_phase(cpg_t *c, int joint, double position, double rate, double window,
                      double *phase)
{
    const long n = CPG_NEAREST_PHASE_SAMPLES;
    const double *p;
    cpg_fn rhs;
    int nx, k;
    long half, centre, i, best_i = 0;
    double P, w, h, phi, sy = 0.0, sv = 0.0, best = INFINITY;
    if (!c || !phase || joint < 0 || joint >= CPG_JOINTS || !isfinite(position) ||
        !isfinite(rate) || !(window >= 0.0) || !isfinite(window))
        return CPG_BAD_ARGUMENT;
    P = c->period;
    if (!(P > 0.0) || !isfinite(P)) return CPG_BAD_ARGUMENT;
    w = cpg_omega(P);
    for (k = 0; k < CPG_HARMONICS; ++k) {
        const int at = c->motion * CPG_JOINTS * CPG_HARMONICS + k * CPG_JOINTS + joint;
        const double power = 0.5 * (cpg_a[at] * cpg_a[at] + cpg_b[at] * cpg_b[at]);
        const double kw = (k + 1) * w;
        sy += power;
        sv += kw * kw * power;
    }
    sy = sqrt(sy) > 1e-9 ? sqrt(sy) : 1e-9;
    sv = sqrt(sv) > 1e-9 ? sqrt(sv) : 1e-9;
    h = P / (double)n;
    phi = cpg_live(c, &nx, &p, &rhs)[2 * CPG_JOINTS];
    half = (long)(window / h);
    centre = (long)nearbyint(phi / h);
    for (i = centre - half; i <= centre + half; ++i) {
        const double t = (double)(((i % n) + n) % n) * h;
        double f = cpg_a0[c->motion * CPG_JOINTS + joint], fd = 0.0, cost;
        for (k = 0; k < CPG_HARMONICS; ++k) {
            const int at = c->motion * CPG_JOINTS * CPG_HARMONICS + k * CPG_JOINTS + joint;
            const double kw = (k + 1) * w;
            f += cpg_a[at] * cos(kw * t) + cpg_b[at] * sin(kw * t);
            fd += kw * (cpg_b[at] * cos(kw * t) - cpg_a[at] * sin(kw * t));
        }
        cost = (f - position) / sy * ((f - position) / sy) + (fd - rate) / sv * ((fd - rate) / sv);
        if (cost < best) { best = cost; best_i = i; }
    }
    *phase = (double)best_i * h;
    return CPG_OK;
}

int cpg_resync(cpg_t *c, const double *y, const double *ydot)
{
    int nx;
    const double *p;
    cpg_fn rhs;
    double *z;
    if (!c || !y || !ydot) return CPG_BAD_ARGUMENT;
    z = cpg_live(c, &nx, &p, &rhs);
    if (cpg_robot_state(y, ydot, c->p, z) != CPG_OK) return CPG_OUTSIDE;
    cpg_rhs(rhs, z, p, z + nx);
    return CPG_OK;
}
