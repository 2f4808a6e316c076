/* The paper's instantaneous switch (cpgtool.engine.switches.Switch): only the target
 * changes; the state (s1, s2, phi) is kept. */
static int cpg_enter_instant(cpg_t *c, int motion, double played, double blend)
{
    (void)c; (void)motion; (void)played; (void)blend;
    return CPG_OK;
}
