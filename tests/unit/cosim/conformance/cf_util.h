/* cf_util.h - helpers of the conformance models: copy one value of a C type in or out. */
#ifndef CF_UTIL_H
#define CF_UTIL_H
#include <string.h>
#define PUT(CTYPE, v) (((CTYPE *)values)[(*i)++] = (CTYPE)(v))
#define TAKE(CTYPE) (((const CTYPE *)values)[(*i)++])
#define NO_X                                                              \
    static void m_derivatives(cf_inst *c, double *dx) { (void)c; (void)dx; } \
    static void m_get_x(cf_inst *c, double *x) { (void)c; (void)x; }         \
    static void m_set_x(cf_inst *c, const double *x) { (void)c; (void)x; }
#define NO_Z static void m_z(cf_inst *c, double *z) { (void)c; (void)z; }
#define NO_STEP_EVENT static bool m_step_event(cf_inst *c) { (void)c; return false; }
#endif
