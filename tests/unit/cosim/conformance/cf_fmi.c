/*
 * cf_fmi.c - minimal FMI 2.0 / 3.0 glue (ModelExchange + CoSimulation) for the conformance models.
 *
 * Build: cc -shared -fPIC -DCF_FMI=2|3 -DCF_MODEL='"stair.c"' -I<fmi headers> cf_fmi.c
 * Every FMI function of the standard is exported (fmpy loads them all); the unsupported ones
 * return Error with a logged reason. Calls are checked against the lifecycle mode.
 */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "cf_model.h"

#if CF_FMI == 2
#include "fmi2Functions.h"
#else
#include "fmi3Functions.h"
#endif

enum { M_INST = 1, M_INIT = 2, M_EVENT = 4, M_CONT = 8, M_STEP = 16, M_TERM = 32 };
#define M_ANY 0xFF

struct cf_data;
struct cf_inst {
    int me;          /* 1: model exchange, 0: co-simulation */
    int mode;
    double time;
    double start_time;
    char name[128];
    char resources[2048]; /* directory with a trailing '/' (or "") */
    cf_event_info ev;
    bool logging;
    void *env;
    void *logger;
    const void *cb2;
    double z_prev[16]; /* event indicators after the last event (CF_NZ <= 16) */
    double last_successful_time;
    int terminated;
    struct cf_data *d;
};

static void cf_log(cf_inst *c, int status, const char *fmt, ...) {
    char buf[1024];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(buf, sizeof buf, fmt, ap);
    va_end(ap);
    if (!c || !c->logger) return;
#if CF_FMI == 2
    ((fmi2CallbackLogger)c->logger)(c->env, c->name, (fmi2Status)status, status > 1 ? "logStatusError" : "log",
                                    "%s", buf);
#else
    ((fmi3LogMessageCallback)c->logger)(c->env, (fmi3Status)status, status > 1 ? "logStatusError" : "log", buf);
#endif
}

/* the model: defines struct cf_data, CF_NX, CF_NZ, CF_H and the m_* functions */
static void m_start(cf_inst *c);
static int m_instantiated(cf_inst *c);
static void m_initialize(cf_inst *c);
static void m_event(cf_inst *c, bool time_event);
static bool m_step_event(cf_inst *c);
static void m_derivatives(cf_inst *c, double *dx);
static void m_get_x(cf_inst *c, double *x);
static void m_set_x(cf_inst *c, const double *x);
static void m_z(cf_inst *c, double *z);
static int m_get(cf_inst *c, cf_type t, unsigned vr, void *values, size_t *i);
static int m_set(cf_inst *c, cf_type t, unsigned vr, const void *values, size_t *i);
static bool m_discrete(unsigned vr);     /* a discrete-time Real (settable only in event mode, ME) */
static size_t m_size(cf_type t, unsigned vr); /* number of values of variable vr (arrays > 1) */
#include CF_MODEL

static int allowed(cf_inst *c, const char *fn, int modes) {
    if (!c) return 0;
    if (!(c->mode & modes)) {
        cf_log(c, 3, "%s: not allowed in the current mode (%d)", fn, c->mode);
        return 0;
    }
    return 1;
}

static void file_uri_to_dir(const char *uri, char *out, size_t n) {
    out[0] = 0;
    if (!uri) return;
    const char *p = uri;
    if (strncmp(p, "file://", 7) == 0) {
        p += 7;
    } else if (strncmp(p, "file:", 5) == 0) {
        p += 5;
    }
    size_t k = 0;
    for (; *p && k + 2 < n; p++) {
        if (p[0] == '%' && p[1] && p[2]) { /* percent-decoding */
            char hex[3] = {p[1], p[2], 0};
            out[k++] = (char)strtol(hex, NULL, 16);
            p += 2;
        } else {
            out[k++] = *p;
        }
    }
    if (k && out[k - 1] != '/') out[k++] = '/';
    out[k] = 0;
}

static cf_inst *new_inst(const char *name, int me) {
    cf_inst *c = (cf_inst *)calloc(1, sizeof(cf_inst));
    if (!c) return NULL;
    c->d = (struct cf_data *)calloc(1, sizeof(struct cf_data));
    if (!c->d) {
        free(c);
        return NULL;
    }
    snprintf(c->name, sizeof c->name, "%s", name ? name : "");
    c->me = me;
    c->mode = M_INST;
    m_start(c);
    return c;
}

static void event_iteration_init(cf_inst *c) {
    memset(&c->ev, 0, sizeof c->ev);
    m_initialize(c);
}

#if CF_NZ > 0
static void store_z(cf_inst *c) { m_z(c, c->z_prev); }
#else
static void store_z(cf_inst *c) { (void)c; }
#endif

