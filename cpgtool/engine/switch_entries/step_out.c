/* Out of a transition's window into its target (cpgtool.engine.switches.StepOutSwitch): at
 * once, the phase mapped to the target's, target_phase + (phi - window)
 * (cpgtool.core.motion.TransitionWindow.exit_phase). CPG_BAD_ARGUMENT (nothing changed)
 * unless the current motion is a transition. */
static int cpg_enter_step_out(cpg_t *c, int motion, double played, double blend)
{
    const int from = c->motion;
    (void)motion; (void)played; (void)blend;
    if (from < 0 || from >= CPG_MOTIONS || !(cpg_transition_window[from] > 0.0))
        return CPG_BAD_ARGUMENT;
    c->z[CPG_NX - 1] = cpg_transition_target_phase[from]
                       + (c->z[CPG_NX - 1] - cpg_transition_window[from]);
    return CPG_OK;
}
