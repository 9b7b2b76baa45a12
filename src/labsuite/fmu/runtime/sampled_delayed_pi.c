/*
 * sampled_delayed_pi.c - the paper's delayed PI law (15) as a sampled controller, exactly as labsuite's
 * DelayedPI block (labsuite.control.blocks.feedback) computes it:
 *
 *   at the sampling instants t_j = t0 + j Ts:
 *     z_j = [x_j - x0, I_j]                                    (states from the inputs, integrals of y - r)
 *     u_j = sat(u0 + K0 z_j + K1 z_{j-d}),  d = h / Ts          (ring buffer of d + 1 samples of z)
 *     I_{j+1} = I_j + Ts (y_j - r)
 *   held over [t_j, t_{j+1}). Before t0 + h the delayed term is z_0 (history "initial") or 0 ("zero").
 *
 * The outputs at a sampling instant depend on the inputs at that instant (direct feedthrough); the sample is
 * committed by the step that starts there. K0, K1 (DP_K0, DP_K1) and the sizes come from sampled_data.h.
 */
#define DP_NZ (DP_N + DP_P)

typedef struct {
    long j;      /* index of the next sample to commit */
    long d;      /* delay in samples */
    double ts;   /* sample time, s */
    double integ[DP_P > 0 ? DP_P : 1];
    double u_hold[DP_M];
    double int_hold[DP_P > 0 ? DP_P : 1];
    double *buf; /* (d + 1) rows of DP_NZ */
} dp_state;

static int m_init(ls_inst *c, char *msg, size_t n) {
    double h = c->v[DP_VR_DELAY], ts = c->v[DP_VR_TS];
    if (!(ts > 0) || !isfinite(ts)) {
        snprintf(msg, n, "sample_time_s = %g: expected a finite time > 0 s", ts);
        return 1;
    }
    double r = h / ts;
    if (!(r >= 0) || !isfinite(r) || fabs(r - floor(r + 0.5)) > 1e-9 * (r > 1.0 ? r : 1.0)) {
        snprintf(msg, n, "delay_s = %g is not an integer multiple of sample_time_s = %g (ratio %g); the delay "
                 "buffer must be exact", h, ts, r);
        return 1;
    }
    for (int i = 0; i < DP_M; i++) {
        if (dp_vr_lo[i] >= 0 && !(c->v[dp_vr_lo[i]] < c->v[dp_vr_hi[i]])) {
            snprintf(msg, n, "saturation of control %d: min %g must be < max %g", i, c->v[dp_vr_lo[i]],
                     c->v[dp_vr_hi[i]]);
            return 1;
        }
    }
    m_free(c);
    dp_state *s = (dp_state *)calloc(1, sizeof(dp_state));
    if (!s) {
        snprintf(msg, n, "out of memory");
        return 1;
    }
    s->d = (long)floor(r + 0.5);
    s->ts = ts;
    s->buf = (double *)calloc((size_t)(s->d + 1) * DP_NZ, sizeof(double));
    if (!s->buf) {
        snprintf(msg, n, "out of memory for a delay buffer of %ld samples", s->d + 1);
        free(s);
        return 1;
    }
    c->m = s;
    return 0;
}

static void m_free(ls_inst *c) {
    dp_state *s = (dp_state *)c->m;
    if (s) {
        free(s->buf);
        free(s);
    }
    c->m = NULL;
}

/* z of the current inputs and integrals */
static void dp_z(const ls_inst *c, const dp_state *s, double *z) {
    for (int i = 0; i < DP_N; i++) z[i] = c->v[dp_vr_x[i]] - c->v[dp_vr_x0[i]];
    for (int i = 0; i < DP_P; i++) z[DP_N + i] = s ? s->integ[i] : 0.0;
}

/* u = sat(u0 + K0 z + K1 zh), in the block's order of operations */
static void dp_law(const ls_inst *c, const double *z, const double *zh, double *u) {
    for (int i = 0; i < DP_M; i++) {
        double a = 0.0, b = 0.0;
        for (int k = 0; k < DP_NZ; k++) a += dp_K0[i][k] * z[k];
        for (int k = 0; k < DP_NZ; k++) b += dp_K1[i][k] * zh[k];
        double out = c->v[dp_vr_u0[i]] + a + b;
        if (dp_vr_lo[i] >= 0) out = fmin(fmax(out, c->v[dp_vr_lo[i]]), c->v[dp_vr_hi[i]]);
        u[i] = out;
    }
}

/* the delayed z for sample j (z is sample j's own, not yet in the buffer) */
static const double *dp_delayed(const dp_state *s, long j, const double *z, const double *zero) {
    long d = s ? s->d : 0;
    if (d == 0) return z;
    if (j < d) {
        if (!DP_HISTORY_INITIAL) return zero;
        if (j == 0) return z; /* the buffer is filled with z_0 at the first sample */
    }
    long row = ((j - d) % (d + 1) + (d + 1)) % (d + 1);
    return s->buf + row * DP_NZ;
}

static int dp_due(const ls_inst *c, const dp_state *s) {
    if (!s) return 1; /* initialization: the first sample is at t0 */
    return c->t0 + (double)s->j * s->ts <= c->time + 1e-9 * s->ts;
}

static void m_outputs(ls_inst *c) {
    dp_state *s = (dp_state *)c->m;
    if (dp_due(c, s)) { /* a sample at this instant: from the current inputs (direct feedthrough) */
        double z[DP_NZ], zero[DP_NZ], u[DP_M];
        memset(zero, 0, sizeof zero);
        dp_z(c, s, z);
        dp_law(c, z, dp_delayed(s, s ? s->j : 0, z, zero), u);
        for (int i = 0; i < DP_M; i++) c->v[dp_vr_u[i]] = u[i];
        for (int i = 0; i < DP_P; i++) c->v[dp_vr_int[i]] = s ? s->integ[i] : 0.0;
    } else {
        for (int i = 0; i < DP_M; i++) c->v[dp_vr_u[i]] = s->u_hold[i];
        for (int i = 0; i < DP_P; i++) c->v[dp_vr_int[i]] = s->int_hold[i];
    }
}

static void m_advance(ls_inst *c, double t, double h) {
    dp_state *s = (dp_state *)c->m;
    double z[DP_NZ], zero[DP_NZ];
    memset(zero, 0, sizeof zero);
    while (c->t0 + (double)s->j * s->ts < t + h - 1e-9 * s->ts) { /* samples in [t, t + h): held inputs */
        long d = s->d, j = s->j;
        dp_z(c, s, z);
        if (j == 0 && DP_HISTORY_INITIAL)
            for (long r = 0; r <= d; r++) memcpy(s->buf + r * DP_NZ, z, sizeof z);
        memcpy(s->buf + (j % (d + 1)) * DP_NZ, z, sizeof z);
        const double *zh = (j >= d || DP_HISTORY_INITIAL) ? s->buf + (((j - d) % (d + 1) + (d + 1)) % (d + 1)) * DP_NZ
                                                           : zero;
        dp_law(c, z, zh, s->u_hold);
        for (int i = 0; i < DP_P; i++) {
            s->int_hold[i] = s->integ[i];
            s->integ[i] = s->integ[i] + (c->v[dp_vr_y[i]] - c->v[dp_vr_yref[i]]) * s->ts;
        }
        s->j = j + 1;
    }
    (void)t;
}