/* Co-simulation: Euler sub-steps, events at the sub-step ends. Returns 0 ok, 1 terminate. */
static int cs_do_step(cf_inst *c, double t, double h, double *reached) {
    long n = (long)ceil(h / CF_H - 1e-9);
    if (n < 1) n = 1;
    double hs = h / (double)n;
    for (long i = 0; i < n; i++) {
        double t1 = (i == n - 1) ? t + h : t + (double)(i + 1) * hs;
#if CF_NX > 0
        double x[CF_NX], dx[CF_NX];
        m_get_x(c, x);
        m_derivatives(c, dx);
        for (int j = 0; j < CF_NX; j++) x[j] += (t1 - c->time) * dx[j];
        m_set_x(c, x);
#endif
        c->time = t1;
        bool time_event = c->ev.next_event_defined && c->time >= c->ev.next_event_time - 1e-12;
        bool state_event = false;
#if CF_NZ > 0
        double z[CF_NZ];
        m_z(c, z);
        for (int j = 0; j < CF_NZ; j++)
            if ((c->z_prev[j] > 0) != (z[j] > 0)) state_event = true;
#endif
        if (time_event || state_event || m_step_event(c)) {
            int it = 0;
            do {
                c->ev.new_discrete_needed = false;
                m_event(c, time_event);
                time_event = false;
            } while (c->ev.new_discrete_needed && ++it < 100);
            store_z(c);
            if (c->ev.terminate) {
                *reached = c->time;
                return 1;
            }
        }
    }
    *reached = c->time;
    return 0;
}

/* ======================================================================================= */
#if CF_FMI == 2

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }
fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cat[]) {
    (void)n; (void)cat;
    ((cf_inst *)c)->logging = on;
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String resources,
                              const fmi2CallbackFunctions *cb, fmi2Boolean visible, fmi2Boolean logging) {
    (void)guid; (void)visible;
    cf_inst *c = new_inst(name, type == fmi2ModelExchange);
    if (!c) return NULL;
    c->logger = cb ? (void *)cb->logger : NULL;
    c->env = cb ? cb->componentEnvironment : NULL;
    c->cb2 = cb;
    c->logging = logging;
    file_uri_to_dir(resources, c->resources, sizeof c->resources);
    if (m_instantiated(c)) {
        free(c->d);
        free(c);
        return NULL;
    }
    return c;
}

void fmi2FreeInstance(fmi2Component c) {
    if (!c) return;
    free(((cf_inst *)c)->d);
    free(c);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tolDef, fmi2Real tol, fmi2Real t0, fmi2Boolean stopDef,
                               fmi2Real stop) {
    (void)tolDef; (void)tol; (void)stopDef; (void)stop;
    cf_inst *s = (cf_inst *)c;
    if (!allowed(s, "fmi2SetupExperiment", M_INST)) return fmi2Error;
    s->time = s->start_time = t0;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    cf_inst *s = (cf_inst *)c;
    if (!allowed(s, "fmi2EnterInitializationMode", M_INST)) return fmi2Error;
    s->mode = M_INIT;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    cf_inst *s = (cf_inst *)c;
    if (!allowed(s, "fmi2ExitInitializationMode", M_INIT)) return fmi2Error;
    event_iteration_init(s);
    store_z(s);
    s->mode = s->me ? M_EVENT : M_STEP;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c) {
    cf_inst *s = (cf_inst *)c;
    if (!allowed(s, "fmi2Terminate", M_EVENT | M_CONT | M_STEP | M_TERM)) return fmi2Error;
    s->mode = M_TERM;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c) {
    cf_inst *s = (cf_inst *)c;
    memset(s->d, 0, sizeof(struct cf_data));
    s->mode = M_INST;
    s->time = 0;
    m_start(s);
    return m_instantiated(s) ? fmi2Error : fmi2OK;
}

#define GET_MODES2 (M_INIT | M_EVENT | M_CONT | M_STEP | M_TERM)
#define SET_MODES2 (M_INST | M_INIT | M_EVENT | M_CONT | M_STEP)

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
    cf_inst *s = (cf_inst *)c;
    if (!allowed(s, "fmi2GetReal", GET_MODES2)) return fmi2Error;
    size_t i = 0;
    for (size_t k = 0; k < nvr; k++)
        if (m_get(s, T_F64, vr[k], value, &i)) {
            cf_log(s, 3, "fmi2GetReal: unknown value reference %u", vr[k]);
            return fmi2Error;
        }
    return fmi2OK;
}
fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[]) {
    cf_inst *s = (cf_inst *)c;
    if (!allowed(s, "fmi2GetInteger", GET_MODES2)) return fmi2Error;
    size_t i = 0;
    for (size_t k = 0; k < nvr; k++)
        if (m_get(s, T_I32, vr[k], value, &i)) {
            cf_log(s, 3, "fmi2GetInteger: unknown value reference %u", vr[k]);
            return fmi2Error;
        }
    return fmi2OK;
}
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[]) {
    cf_inst *s = (cf_inst *)c;
    if (!allowed(s, "fmi2GetBoolean", GET_MODES2)) return fmi2Error;
    size_t i = 0;
    for (size_t k = 0; k < nvr; k++)
        if (m_get(s, T_BOOL, vr[k], value, &i)) {
            cf_log(s, 3, "fmi2GetBoolean: unknown value reference %u", vr[k]);
            return fmi2Error;
        }
    return fmi2OK;
}
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[]) {
    cf_inst *s = (cf_inst *)c;
    if (!allowed(s, "fmi2GetString", GET_MODES2)) return fmi2Error;
    size_t i = 0;
    for (size_t k = 0; k < nvr; k++)
        if (m_get(s, T_STR, vr[k], (void *)value, &i)) {
            cf_log(s, 3, "fmi2GetString: unknown value reference %u", vr[k]);
            return fmi2Error;
        }
    return fmi2OK;
}

