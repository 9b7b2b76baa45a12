/* Bouncing ball: der(h) = v, der(v) = -g; state event z = h; at the event (h <= 0, v < 0) the
 * state is re-initialized h = 0, v = -e v, and the ball rests (v = 0, no gravity) when the
 * rebound speed is below v_min. Outputs h, v (Real); parameters g, e, v_min; h0 = 1 m. */
#include "cf_util.h"
#define CF_NX 2
#define CF_NZ 1
#define CF_H 1e-3
struct cf_data { double h, v, g, e, v_min; bool resting; };
enum { VR_H = 1, VR_DH = 2, VR_V = 3, VR_DV = 4, VR_G = 5, VR_E = 6, VR_VMIN = 7 };
static void m_start(cf_inst *c) {
    c->d->h = 1.0; c->d->v = 0.0; c->d->g = 9.81; c->d->e = 0.7; c->d->v_min = 0.1; c->d->resting = false;
}
static int m_instantiated(cf_inst *c) { (void)c; return 0; }
static void m_initialize(cf_inst *c) { (void)c; }
static void m_event(cf_inst *c, bool time_event) {
    (void)time_event;
    struct cf_data *d = c->d;
    if (!d->resting && d->h <= 0 && d->v < 0) {
        d->h = 0.0;
        d->v = -d->e * d->v;
        if (d->v < d->v_min) { d->v = 0.0; d->resting = true; }
        c->ev.states_changed = true;
    }
}
static void m_derivatives(cf_inst *c, double *dx) { dx[0] = c->d->v; dx[1] = c->d->resting ? 0.0 : -c->d->g; }
static void m_get_x(cf_inst *c, double *x) { x[0] = c->d->h; x[1] = c->d->v; }
static void m_set_x(cf_inst *c, const double *x) { c->d->h = x[0]; c->d->v = x[1]; }
static void m_z(cf_inst *c, double *z) { z[0] = c->d->resting ? 1.0 : c->d->h; }
NO_STEP_EVENT
static bool m_discrete(unsigned vr) { (void)vr; return false; }
static size_t m_size(cf_type t, unsigned vr) { (void)t; (void)vr; return 1; }
static int m_get(cf_inst *c, cf_type t, unsigned vr, void *values, size_t *i) {
    if (t != T_F64) return 1;
    double dx[2];
    m_derivatives(c, dx);
    switch (vr) {
    case VR_H: PUT(double, c->d->h); return 0;
    case VR_DH: PUT(double, dx[0]); return 0;
    case VR_V: PUT(double, c->d->v); return 0;
    case VR_DV: PUT(double, dx[1]); return 0;
    case VR_G: PUT(double, c->d->g); return 0;
    case VR_E: PUT(double, c->d->e); return 0;
    case VR_VMIN: PUT(double, c->d->v_min); return 0;
    default: return 1;
    }
}
static int m_set(cf_inst *c, cf_type t, unsigned vr, const void *values, size_t *i) {
    if (t != T_F64) return 1;
    switch (vr) {
    case VR_H: c->d->h = TAKE(double); return 0;
    case VR_V: c->d->v = TAKE(double); return 0;
    case VR_G: c->d->g = TAKE(double); return 0;
    case VR_E: c->d->e = TAKE(double); return 0;
    case VR_VMIN: c->d->v_min = TAKE(double); return 0;
    default: return 1;
    }
}
