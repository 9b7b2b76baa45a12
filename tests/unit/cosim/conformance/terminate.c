/* Terminate: der(x) = 1 (x = t - t0) and a time event at t_stop (Real parameter) where the model
 * requests the end of the simulation (ME: terminateSimulation; CS FMI 2: Discard + fmi2Terminated;
 * CS FMI 3: terminateSimulation). Outputs x (Real) and steps (Integer: time events seen). */
#include "cf_util.h"
#define CF_NX 1
#define CF_NZ 0
#define CF_H 0.01
struct cf_data { double x, t_stop; int steps; };
enum { VR_X = 1, VR_DX = 2, VR_TSTOP = 3, VR_STEPS = 4 };
static void m_start(cf_inst *c) { c->d->x = 0.0; c->d->t_stop = 0.55; c->d->steps = 0; }
static int m_instantiated(cf_inst *c) { (void)c; return 0; }
static void m_initialize(cf_inst *c) { c->ev.next_event_defined = true; c->ev.next_event_time = c->d->t_stop; }
static void m_event(cf_inst *c, bool time_event) {
    if (time_event) {
        c->d->steps++;
        c->ev.terminate = true;
        c->ev.next_event_defined = false;
    }
}
static void m_derivatives(cf_inst *c, double *dx) { (void)c; dx[0] = 1.0; }
static void m_get_x(cf_inst *c, double *x) { x[0] = c->d->x; }
static void m_set_x(cf_inst *c, const double *x) { c->d->x = x[0]; }
NO_Z
NO_STEP_EVENT
static bool m_discrete(unsigned vr) { (void)vr; return false; }
static size_t m_size(cf_type t, unsigned vr) { (void)t; (void)vr; return 1; }
static int m_get(cf_inst *c, cf_type t, unsigned vr, void *values, size_t *i) {
    if (t == T_F64 && vr == VR_X) { PUT(double, c->d->x); return 0; }
    if (t == T_F64 && vr == VR_DX) { PUT(double, 1.0); return 0; }
    if (t == T_F64 && vr == VR_TSTOP) { PUT(double, c->d->t_stop); return 0; }
    if (t == T_I32 && vr == VR_STEPS) { PUT(int32_t, c->d->steps); return 0; }
    return 1;
}
static int m_set(cf_inst *c, cf_type t, unsigned vr, const void *values, size_t *i) {
    if (t == T_F64 && vr == VR_TSTOP) { c->d->t_stop = TAKE(double); return 0; }
    return 1;
}
