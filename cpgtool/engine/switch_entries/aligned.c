/* The aligned instantaneous switch (cpgtool.engine.switches.AlignedSwitch): a periodic
 * motion is entered at the phase of least Lyapunov value V3 from the state, the best of
 * CPG_ALIGNMENT_PHASES phases over one period refined by a parabola through it and its
 * neighbours (cpgtool.engine.switches.lowest_lyapunov_phase); s1 and s2 kept. Into a
 * posture it is the instantaneous switch. */
static int cpg_enter_aligned(cpg_t *c, int motion, double played, double blend)
{
    (void)motion; (void)blend;
    if (played > 0.0) c->z[CPG_NX - 1] = cpg_lowest_lyapunov_phase(c->z, c->p, played);
    return CPG_OK;
}
