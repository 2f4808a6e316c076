/* Into a transition from its source (cpgtool.engine.switches.StepInSwitch): at once, the
 * phase mapped to the transition's window, phi - (s0 + P round((phi - s0) / P)) with s0 the
 * source phase the transition starts from and P the source's played period
 * (cpgtool.core.motion.TransitionWindow.entry_phase). CPG_BAD_ARGUMENT (nothing changed)
 * unless the new motion is a transition and the current one periodic. */
static int cpg_enter_step_in(cpg_t *c, int motion, double played, double blend)
{
    const double s0 = cpg_transition_source_phase[motion];
    const double P = c->period;
    const double phi = c->z[CPG_NX - 1];
    (void)played; (void)blend;
    if (!(cpg_transition_window[motion] > 0.0) || !(P > 0.0)) return CPG_BAD_ARGUMENT;
    c->z[CPG_NX - 1] = phi - (s0 + P * nearbyint((phi - s0) / P));
    return CPG_OK;
}