/* discrete inputs (Integer, Boolean, String, discrete Real) only outside continuous-time mode (ME) */
static fmi2Status set2(cf_inst *s, const char *fn, cf_type t, const fmi2ValueReference vr[], size_t nvr,
                       const void *value) {
    if (!allowed(s, fn, SET_MODES2)) return fmi2Error;
    size_t i = 0;
    for (size_t k = 0; k < nvr; k++) {
        if (s->me && s->mode == M_CONT && (t != T_F64 || m_discrete(vr[k]))) {
            cf_log(s, 3, "%s: value reference %u is discrete: set it in event mode", fn, vr[k]);
            return fmi2Error;
        }
        int rc = m_set(s, t, vr[k], value, &i);
        if (rc) {
            cf_log(s, 3, "%s: value reference %u cannot be set (%s)", fn, vr[k], rc == 2 ? "not settable" : "unknown");
            return fmi2Error;
        }
    }
    return fmi2OK;
}
fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]) {
    return set2((cf_inst *)c, "fmi2SetReal", T_F64, vr, nvr, value);
}
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[]) {
    return set2((cf_inst *)c, "fmi2SetInteger", T_I32, vr, nvr, value);
}
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[]) {
    return set2((cf_inst *)c, "fmi2SetBoolean", T_BOOL, vr, nvr, value);
}
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[]) {
    return set2((cf_inst *)c, "fmi2SetString", T_STR, vr, nvr, (const void *)value);
}

#define UNSUPPORTED2(fn)                                                \
    cf_log((cf_inst *)c, 3, "%s is not supported by this model", fn); \
    return fmi2Error;

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *st) { (void)st; UNSUPPORTED2("fmi2GetFMUstate") }
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate st) { (void)st; UNSUPPORTED2("fmi2SetFMUstate") }
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *st) { (void)st; UNSUPPORTED2("fmi2FreeFMUstate") }
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate st, size_t *n) {
    (void)st; (void)n; UNSUPPORTED2("fmi2SerializedFMUstateSize")
}
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate st, fmi2Byte b[], size_t n) {
    (void)st; (void)b; (void)n; UNSUPPORTED2("fmi2SerializeFMUstate")
}
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t n, fmi2FMUstate *st) {
    (void)st; (void)b; (void)n; UNSUPPORTED2("fmi2DeSerializeFMUstate")
}
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                        const fmi2ValueReference z[], size_t nz, const fmi2Real dv[],
                                        fmi2Real dz[]) {
    (void)u; (void)nu; (void)z; (void)nz; (void)dv; (void)dz;
    UNSUPPORTED2("fmi2GetDirectionalDerivative")
}

/* Model exchange */
fmi2Status fmi2EnterEventMode(fmi2Component c) {
    cf_inst *s = (cf_inst *)c;
    if (!allowed(s, "fmi2EnterEventMode", M_EVENT | M_CONT)) return fmi2Error;
    s->mode = M_EVENT;
    s->ev.new_discrete_needed = false;
    s->ev.terminate = false;
    return fmi2OK;
}
fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *info) {
    cf_inst *s = (cf_inst *)c;
    if (!allowed(s, "fmi2NewDiscreteStates", M_EVENT)) return fmi2Error;
    bool time_event = s->ev.next_event_defined && s->time >= s->ev.next_event_time - 1e-12;
    s->ev.new_discrete_needed = false;
    s->ev.states_changed = false;
    m_event(s, time_event);
    store_z(s);
    info->newDiscreteStatesNeeded = s->ev.new_discrete_needed;
    info->terminateSimulation = s->ev.terminate;
    info->nominalsOfContinuousStatesChanged = fmi2False;
    info->valuesOfContinuousStatesChanged = s->ev.states_changed;
    info->nextEventTimeDefined = s->ev.next_event_defined;
    info->nextEventTime = s->ev.next_event_time;
    return fmi2OK;
}
fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c) {
    cf_inst *s = (cf_inst *)c;
    if (!allowed(s, "fmi2EnterContinuousTimeMode", M_EVENT)) return fmi2Error;
    s->mode = M_CONT;
    return fmi2OK;
}
fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean noSet, fmi2Boolean *enterEvent,
                                       fmi2Boolean *terminate) {
    (void)noSet;
    cf_inst *s = (cf_inst *)c;
    if (!allowed(s, "fmi2CompletedIntegratorStep", M_CONT)) return fmi2Error;
    *enterEvent = m_step_event(s);
    *terminate = fmi2False;
    return fmi2OK;
}
fmi2Status fmi2SetTime(fmi2Component c, fmi2Real t) {
    cf_inst *s = (cf_inst *)c;
    if (!allowed(s, "fmi2SetTime", M_EVENT | M_CONT)) return fmi2Error;
    s->time = t;
    return fmi2OK;
}
fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx) {
    cf_inst *s = (cf_inst *)c;
    if (!allowed(s, "fmi2SetContinuousStates", M_CONT)) return fmi2Error;
    if (nx != CF_NX) return fmi2Error;
#if CF_NX > 0
    m_set_x(s, x);
#else
    (void)x;
#endif
    return fmi2OK;
}
fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real dx[], size_t nx) {
    cf_inst *s = (cf_inst *)c;
    if (!allowed(s, "fmi2GetDerivatives", M_EVENT | M_CONT | M_TERM)) return fmi2Error;
    if (nx != CF_NX) return fmi2Error;
#if CF_NX > 0
    m_derivatives(s, dx);
#else
    (void)dx;
#endif
    return fmi2OK;
}
fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real z[], size_t nz) {
    cf_inst *s = (cf_inst *)c;
    if (!allowed(s, "fmi2GetEventIndicators", M_INIT | M_EVENT | M_CONT | M_TERM)) return fmi2Error;
    if (nz != CF_NZ) return fmi2Error;
#if CF_NZ > 0
    m_z(s, z);
#else
    (void)z;
#endif
    return fmi2OK;
}
fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx) {
    cf_inst *s = (cf_inst *)c;
    if (!allowed(s, "fmi2GetContinuousStates", M_INIT | M_EVENT | M_CONT | M_TERM)) return fmi2Error;
    if (nx != CF_NX) return fmi2Error;
#if CF_NX > 0
    m_get_x(s, x);
#else
    (void)x;
#endif
    return fmi2OK;
}
fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real xn[], size_t nx) {
    (void)c;
    for (size_t i = 0; i < nx; i++) xn[i] = 1.0;
    return fmi2OK;
}

