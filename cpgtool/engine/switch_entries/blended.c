/* The blended switch (cpgtool.engine.switches.BlendedSwitch, without align): the target
 * moves in over blend seconds on the blended model (s1, s2, phi, sigma), entered at the
 * cycle fraction the previous motion is at, so the target does not move; y, ydot and
 * yddot stay continuous. A blend of 0 s is the instantaneous switch. */
static int cpg_enter_blended(cpg_t *c, int motion, double played, double blend)
{
    double w_src, w_tgt, w_ref;
    if (!(blend > 0.0)) return CPG_OK;
    w_src = cpg_omega(c->period);
    w_tgt = cpg_omega(played);
    w_ref = w_tgt > 0.0 ? w_tgt : (w_src > 0.0 ? w_src : 1.0);
    cpg_pack(c->pb, CPG_PB_A0, CPG_PB_A, CPG_PB_B, c->motion);
    cpg_pack(c->pb, CPG_PB_A0_TO, CPG_PB_A_TO, CPG_PB_B_TO, motion);
    c->pb[CPG_PB_W] = w_ref;
    c->pb[CPG_PB_W_FROM] = w_src;
    c->pb[CPG_PB_W_TO] = w_tgt;
    c->pb[CPG_PB_INV_TAU] = 1.0 / blend;
    c->pb[CPG_PB_TEMPO_WITH_SHAPE] = 0.0;  /* the tempo before or after the shape */
    if (fabs(w_src - w_tgt) <= 1e-12 * fabs(w_tgt)) {
        c->pb[CPG_PB_SHAPE_START] = 0.0; c->pb[CPG_PB_SHAPE_END] = 1.0;
    } else if (w_src > w_tgt) {
        c->pb[CPG_PB_SHAPE_START] = 0.5; c->pb[CPG_PB_SHAPE_END] = 1.0;
    } else {
        c->pb[CPG_PB_SHAPE_START] = 0.0; c->pb[CPG_PB_SHAPE_END] = 0.5;
    }
    memcpy(c->zb, c->z, sizeof(double) * (CPG_NX - 1));
    c->zb[CPG_NX - 1] = w_src * c->z[CPG_NX - 1] / w_ref;    /* entry phase */
    c->zb[CPG_NX] = 0.0;                                     /* sigma */
    cpg_rhs(cpg_blend_rhs, c->zb, c->pb, c->zb + CPG_NXB);
    c->blend_end = c->t + blend;
    c->in_blend = 1;
    return CPG_OK;
}
