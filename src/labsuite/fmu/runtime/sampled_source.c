/*
 * sampled_source.c - deterministic signal sources as labsuite's blocks compute them
 * (labsuite.control.blocks.sources):
 *
 *   table (Reference):      the value of the last (t_s, value) pair with t_s <= t + 1e-12 s (the first value
 *                           before the first time); times may be -inf
 *   sweep (FrequencySweep): G sin(theta(t - t0)) inside the intervals [a, b] (relative to the start, edges within
 *                           1e-12 s inside), 0 elsewhere,
 *                           theta(t) = w_min t + (w_max - w_min) q2 (T_rec / q1 expm1(q1 t / T_rec) - t)
 *
 * Each output is the sweep term plus the table term (either may be absent), evaluated at the communication
 * point (no inputs, no state). Constants from sampled_data.h.
 */
static int m_init(ls_inst *c, char *msg, size_t n) {
    (void)c; (void)msg; (void)n;
    return 0;
}
static void m_free(ls_inst *c) { (void)c; }
static void m_advance(ls_inst *c, double t, double h) { (void)c; (void)t; (void)h; }

static double src_table(int i, double t) {
    int off = src_tab_off[i], len = src_tab_len[i], j = 0;
    for (int k = 0; k < len; k++)
        if (src_tab_t[off + k] <= t + 1e-12) j = k;
    return src_tab_v[off + j];
}

static double src_wave(double t) {
    int on = 0;
    /* the block's a <= t <= b with t = k dt from the step count; this FMU's time is the sum of the communication
       steps (t + h), which can be an ulp off k dt: edges within 1e-12 s (relative to |t| > 1) count as inside */
    double tol = 1e-12 * (fabs(t) > 1.0 ? fabs(t) : 1.0);
    for (int k = 0; k < SRC_NI; k++)
        if (src_iv_a[k] - tol <= t && t <= src_iv_b[k] + tol) on = 1;
    if (!on) return 0.0;
    double theta = SRC_WMIN * t + (SRC_WMAX - SRC_WMIN) * SRC_Q2 * (SRC_T_REC / SRC_Q1 * expm1(SRC_Q1 * t / SRC_T_REC) - t);
    return sin(theta);
}

static void m_outputs(ls_inst *c) {
    double wave = SRC_HAS_SWEEP ? src_wave(c->time - c->t0) : 0.0;
    for (int i = 0; i < SRC_NS; i++) {
        int has_sweep = src_sweep[i], has_table = src_tab_len[i] > 0;
        double sw = src_amp[i] * wave, tab = has_table ? src_table(i, c->time) : 0.0;
        c->v[src_vr[i]] = has_sweep && has_table ? sw + tab : (has_sweep ? sw : tab);
    }
}