/* Co-simulation */
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    (void)vr; (void)nvr; (void)order; (void)value;
    UNSUPPORTED2("fmi2SetRealInputDerivatives")
}
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[]) {
    (void)vr; (void)nvr; (void)order; (void)value;
    UNSUPPORTED2("fmi2GetRealOutputDerivatives")
}
fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSet) {
    (void)noSet;
    cf_inst *s = (cf_inst *)c;
    if (!allowed(s, "fmi2DoStep", M_STEP)) return fmi2Error;
    if (fabs(t - s->time) > 1e-9 * (1.0 + fabs(t))) {
        cf_log(s, 3, "fmi2DoStep: currentCommunicationPoint %.17g != model time %.17g", t, s->time);
        return fmi2Error;
    }
    double reached;
    int term = cs_do_step(s, t, h, &reached);
    s->last_successful_time = reached;
    s->terminated = term;
    if (term) {
        cf_log(s, 0, "the model requested termination at t = %g s", reached);
        return fmi2Discard;
    }
    return fmi2OK;
}
fmi2Status fmi2CancelStep(fmi2Component c) { UNSUPPORTED2("fmi2CancelStep") }
fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind k, fmi2Status *v) {
    (void)k; (void)v; UNSUPPORTED2("fmi2GetStatus")
}
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind k, fmi2Real *v) {
    if (k == fmi2LastSuccessfulTime) {
        *v = ((cf_inst *)c)->last_successful_time;
        return fmi2OK;
    }
    UNSUPPORTED2("fmi2GetRealStatus")
}
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind k, fmi2Integer *v) {
    (void)k; (void)v; UNSUPPORTED2("fmi2GetIntegerStatus")
}
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind k, fmi2Boolean *v) {
    if (k == fmi2Terminated) {
        *v = ((cf_inst *)c)->terminated ? fmi2True : fmi2False;
        return fmi2OK;
    }
    UNSUPPORTED2("fmi2GetBooleanStatus")
}
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind k, fmi2String *v) {
    (void)k; (void)v; UNSUPPORTED2("fmi2GetStringStatus")
}

/* ======================================================================================= */
#else /* FMI 3 */

const char *fmi3GetVersion(void) { return fmi3Version; }
fmi3Status fmi3SetDebugLogging(fmi3Instance c, fmi3Boolean on, size_t n, const fmi3String cat[]) {
    (void)n; (void)cat;
    ((cf_inst *)c)->logging = on;
    return fmi3OK;
}

