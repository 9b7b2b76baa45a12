/* Step events: der(x) = 1; CompletedIntegratorStep asks for event mode once x has passed the next
 * multiple of `spacing` (Real parameter, default 0.25); the event counts it in `hits` (Integer). */
#include "cf_util.h"
#define CF_NX 1
#define CF_NZ 0
#define CF_H 0.05
struct cf_data { double x, spacing; int hits; };
enum { VR_X = 1, VR_DX = 2, VR_SPACING = 3, VR_HITS = 4 };
static void m_start(cf_inst *c) { c->d->x = 0.0; c->d->spacing = 0.25; c->d->hits = 0; }
static int m_instantiated(cf_inst *c) { (void)c; return 0; }
static void m_initialize(cf_inst *c) { (void)c; }
static bool m_step_event(cf_inst *c) { return c->d->x >= (c->d->hits + 1) * c->d->spacing; }
static void m_event(cf_inst *c, bool time_event) {
    (void)time_event;
    if (m_step_event(c)) c->d->hits++;
}
static void m_derivatives(cf_inst *c, double *dx) { (void)c; dx[0] = 1.0; }
static void m_get_x(cf_inst *c, double *x) { x[0] = c->d->x; }
static void m_set_x(cf_inst *c, const double *x) { c->d->x = x[0]; }
NO_Z
static bool m_discrete(unsigned vr) { (void)vr; return false; }
static size_t m_size(cf_type t, unsigned vr) { (void)t; (void)vr; return 1; }
static int m_get(cf_inst *c, cf_type t, unsigned vr, void *values, size_t *i) {
    if (t == T_F64 && vr == VR_X) { PUT(double, c->d->x); return 0; }
    if (t == T_F64 && vr == VR_DX) { PUT(double, 1.0); return 0; }
    if (t == T_F64 && vr == VR_SPACING) { PUT(double, c->d->spacing); return 0; }
    if (t == T_I32 && vr == VR_HITS) { PUT(int32_t, c->d->hits); return 0; }
    return 1;
}
static int m_set(cf_inst *c, cf_type t, unsigned vr, const void *values, size_t *i) {
    if (t == T_F64 && vr == VR_SPACING) { c->d->spacing = TAKE(double); return 0; }
    return 1;
}
