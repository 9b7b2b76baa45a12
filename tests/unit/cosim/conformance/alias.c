/* Alias (FMI 2 only: FMI 3 requires unique value references): a Real, an Integer and a Boolean
 * parameter share value reference 0, and their outputs share value reference 1; y_r = 10 p,
 * y_k = 10 k, y_b = flag. A Real input u (vr 2) adds to y_r. */
#include "cf_util.h"
#define CF_NX 0
#define CF_NZ 0
#define CF_H 0.1
struct cf_data { double p, u; int k; int flag; };
static void m_start(cf_inst *c) { c->d->p = 1.5; c->d->k = 2; c->d->flag = 0; c->d->u = 0; }
static int m_instantiated(cf_inst *c) { (void)c; return 0; }
static void m_initialize(cf_inst *c) { (void)c; }
static void m_event(cf_inst *c, bool time_event) { (void)c; (void)time_event; }
NO_X
NO_Z
NO_STEP_EVENT
static bool m_discrete(unsigned vr) { (void)vr; return false; }
static size_t m_size(cf_type t, unsigned vr) { (void)t; (void)vr; return 1; }
static int m_get(cf_inst *c, cf_type t, unsigned vr, void *values, size_t *i) {
    struct cf_data *d = c->d;
    if (t == T_F64) {
        if (vr == 0) { PUT(double, d->p); return 0; }
        if (vr == 1) { PUT(double, 10.0 * d->p + d->u); return 0; }
        if (vr == 2) { PUT(double, d->u); return 0; }
    } else if (t == T_I32) {
        if (vr == 0) { PUT(int32_t, d->k); return 0; }
        if (vr == 1) { PUT(int32_t, 10 * d->k); return 0; }
    } else if (t == T_BOOL) {
        if (vr == 0) { PUT(int, d->flag); return 0; }
        if (vr == 1) { PUT(int, d->flag); return 0; }
    }
    return 1;
}
static int m_set(cf_inst *c, cf_type t, unsigned vr, const void *values, size_t *i) {
    struct cf_data *d = c->d;
    if (t == T_F64 && vr == 0) { d->p = TAKE(double); return 0; }
    if (t == T_F64 && vr == 2) { d->u = TAKE(double); return 0; }
    if (t == T_I32 && vr == 0) { d->k = TAKE(int32_t); return 0; }
    if (t == T_BOOL && vr == 0) { d->flag = TAKE(int); return 0; }
    return 1;
}