static cf_inst *inst3(fmi3String name, int me, fmi3String resources, fmi3InstanceEnvironment env,
                      fmi3LogMessageCallback log) {
    cf_inst *c = new_inst(name, me);
    if (!c) return NULL;
    c->logger = (void *)log;
    c->env = env;
    if (resources) {
        snprintf(c->resources, sizeof c->resources, "%s", resources);
        size_t k = strlen(c->resources);
        if (k && c->resources[k - 1] != '/' && k + 1 < sizeof c->resources) {
            c->resources[k] = '/';
            c->resources[k + 1] = 0;
        }
    }
    if (m_instantiated(c)) {
        free(c->d);
        free(c);
        return NULL;
    }
    return c;
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String name, fmi3String token, fmi3String resources,
                                          fmi3Boolean visible, fmi3Boolean logging, fmi3InstanceEnvironment env,
                                          fmi3LogMessageCallback log) {
    (void)token; (void)visible; (void)logging;
    return inst3(name, 1, resources, env, log);
}
fmi3Instance fmi3InstantiateCoSimulation(fmi3String name, fmi3String token, fmi3String resources,
                                         fmi3Boolean visible, fmi3Boolean logging, fmi3Boolean eventModeUsed,
                                         fmi3Boolean earlyReturnAllowed, const fmi3ValueReference req[], size_t nreq,
                                         fmi3InstanceEnvironment env, fmi3LogMessageCallback log,
                                         fmi3IntermediateUpdateCallback iu) {
    (void)token; (void)visible; (void)logging; (void)earlyReturnAllowed; (void)req; (void)nreq; (void)iu;
    if (eventModeUsed) {
        if (log) log(env, fmi3Error, "logStatusError", "event mode is not supported by this model");
        return NULL;
    }
    return inst3(name, 0, resources, env, log);
}
fmi3Instance fmi3InstantiateScheduledExecution(fmi3String name, fmi3String token, fmi3String resources,
                                               fmi3Boolean visible, fmi3Boolean logging,
                                               fmi3InstanceEnvironment env, fmi3LogMessageCallback log,
                                               fmi3ClockUpdateCallback cu, fmi3LockPreemptionCallback lp,
                                               fmi3UnlockPreemptionCallback up) {
    (void)name; (void)token; (void)resources; (void)visible; (void)logging; (void)env; (void)log; (void)cu;
    (void)lp; (void)up;
    return NULL;
}
void fmi3FreeInstance(fmi3Instance c) {
    if (!c) return;
    free(((cf_inst *)c)->d);
    free(c);
}

fmi3Status fmi3EnterInitializationMode(fmi3Instance c, fmi3Boolean tolDef, fmi3Float64 tol, fmi3Float64 t0,
                                       fmi3Boolean stopDef, fmi3Float64 stop) {
    (void)tolDef; (void)tol; (void)stopDef; (void)stop;
    cf_inst *s = (cf_inst *)c;
    if (!allowed(s, "fmi3EnterInitializationMode", M_INST)) return fmi3Error;
    s->time = s->start_time = t0;
    s->mode = M_INIT;
    return fmi3OK;
}
fmi3Status fmi3ExitInitializationMode(fmi3Instance c) {
    cf_inst *s = (cf_inst *)c;
    if (!allowed(s, "fmi3ExitInitializationMode", M_INIT)) return fmi3Error;
    event_iteration_init(s);
    store_z(s);
    s->mode = s->me ? M_EVENT : M_STEP;
    return fmi3OK;
}
fmi3Status fmi3EnterEventMode(fmi3Instance c) {
    cf_inst *s = (cf_inst *)c;
    if (!allowed(s, "fmi3EnterEventMode", M_EVENT | M_CONT)) return fmi3Error;
    if (!s->me) {
        cf_log(s, 3, "fmi3EnterEventMode: event mode is not supported in co-simulation");
        return fmi3Error;
    }
    s->mode = M_EVENT;
    return fmi3OK;
}
fmi3Status fmi3Terminate(fmi3Instance c) {
    cf_inst *s = (cf_inst *)c;
    if (!allowed(s, "fmi3Terminate", M_EVENT | M_CONT | M_STEP | M_TERM)) return fmi3Error;
    s->mode = M_TERM;
    return fmi3OK;
}
fmi3Status fmi3Reset(fmi3Instance c) {
    cf_inst *s = (cf_inst *)c;
    memset(s->d, 0, sizeof(struct cf_data));
    s->mode = M_INST;
    s->time = 0;
    m_start(s);
    return m_instantiated(s) ? fmi3Error : fmi3OK;
}

#define GET_MODES3 (M_INIT | M_EVENT | M_CONT | M_STEP | M_TERM)
#define SET_MODES3 (M_INST | M_INIT | M_EVENT | M_CONT | M_STEP)

static fmi3Status get3(cf_inst *s, const char *fn, cf_type t, const fmi3ValueReference vr[], size_t nvr,
                       void *values, size_t nValues) {
    if (!allowed(s, fn, GET_MODES3)) return fmi3Error;
    size_t i = 0;
    for (size_t k = 0; k < nvr; k++) {
        if (i >= nValues + 1024) return fmi3Error;
        if (m_get(s, t, vr[k], values, &i)) {
            cf_log(s, 3, "%s: unknown value reference %u for this type", fn, vr[k]);
            return fmi3Error;
        }
        if (i > nValues) {
            cf_log(s, 3, "%s: nValues = %zu is too small (value reference %u needs more)", fn, nValues, vr[k]);
            return fmi3Error;
        }
    }
    if (i != nValues) {
        cf_log(s, 3, "%s: expected nValues = %zu but was %zu", fn, i, nValues);
        return fmi3Error;
    }
    return fmi3OK;
}
static fmi3Status set3(cf_inst *s, const char *fn, cf_type t, const fmi3ValueReference vr[], size_t nvr,
                       const void *values, size_t nValues) {
    if (!allowed(s, fn, SET_MODES3)) return fmi3Error;
    size_t i = 0;
    for (size_t k = 0; k < nvr; k++) {
        if (s->me && s->mode == M_CONT && (t != T_F64 || m_discrete(vr[k]))) {
            cf_log(s, 3, "%s: value reference %u is discrete: set it in event mode", fn, vr[k]);
            return fmi3Error;
        }
        if (m_size(t, vr[k]) + i > nValues) {
            cf_log(s, 3, "%s: nValues = %zu is too small (value reference %u needs more)", fn, nValues, vr[k]);
            return fmi3Error;
        }
        int rc = m_set(s, t, vr[k], values, &i);
        if (rc) {
            cf_log(s, 3, "%s: value reference %u cannot be set (%s)", fn, vr[k], rc == 2 ? "not settable" : "unknown");
            return fmi3Error;
        }
    }
    if (i != nValues) {
        cf_log(s, 3, "%s: expected nValues = %zu but was %zu", fn, i, nValues);
        return fmi3Error;
    }
    return fmi3OK;
}

