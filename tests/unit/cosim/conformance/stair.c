/* Stair: an Integer counter that starts at 1 and steps by 1 at every time event t = k * period
 * (a Real parameter). No continuous states. Output: counter (Integer, discrete). */
#include "cf_util.h"
#define CF_NX 0
#define CF_NZ 0
#define CF_H 0.1
struct cf_data { int counter; double period; long k; };
enum { VR_COUNTER = 1, VR_PERIOD = 2 };
static void m_start(cf_inst *c) { c->d->counter = 1; c->d->period = 1.0; c->d->k = 0; }
static int m_instantiated(cf_inst *c) { (void)c; return 0; }
static void m_initialize(cf_inst *c) {
    c->d->k = 1;
    c->ev.next_event_defined = true;
    c->ev.next_event_time = c->start_time + c->d->k * c->d->period;
}
static void m_event(cf_inst *c, bool time_event) {
    if (time_event) {
        c->d->counter++;
        c->d->k++;
        c->ev.next_event_time = c->start_time + c->d->k * c->d->period;
    }
}
NO_X
NO_Z
NO_STEP_EVENT
static bool m_discrete(unsigned vr) { (void)vr; return false; }
static size_t m_size(cf_type t, unsigned vr) { (void)t; (void)vr; return 1; }
static int m_get(cf_inst *c, cf_type t, unsigned vr, void *values, size_t *i) {
    if (t == T_I32 && vr == VR_COUNTER) { PUT(int32_t, c->d->counter); return 0; }
    if (t == T_F64 && vr == VR_PERIOD) { PUT(double, c->d->period); return 0; }
    return 1;
}
static int m_set(cf_inst *c, cf_type t, unsigned vr, const void *values, size_t *i) {
    if (t == T_F64 && vr == VR_PERIOD) {
        if (c->mode != 1 && c->mode != 2) return 2;
        c->d->period = TAKE(double);
        return 0;
    }
    return 1;
}
