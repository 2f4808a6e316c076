/* The closed loop's steps without Python between them: what cpgtool.plant.rollout.run_plant
 * does per control step, for a controller whose tick is one generated CasADi function.
 *
 * Compiled into one library with the generated tick (the symbol NATIVE_TICK, defined before
 * this text) by cpgtool.plant.native_rollout. MuJoCo's mj_step and mj_rnePostConstraint come
 * in as function pointers (the library the Python bindings loaded), so this unit needs
 * MuJoCo's headers, for mjModel and mjData, and no link against it.
 *
 * Per step j of a block (j counts from the rollout's first step):
 *   the sample (qpos, qvel, the feet's forces of the step before) enters the delay line;
 *   the controller reads the sample `delay` steps old, plus the step's noise on the actuated
 *   joints' angles and rates (drawn beforehand in NumPy, in the order Sensors draws it);
 *   the tick (with the run's parameters) writes the actuator commands into d->ctrl and the
 *   next controller state;
 *   the push's force acts on the push body along x; mj_step; the applied actuator forces
 *   and, for feet, each foot's ground force x, z and centre of pressure x are recorded, and
 *   the number of contacts with the deepest one's distance (the failure checks read them);
 *   MuJoCo's warnings of a non-finite state or command end the block with a failure code.
 */
#include <math.h>
#include <string.h>

#include <mujoco/mujoco.h>

int NATIVE_TICK(const double** arg, double** res, long long* iw, double* w, int mem);

typedef void (*mj_function)(const mjModel*, mjData*);

/* failure codes, in the order rollout.py names them */
enum {
  NATIVE_OK = 0,
  BAD_QACC = 1,
  BAD_QVEL = 2,
  BAD_QPOS = 3,
  BAD_CTRL = 4,
  TICK_FAILED = 5,
  WATCHED = 6 /* a failure check may have failed at the last step: Python's checks say */
};

/* what the failure checks watch (cpgtool.plant.rollout's FailureCheck.watch): coordinates of
 * qpos kept inside per-step bounds, the deepest contact, the steps without one */
typedef struct {
  long n;               /* watched coordinates */
  const int* index;     /* their qpos addresses */
  const double* lower;  /* (steps, n) */
  const double* upper;  /* (steps, n) */
  double depth;         /* the deepest contact allowed (INFINITY: not watched) */
  long flight;          /* the most steps without a contact (-1: not watched) */
  long* airborne;       /* the steps without a contact so far */
} Watch;

/* near enough to a check's threshold that its own arithmetic must decide */
#define WATCH_SLACK 1e-9

static void foot_forces(const mjData* d, long nfeet, const int* foot_body, const int* foot_root,
                        double* out) {
  for (long i = 0; i < nfeet; i++) {
    const mjtNum* W = d->cfrc_ext + 6 * foot_body[i];
    const mjtNum* P = d->subtree_com + 3 * foot_root[i];
    double fx = W[3], fz = W[5];
    out[3 * i] = fx;
    out[3 * i + 1] = fz;
    out[3 * i + 2] = fz > 1e-9 ? P[0] - (W[1] + P[2] * fx) / fz : NAN;
  }
}

long NATIVE_RUN(const mjModel* m, mjData* d, mj_function step, mj_function post, long first,
                long count, const double* table, long width, const double* parameters,
                double* state, double* state_next,
                long nstate, double* line, long delay, const double* noise_q,
                const double* noise_v, const int* qidx, const int* vidx, long na,
                const double* push, int push_body, long nfeet, const int* foot_body,
                const int* foot_root, double* feet_now, double* Q, double* V, double* U,
                double* F, double* FT, double* CT, const Watch* watch, long long* iw,
                double* w, int* failure) {
  const long nq = m->nq, nv = m->nv, nu = m->nu, sample = nq + nv + 3 * nfeet;
  double* seen = line + (delay + 1) * sample; /* scratch after the line */
  *failure = NATIVE_OK;
  for (long j = first; j < first + count; j++) {
    double* now = line + (j % (delay + 1)) * sample;
    memcpy(now, d->qpos, nq * sizeof(double));
    memcpy(now + nq, d->qvel, nv * sizeof(double));
    memcpy(now + nq + nv, feet_now, 3 * nfeet * sizeof(double));
    memcpy(seen, line + ((j + 1) % (delay + 1)) * sample, sample * sizeof(double));
    if (noise_q)
      for (long i = 0; i < na; i++) seen[qidx[i]] += noise_q[j * na + i];
    if (noise_v)
      for (long i = 0; i < na; i++) seen[nq + vidx[i]] += noise_v[j * na + i];
    memcpy(Q + j * nq, d->qpos, nq * sizeof(double));
    memcpy(V + j * nv, d->qvel, nv * sizeof(double));
    const double* arg[6] = {seen,  seen + nq, seen + nq + nv, table + j * width,
                            parameters, state};
    double* res[2] = {d->ctrl, state_next};
    if (NATIVE_TICK(arg, res, iw, w, 0)) {
      *failure = TICK_FAILED;
      return j - first;
    }
    memcpy(state, state_next, nstate * sizeof(double));
    memcpy(U + j * nu, d->ctrl, nu * sizeof(double));
    if (push) d->xfrc_applied[6 * push_body] = push[j];
    step(m, d);
    memcpy(F + j * nu, d->actuator_force, nu * sizeof(double));
    if (nfeet) {
      post(m, d);
      foot_forces(d, nfeet, foot_body, foot_root, FT + j * 3 * nfeet);
      memcpy(feet_now, FT + j * 3 * nfeet, 3 * nfeet * sizeof(double));
    }
    double deepest = INFINITY;
    for (int c = 0; c < d->ncon; c++)
      if (d->contact[c].dist < deepest) deepest = d->contact[c].dist;
    CT[2 * j] = d->ncon;
    CT[2 * j + 1] = deepest;
    int watched = 0;
    for (long i = 0; i < watch->n; i++) {
      double q = d->qpos[watch->index[i]];
      if (!(q >= watch->lower[j * watch->n + i] + WATCH_SLACK &&
            q <= watch->upper[j * watch->n + i] - WATCH_SLACK))
        watched = 1;
    }
    if (d->ncon == 0) {
      *watch->airborne += 1;
      if (watch->flight >= 0 && *watch->airborne > watch->flight) watched = 1;
    } else {
      *watch->airborne = 0;
      if (deepest < -watch->depth + WATCH_SLACK) watched = 1;
    }
    if (d->warning[mjWARN_BADQACC].number) *failure = BAD_QACC;
    else if (d->warning[mjWARN_BADQVEL].number) *failure = BAD_QVEL;
    else if (d->warning[mjWARN_BADQPOS].number) *failure = BAD_QPOS;
    else if (d->warning[mjWARN_BADCTRL].number) *failure = BAD_CTRL;
    if (!*failure && watched) *failure = WATCHED;
    if (*failure) return j + 1 - first;
  }
  return count;
}