#define GETSET3(NAME, T, CTYPE)                                                                              \
    fmi3Status fmi3Get##NAME(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, CTYPE values[],      \
                             size_t nValues) {                                                               \
        return get3((cf_inst *)c, "fmi3Get" #NAME, T, vr, nvr, (void *)values, nValues);                     \
    }                                                                                                        \
    fmi3Status fmi3Set##NAME(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, const CTYPE values[], \
                             size_t nValues) {                                                               \
        return set3((cf_inst *)c, "fmi3Set" #NAME, T, vr, nvr, (const void *)values, nValues);               \
    }
GETSET3(Float64, T_F64, fmi3Float64)
GETSET3(Float32, T_F32, fmi3Float32)
GETSET3(Int8, T_I8, fmi3Int8)
GETSET3(UInt8, T_U8, fmi3UInt8)
GETSET3(Int16, T_I16, fmi3Int16)
GETSET3(UInt16, T_U16, fmi3UInt16)
GETSET3(Int32, T_I32, fmi3Int32)
GETSET3(UInt32, T_U32, fmi3UInt32)
GETSET3(Int64, T_I64, fmi3Int64)
GETSET3(UInt64, T_U64, fmi3UInt64)
GETSET3(Boolean, T_BOOL, fmi3Boolean)
GETSET3(String, T_STR, fmi3String)

fmi3Status fmi3GetBinary(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, size_t sizes[],
                         fmi3Binary values[], size_t nValues) {
    (void)vr; (void)nvr; (void)sizes; (void)values; (void)nValues;
    cf_log((cf_inst *)c, 3, "fmi3GetBinary: no Binary variables");
    return fmi3Error;
}
fmi3Status fmi3SetBinary(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, const size_t sizes[],
                         const fmi3Binary values[], size_t nValues) {
    (void)vr; (void)nvr; (void)sizes; (void)values; (void)nValues;
    cf_log((cf_inst *)c, 3, "fmi3SetBinary: no Binary variables");
    return fmi3Error;
}

#define UNSUPPORTED3(fn)                                                \
    cf_log((cf_inst *)c, 3, "%s is not supported by this model", fn); \
    return fmi3Error;

fmi3Status fmi3GetClock(fmi3Instance c, const fmi3ValueReference vr[], size_t n, fmi3Clock v[]) {
    (void)vr; (void)n; (void)v; UNSUPPORTED3("fmi3GetClock")
}
fmi3Status fmi3SetClock(fmi3Instance c, const fmi3ValueReference vr[], size_t n, const fmi3Clock v[]) {
    (void)vr; (void)n; (void)v; UNSUPPORTED3("fmi3SetClock")
}
fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance c, fmi3ValueReference vr, size_t *n) {
    (void)vr; (void)n; UNSUPPORTED3("fmi3GetNumberOfVariableDependencies")
}
fmi3Status fmi3GetVariableDependencies(fmi3Instance c, fmi3ValueReference d, size_t ei[], fmi3ValueReference i[],
                                       size_t ii[], fmi3DependencyKind k[], size_t n) {
    (void)d; (void)ei; (void)i; (void)ii; (void)k; (void)n; UNSUPPORTED3("fmi3GetVariableDependencies")
}
fmi3Status fmi3GetFMUState(fmi3Instance c, fmi3FMUState *st) { (void)st; UNSUPPORTED3("fmi3GetFMUState") }
fmi3Status fmi3SetFMUState(fmi3Instance c, fmi3FMUState st) { (void)st; UNSUPPORTED3("fmi3SetFMUState") }
fmi3Status fmi3FreeFMUState(fmi3Instance c, fmi3FMUState *st) { (void)st; UNSUPPORTED3("fmi3FreeFMUState") }
fmi3Status fmi3SerializedFMUStateSize(fmi3Instance c, fmi3FMUState st, size_t *n) {
    (void)st; (void)n; UNSUPPORTED3("fmi3SerializedFMUStateSize")
}
fmi3Status fmi3SerializeFMUState(fmi3Instance c, fmi3FMUState st, fmi3Byte b[], size_t n) {
    (void)st; (void)b; (void)n; UNSUPPORTED3("fmi3SerializeFMUState")
}
fmi3Status fmi3DeserializeFMUState(fmi3Instance c, const fmi3Byte b[], size_t n, fmi3FMUState *st) {
    (void)st; (void)b; (void)n; UNSUPPORTED3("fmi3DeserializeFMUState")
}
fmi3Status fmi3GetDirectionalDerivative(fmi3Instance c, const fmi3ValueReference u[], size_t nu,
                                        const fmi3ValueReference k[], size_t nk, const fmi3Float64 s[], size_t ns,
                                        fmi3Float64 r[], size_t nr) {
    (void)u; (void)nu; (void)k; (void)nk; (void)s; (void)ns; (void)r; (void)nr;
    UNSUPPORTED3("fmi3GetDirectionalDerivative")
}
fmi3Status fmi3GetAdjointDerivative(fmi3Instance c, const fmi3ValueReference u[], size_t nu,
                                    const fmi3ValueReference k[], size_t nk, const fmi3Float64 s[], size_t ns,
                                    fmi3Float64 r[], size_t nr) {
    (void)u; (void)nu; (void)k; (void)nk; (void)s; (void)ns; (void)r; (void)nr;
    UNSUPPORTED3("fmi3GetAdjointDerivative")
}
fmi3Status fmi3EnterConfigurationMode(fmi3Instance c) { UNSUPPORTED3("fmi3EnterConfigurationMode") }
fmi3Status fmi3ExitConfigurationMode(fmi3Instance c) { UNSUPPORTED3("fmi3ExitConfigurationMode") }
fmi3Status fmi3GetIntervalDecimal(fmi3Instance c, const fmi3ValueReference vr[], size_t n, fmi3Float64 i[],
                                  fmi3IntervalQualifier q[]) {
    (void)vr; (void)n; (void)i; (void)q; UNSUPPORTED3("fmi3GetIntervalDecimal")
}
fmi3Status fmi3GetIntervalFraction(fmi3Instance c, const fmi3ValueReference vr[], size_t n, fmi3UInt64 a[],
                                   fmi3UInt64 b[], fmi3IntervalQualifier q[]) {
    (void)vr; (void)n; (void)a; (void)b; (void)q; UNSUPPORTED3("fmi3GetIntervalFraction")
}
fmi3Status fmi3GetShiftDecimal(fmi3Instance c, const fmi3ValueReference vr[], size_t n, fmi3Float64 s[]) {
    (void)vr; (void)n; (void)s; UNSUPPORTED3("fmi3GetShiftDecimal")
}
fmi3Status fmi3GetShiftFraction(fmi3Instance c, const fmi3ValueReference vr[], size_t n, fmi3UInt64 a[],
                                fmi3UInt64 b[]) {
    (void)vr; (void)n; (void)a; (void)b; UNSUPPORTED3("fmi3GetShiftFraction")
}
fmi3Status fmi3SetIntervalDecimal(fmi3Instance c, const fmi3ValueReference vr[], size_t n, const fmi3Float64 i[]) {
    (void)vr; (void)n; (void)i; UNSUPPORTED3("fmi3SetIntervalDecimal")
}
fmi3Status fmi3SetIntervalFraction(fmi3Instance c, const fmi3ValueReference vr[], size_t n, const fmi3UInt64 a[],
                                   const fmi3UInt64 b[]) {
    (void)vr; (void)n; (void)a; (void)b; UNSUPPORTED3("fmi3SetIntervalFraction")
}
fmi3Status fmi3SetShiftDecimal(fmi3Instance c, const fmi3ValueReference vr[], size_t n, const fmi3Float64 s[]) {
    (void)vr; (void)n; (void)s; UNSUPPORTED3("fmi3SetShiftDecimal")
}
fmi3Status fmi3SetShiftFraction(fmi3Instance c, const fmi3ValueReference vr[], size_t n, const fmi3UInt64 a[],
                                const fmi3UInt64 b[]) {
    (void)vr; (void)n; (void)a; (void)b; UNSUPPORTED3("fmi3SetShiftFraction")
}
fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance c) { UNSUPPORTED3("fmi3EvaluateDiscreteStates") }
fmi3Status fmi3UpdateDiscreteStates(fmi3Instance c, fmi3Boolean *need, fmi3Boolean *term, fmi3Boolean *nomChanged,
                                    fmi3Boolean *valChanged, fmi3Boolean *nextDef, fmi3Float64 *next) {
    cf_inst *s = (cf_inst *)c;
    if (!allowed(s, "fmi3UpdateDiscreteStates", M_EVENT)) return fmi3Error;
    bool time_event = s->ev.next_event_defined && s->time >= s->ev.next_event_time - 1e-12;
    s->ev.new_discrete_needed = false;
    s->ev.states_changed = false;
    m_event(s, time_event);
    store_z(s);
    *need = s->ev.new_discrete_needed;
    *term = s->ev.terminate;
    *nomChanged = fmi3False;
    *valChanged = s->ev.states_changed;
    *nextDef = s->ev.next_event_defined;
    *next = s->ev.next_event_time;
    return fmi3OK;
}
fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance c) {
    cf_inst *s = (cf_inst *)c;
    if (!allowed(s, "fmi3EnterContinuousTimeMode", M_EVENT)) return fmi3Error;
    s->mode = M_CONT;
    return fmi3OK;
}
fmi3Status fmi3CompletedIntegratorStep(fmi3Instance c, fmi3Boolean noSet, fmi3Boolean *enterEvent,
                                       fmi3Boolean *terminate) {
    (void)noSet;
    cf_inst *s = (cf_inst *)c;
    if (!allowed(s, "fmi3CompletedIntegratorStep", M_CONT)) return fmi3Error;
    *enterEvent = m_step_event(s);
    *terminate = fmi3False;
    return fmi3OK;
}
fmi3Status fmi3SetTime(fmi3Instance c, fmi3Float64 t) {
    cf_inst *s = (cf_inst *)c;
    if (!allowed(s, "fmi3SetTime", M_EVENT | M_CONT)) return fmi3Error;
    s->time = t;
    return fmi3OK;
}
fmi3Status fmi3SetContinuousStates(fmi3Instance c, const fmi3Float64 x[], size_t nx) {
    cf_inst *s = (cf_inst *)c;
    if (!allowed(s, "fmi3SetContinuousStates", M_CONT)) return fmi3Error;
    if (nx != CF_NX) return fmi3Error;
#if CF_NX > 0
    m_set_x(s, x);
#else
    (void)x;
#endif
    return fmi3OK;
}
fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance c, fmi3Float64 dx[], size_t nx) {
    cf_inst *s = (cf_inst *)c;
    if (!allowed(s, "fmi3GetContinuousStateDerivatives", M_INIT | M_EVENT | M_CONT | M_TERM)) return fmi3Error;
    if (nx != CF_NX) return fmi3Error;
#if CF_NX > 0
    m_derivatives(s, dx);
#else
    (void)dx;
#endif
    return fmi3OK;
}
fmi3Status fmi3GetEventIndicators(fmi3Instance c, fmi3Float64 z[], size_t nz) {
    cf_inst *s = (cf_inst *)c;
    if (!allowed(s, "fmi3GetEventIndicators", M_INIT | M_EVENT | M_CONT | M_TERM)) return fmi3Error;
    if (nz != CF_NZ) return fmi3Error;
#if CF_NZ > 0
    m_z(s, z);
#else
    (void)z;
#endif
    return fmi3OK;
}
fmi3Status fmi3GetContinuousStates(fmi3Instance c, fmi3Float64 x[], size_t nx) {
    cf_inst *s = (cf_inst *)c;
    if (!allowed(s, "fmi3GetContinuousStates", M_INIT | M_EVENT | M_CONT | M_TERM)) return fmi3Error;
    if (nx != CF_NX) return fmi3Error;
#if CF_NX > 0
    m_get_x(s, x);
#else
    (void)x;
#endif
    return fmi3OK;
}
fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance c, fmi3Float64 xn[], size_t nx) {
    (void)c;
    for (size_t i = 0; i < nx; i++) xn[i] = 1.0;
    return fmi3OK;
}
fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance c, size_t *n) {
    (void)c;
    *n = CF_NZ;
    return fmi3OK;
}
fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance c, size_t *n) {
    (void)c;
    *n = CF_NX;
    return fmi3OK;
}
fmi3Status fmi3EnterStepMode(fmi3Instance c) { UNSUPPORTED3("fmi3EnterStepMode") }
fmi3Status fmi3GetOutputDerivatives(fmi3Instance c, const fmi3ValueReference vr[], size_t n, const fmi3Int32 o[],
                                    fmi3Float64 v[], size_t nv) {
    (void)vr; (void)n; (void)o; (void)v; (void)nv; UNSUPPORTED3("fmi3GetOutputDerivatives")
}
fmi3Status fmi3DoStep(fmi3Instance c, fmi3Float64 t, fmi3Float64 h, fmi3Boolean noSet, fmi3Boolean *eventNeeded,
                      fmi3Boolean *terminate, fmi3Boolean *early, fmi3Float64 *last) {
    (void)noSet;
    cf_inst *s = (cf_inst *)c;
    if (!allowed(s, "fmi3DoStep", M_STEP)) return fmi3Error;
    if (fabs(t - s->time) > 1e-9 * (1.0 + fabs(t))) {
        cf_log(s, 3, "fmi3DoStep: currentCommunicationPoint %.17g != model time %.17g", t, s->time);
        return fmi3Error;
    }
    double reached;
    int term = cs_do_step(s, t, h, &reached);
    *eventNeeded = fmi3False;
    *terminate = term ? fmi3True : fmi3False;
    *early = fmi3False;
    *last = reached;
    if (term) cf_log(s, 0, "the model requested termination at t = %g s", reached);
    return fmi3OK;
}
fmi3Status fmi3ActivateModelPartition(fmi3Instance c, fmi3ValueReference vr, fmi3Float64 t) {
    (void)vr; (void)t; UNSUPPORTED3("fmi3ActivateModelPartition")
}

#endif
