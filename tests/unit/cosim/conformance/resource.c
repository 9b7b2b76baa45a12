/* Resource: reads resources/data.txt ("<Real> <Integer>") at instantiation and outputs the two
 * numbers; instantiation fails (logged) when the file cannot be read. */
#include <stdio.h>
#include "cf_util.h"
#define CF_NX 0
#define CF_NZ 0
#define CF_H 0.1
struct cf_data { double value; int count; };
enum { VR_VALUE = 1, VR_COUNT = 2 };
static void m_start(cf_inst *c) { c->d->value = 0; c->d->count = 0; }
static int m_instantiated(cf_inst *c) {
    char path[2200];
    snprintf(path, sizeof path, "%sdata.txt", c->resources);
    FILE *f = fopen(path, "r");
    if (!f) { cf_log(c, 3, "cannot open the resource file '%s'", path); return 1; }
    int n = fscanf(f, "%lf %d", &c->d->value, &c->d->count);
    fclose(f);
    if (n != 2) { cf_log(c, 3, "resource file '%s': expected '<Real> <Integer>'", path); return 1; }
    return 0;
}
static void m_initialize(cf_inst *c) { (void)c; }
static void m_event(cf_inst *c, bool time_event) { (void)c; (void)time_event; }
NO_X
NO_Z
NO_STEP_EVENT
static bool m_discrete(unsigned vr) { (void)vr; return false; }
static size_t m_size(cf_type t, unsigned vr) { (void)t; (void)vr; return 1; }
static int m_get(cf_inst *c, cf_type t, unsigned vr, void *values, size_t *i) {
    if (t == T_F64 && vr == VR_VALUE) { PUT(double, c->d->value); return 0; }
    if (t == T_I32 && vr == VR_COUNT) { PUT(int32_t, c->d->count); return 0; }
    return 1;
}
static int m_set(cf_inst *c, cf_type t, unsigned vr, const void *values, size_t *i) {
    (void)c; (void)t; (void)vr; (void)values; (void)i;
    return 1;
}
