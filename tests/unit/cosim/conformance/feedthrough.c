/* Feedthrough: every input (odd value reference v) is copied to the output v + 1, for every
 * variable type of the FMI version: FMI 2 Real (continuous and discrete), Integer, Boolean,
 * String, Enumeration; FMI 3 Float64 (continuous and discrete), Float32, Int8..UInt64, Boolean,
 * String, Enumeration, a Float64 array [3] and a Float64 array [n] sized by the structural
 * parameter n (value reference 33, start 3), a Float64 matrix [2, 3] (value references 35/36). No states. */
#include "cf_util.h"
#define CF_NX 0
#define CF_NZ 0
#define CF_H 0.1
#define NV 37
#define MAXN 8
#if CF_FMI == 2
typedef int cf_bool_t;
static const cf_type vtype[NV] = {T_F64, T_F64, T_F64, T_F64, T_F64, T_I32, T_I32, T_BOOL, T_BOOL, T_STR, T_STR,
                                  T_I32, T_I32};
#define NVR 13
#else
typedef bool cf_bool_t;
static const cf_type vtype[NV] = {T_F64, T_F64, T_F64, T_F64, T_F64, T_F32, T_F32, T_I8, T_I8, T_U8, T_U8,
                                  T_I16, T_I16, T_U16, T_U16, T_I32, T_I32, T_U32, T_U32, T_I64, T_I64, T_U64,
                                  T_U64, T_BOOL, T_BOOL, T_STR, T_STR, T_I64, T_I64, T_F64, T_F64, T_F64, T_F64,
                                  T_U64, T_F64, T_F64, T_F64};
#define NVR 37
#endif
struct cf_data { unsigned char raw[NV][8 * MAXN]; char str[NV][128]; const char *sp[NV]; };

static size_t esize(cf_type t) {
    switch (t) {
    case T_F64: case T_I64: case T_U64: return 8;
    case T_F32: case T_I32: case T_U32: return 4;
    case T_I16: case T_U16: return 2;
    case T_I8: case T_U8: return 1;
    case T_BOOL: return sizeof(cf_bool_t);
    case T_STR: return sizeof(const char *);
    default: return 0;
    }
}
static struct cf_data *g_last; /* for m_size (the size of the n-array) */
static size_t m_size(cf_type t, unsigned vr) {
    (void)t;
#if CF_FMI == 3
    if ((vr == 29 || vr == 30)) return 3;
    if ((vr == 35 || vr == 36)) return 6;
    if ((vr == 31 || vr == 32) && g_last) {
        uint64_t n;
        memcpy(&n, g_last->raw[33], 8);
        return n > MAXN ? MAXN : (size_t)n;
    }
#else
    (void)vr;
#endif
    return 1;
}
static void m_start(cf_inst *c) {
    memset(c->d, 0, sizeof *c->d);
    for (int v = 0; v < NV; v++) { c->d->sp[v] = c->d->str[v]; }
#if CF_FMI == 3
    uint64_t n = 3;
    memcpy(c->d->raw[33], &n, 8);
#endif
    g_last = c->d;
}
static int m_instantiated(cf_inst *c) { (void)c; return 0; }
static void m_initialize(cf_inst *c) { (void)c; }
static void m_event(cf_inst *c, bool time_event) { (void)c; (void)time_event; }
NO_X
NO_Z
NO_STEP_EVENT
static bool m_discrete(unsigned vr) { return vr == 3; }
static int m_get(cf_inst *c, cf_type t, unsigned vr, void *values, size_t *i) {
    if (vr == 0 || vr >= NVR || vtype[vr] != t) return 1;
    g_last = c->d;
    unsigned src = (vr == 36) ? 35 : (vr % 2 == 0 && vr != 0 && !(CF_FMI == 3 && vr == 33) && vr < 34) ? vr - 1 : vr;
    size_t n = m_size(t, vr);
    if (t == T_STR) {
        ((const char **)values)[(*i)++] = c->d->str[src];
        return 0;
    }
    memcpy((unsigned char *)values + (*i) * esize(t), c->d->raw[src], n * esize(t));
    *i += n;
    return 0;
}
static int m_set(cf_inst *c, cf_type t, unsigned vr, const void *values, size_t *i) {
    if (vr == 0 || vr >= NVR || vtype[vr] != t) return 1;
    g_last = c->d;
    if ((vr % 2 == 0 && vr < 34 && !(CF_FMI == 3 && vr == 33)) || vr == 36) return 2; /* outputs */
#if CF_FMI == 3
    if (vr == 33 && c->mode != 1) return 2; /* structural parameter: only before initialization */
#endif
    size_t n = m_size(t, vr);
    if (t == T_STR) {
        const char *s = ((const char *const *)values)[(*i)++];
        snprintf(c->d->str[vr], sizeof c->d->str[vr], "%s", s ? s : "");
        return 0;
    }
    memcpy(c->d->raw[vr], (const unsigned char *)values + (*i) * esize(t), n * esize(t));
    *i += n;
    return 0;
}
