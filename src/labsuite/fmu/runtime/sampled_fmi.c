/*
 * sampled_fmi.c - FMI 2.0 / 3.0 Co-Simulation glue of labsuite's sampled and source FMUs (Real variables only).
 *
 * Build: cc -O2 -fPIC -shared -DLS_FMI=2|3 -DLS_MODEL_FILE='"sampled_delayed_pi.c"' sampled_fmi.c -lm
 * Every FMI function of the standard is exported (importers load them all); Model Exchange, FMU states and
 * derivatives return Error with a logged reason. Calls are checked against the lifecycle mode.
 */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "sampled_model.h"

#if LS_FMI == 2
#include "fmi2Functions.h"
#else
#include "fmi3Functions.h"
#endif

enum { M_INST = 1, M_INIT = 2, M_STEP = 16, M_TERM = 32 };

static void ls_log(ls_inst *c, int status, const char *fmt, ...) {
    char buf[1024];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(buf, sizeof buf, fmt, ap);
    va_end(ap);
    if (!c || !c->logger) return;
#if LS_FMI == 2
    /* the message is a printf format: '%' doubled, no varargs (importers that do not format still get the text) */
    char esc[2048];
    size_t k = 0;
    for (const char *p = buf; *p && k + 2 < sizeof esc; p++) {
        if (*p == '%') esc[k++] = '%';
        esc[k++] = *p;
    }
    esc[k] = 0;
    ((fmi2CallbackLogger)c->logger)(c->env, c->name, (fmi2Status)status, status > 1 ? "logStatusError" : "logCalls",
                                    esc);
#else
    ((fmi3LogMessageCallback)c->logger)(c->env, (fmi3Status)status, status > 1 ? "logStatusError" : "logCalls", buf);
#endif
}

#include LS_MODEL_FILE

static int allowed(ls_inst *c, const char *fn, int modes) {
    if (!c) return 0;
    if (!(c->mode & modes)) {
        ls_log(c, 3, "%s: not allowed in the current state (%d)", fn, c->mode);
        return 0;
    }
    return 1;
}

static ls_inst *new_inst(const char *name, void *logger, void *env) {
    ls_inst *c = (ls_inst *)calloc(1, sizeof(ls_inst));
    if (!c) return NULL;
    snprintf(c->name, sizeof c->name, "%s", name ? name : "");
    c->logger = logger;
    c->env = env;
    c->mode = M_INST;
    memcpy(c->v, ls_start, sizeof c->v);
    return c;
}

static void free_inst(ls_inst *c) {
    if (!c) return;
    m_free(c);
    free(c);
}

static int exit_init(ls_inst *c) {
    char msg[512] = "";
    if (m_init(c, msg, sizeof msg)) {
        ls_log(c, 3, "ExitInitializationMode: %s", msg);
        return 1;
    }
    c->mode = M_STEP;
    return 0;
}

static int get_real(ls_inst *c, const char *fn, const unsigned *vr, size_t nvr, double *value) {
    if (!allowed(c, fn, M_INIT | M_STEP | M_TERM)) return 1;
    for (size_t k = 0; k < nvr; k++) {
        if (vr[k] >= LS_NV) {
            ls_log(c, 3, "%s: unknown value reference %u", fn, vr[k]);
            return 1;
        }
    }
    c->v[0] = c->time;
    m_outputs(c);
    for (size_t k = 0; k < nvr; k++) value[k] = c->v[vr[k]];
    return 0;
}

static int set_real(ls_inst *c, const char *fn, const unsigned *vr, size_t nvr, const double *value) {
    if (!allowed(c, fn, M_INST | M_INIT | M_STEP)) return 1;
    for (size_t k = 0; k < nvr; k++) {
        if (vr[k] >= LS_NV) {
            ls_log(c, 3, "%s: unknown value reference %u", fn, vr[k]);
            return 1;
        }
        int cz = ls_causality[vr[k]];
        if (cz == LS_INDEPENDENT || cz == LS_OUTPUT || (cz == LS_FIXED && c->mode == M_STEP)) {
            ls_log(c, 3, "%s: value reference %u cannot be set now (%s)", fn, vr[k],
                   cz == LS_FIXED ? "a fixed parameter, only before the end of initialization" : "not settable");
            return 1;
        }
        if (!isfinite(value[k]) && cz != LS_FIXED && cz != LS_TUNABLE) {
            ls_log(c, 3, "%s: value reference %u: non-finite input %g", fn, vr[k], value[k]);
            return 1;
        }
    }
    for (size_t k = 0; k < nvr; k++) c->v[vr[k]] = value[k];
    return 0;
}

static int do_step(ls_inst *c, const char *fn, double t, double h) {
    if (!allowed(c, fn, M_STEP)) return 1;
    if (fabs(t - c->time) > 1e-9 * (1.0 + fabs(t))) {
        ls_log(c, 3, "%s: currentCommunicationPoint %.17g != the FMU's time %.17g", fn, t, c->time);
        return 1;
    }
    if (!(h > 0)) {
        ls_log(c, 3, "%s: communicationStepSize %g must be > 0", fn, h);
        return 1;
    }
    m_advance(c, t, h);
    c->time = t + h;
    return 0;
}

/* ======================================================================================= */
#if LS_FMI == 2

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }
fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cat[]) {
    (void)n; (void)cat;
    ((ls_inst *)c)->logging = on;
    return fmi2OK;
}
fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String resources,
                              const fmi2CallbackFunctions *cb, fmi2Boolean visible, fmi2Boolean logging) {
    (void)resources; (void)visible; (void)logging;
    void *logger = cb ? (void *)cb->logger : NULL;
    void *env = cb ? cb->componentEnvironment : NULL;
    if (type != fmi2CoSimulation) {
        if (logger) cb->logger(env, name, fmi2Error, "logStatusError", "only Co-Simulation is provided");
        return NULL;
    }
    if (guid && strcmp(guid, LS_TOKEN) != 0) {
        if (logger) cb->logger(env, name, fmi2Error, "logStatusError", "GUID %s does not match %s", guid, LS_TOKEN);
        return NULL;
    }
    return new_inst(name, logger, env);
}
void fmi2FreeInstance(fmi2Component c) { free_inst((ls_inst *)c); }
fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tolDef, fmi2Real tol, fmi2Real t0, fmi2Boolean stopDef,
                               fmi2Real stop) {
    (void)tolDef; (void)tol; (void)stopDef; (void)stop;
    ls_inst *s = (ls_inst *)c;
    if (!allowed(s, "fmi2SetupExperiment", M_INST)) return fmi2Error;
    s->time = s->t0 = t0;
    return fmi2OK;
}
fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    ls_inst *s = (ls_inst *)c;
    if (!allowed(s, "fmi2EnterInitializationMode", M_INST)) return fmi2Error;
    s->mode = M_INIT;
    return fmi2OK;
}
fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    ls_inst *s = (ls_inst *)c;
    if (!allowed(s, "fmi2ExitInitializationMode", M_INIT)) return fmi2Error;
    return exit_init(s) ? fmi2Error : fmi2OK;
}
fmi2Status fmi2Terminate(fmi2Component c) {
    ls_inst *s = (ls_inst *)c;
    if (!allowed(s, "fmi2Terminate", M_STEP | M_TERM)) return fmi2Error;
    s->mode = M_TERM;
    return fmi2OK;
}
fmi2Status fmi2Reset(fmi2Component c) {
    ls_inst *s = (ls_inst *)c;
    if (!s) return fmi2Error;
    m_free(s);
    s->mode = M_INST;
    s->time = s->t0 = 0.0;
    memcpy(s->v, ls_start, sizeof s->v);
    return fmi2OK;
}
fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
    return get_real((ls_inst *)c, "fmi2GetReal", vr, nvr, value) ? fmi2Error : fmi2OK;
}
fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]) {
    return set_real((ls_inst *)c, "fmi2SetReal", vr, nvr, value) ? fmi2Error : fmi2OK;
}
#define NOVARS2(NAME, T)                                                                                  \
    fmi2Status fmi2Get##NAME(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, T value[]) {     \
        (void)vr; (void)value;                                                                            \
        if (nvr == 0) return fmi2OK;                                                                      \
        ls_log((ls_inst *)c, 3, "fmi2Get" #NAME ": this FMU has no " #NAME " variables");                \
        return fmi2Error;                                                                                 \
    }                                                                                                     \
    fmi2Status fmi2Set##NAME(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const T value[]) { \
        (void)vr; (void)value;                                                                            \
        if (nvr == 0) return fmi2OK;                                                                      \
        ls_log((ls_inst *)c, 3, "fmi2Set" #NAME ": this FMU has no " #NAME " variables");                \
        return fmi2Error;                                                                                 \
    }
NOVARS2(Integer, fmi2Integer)
NOVARS2(Boolean, fmi2Boolean)
NOVARS2(String, fmi2String)

#define UNSUPPORTED2(fn)                                                  \
    ls_log((ls_inst *)c, 3, "%s is not supported by this FMU", fn); \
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
                                        const fmi2ValueReference z[], size_t nz, const fmi2Real dv[], fmi2Real dz[]) {
    (void)u; (void)nu; (void)z; (void)nz; (void)dv; (void)dz; UNSUPPORTED2("fmi2GetDirectionalDerivative")
}
fmi2Status fmi2EnterEventMode(fmi2Component c) { UNSUPPORTED2("fmi2EnterEventMode (Model Exchange)") }
fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *info) {
    (void)info; UNSUPPORTED2("fmi2NewDiscreteStates (Model Exchange)")
}
fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c) { UNSUPPORTED2("fmi2EnterContinuousTimeMode (Model Exchange)") }
fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean noSet, fmi2Boolean *enterEvent,
                                       fmi2Boolean *terminate) {
    (void)noSet; (void)enterEvent; (void)terminate; UNSUPPORTED2("fmi2CompletedIntegratorStep (Model Exchange)")
}
fmi2Status fmi2SetTime(fmi2Component c, fmi2Real t) { (void)t; UNSUPPORTED2("fmi2SetTime (Model Exchange)") }
fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx) {
    (void)x; (void)nx; UNSUPPORTED2("fmi2SetContinuousStates (Model Exchange)")
}
fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real dx[], size_t nx) {
    (void)dx; (void)nx; UNSUPPORTED2("fmi2GetDerivatives (Model Exchange)")
}
fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real z[], size_t nz) {
    (void)z; (void)nz; UNSUPPORTED2("fmi2GetEventIndicators (Model Exchange)")
}
fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx) {
    (void)x; (void)nx; UNSUPPORTED2("fmi2GetContinuousStates (Model Exchange)")
}
fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real xn[], size_t nx) {
    (void)xn; (void)nx; UNSUPPORTED2("fmi2GetNominalsOfContinuousStates (Model Exchange)")
}
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    (void)vr; (void)nvr; (void)order; (void)value; UNSUPPORTED2("fmi2SetRealInputDerivatives")
}
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[]) {
    (void)vr; (void)nvr; (void)order; (void)value; UNSUPPORTED2("fmi2GetRealOutputDerivatives")
}
fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSet) {
    (void)noSet;
    return do_step((ls_inst *)c, "fmi2DoStep", t, h) ? fmi2Error : fmi2OK;
}
fmi2Status fmi2CancelStep(fmi2Component c) { UNSUPPORTED2("fmi2CancelStep") }
fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind k, fmi2Status *v) {
    (void)k; (void)v; UNSUPPORTED2("fmi2GetStatus")
}
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind k, fmi2Real *v) {
    if (k == fmi2LastSuccessfulTime) {
        *v = ((ls_inst *)c)->time;
        return fmi2OK;
    }
    UNSUPPORTED2("fmi2GetRealStatus")
}
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind k, fmi2Integer *v) {
    (void)k; (void)v; UNSUPPORTED2("fmi2GetIntegerStatus")
}
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind k, fmi2Boolean *v) {
    if (k == fmi2Terminated) {
        *v = fmi2False;
        return fmi2OK;
    }
    UNSUPPORTED2("fmi2GetBooleanStatus")
}
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind k, fmi2String *v) {
    (void)k; (void)v; UNSUPPORTED2("fmi2GetStringStatus")
}

#else /* FMI 3 */

const char *fmi3GetVersion(void) { return fmi3Version; }
fmi3Status fmi3SetDebugLogging(fmi3Instance c, fmi3Boolean on, size_t n, const fmi3String cat[]) {
    (void)n; (void)cat;
    ((ls_inst *)c)->logging = on;
    return fmi3OK;
}
fmi3Instance fmi3InstantiateModelExchange(fmi3String name, fmi3String token, fmi3String resources,
                                          fmi3Boolean visible, fmi3Boolean logging, fmi3InstanceEnvironment env,
                                          fmi3LogMessageCallback log) {
    (void)token; (void)resources; (void)visible; (void)logging;
    (void)name;
    if (log) log(env, fmi3Error, "logStatusError", "only Co-Simulation is provided");
    return NULL;
}
fmi3Instance fmi3InstantiateCoSimulation(fmi3String name, fmi3String token, fmi3String resources,
                                         fmi3Boolean visible, fmi3Boolean logging, fmi3Boolean eventModeUsed,
                                         fmi3Boolean earlyReturnAllowed, const fmi3ValueReference req[], size_t nreq,
                                         fmi3InstanceEnvironment env, fmi3LogMessageCallback log,
                                         fmi3IntermediateUpdateCallback iu) {
    (void)resources; (void)visible; (void)logging; (void)earlyReturnAllowed; (void)req; (void)nreq; (void)iu;
    if (eventModeUsed) {
        if (log) log(env, fmi3Error, "logStatusError", "event mode is not supported by this FMU");
        return NULL;
    }
    if (token && strcmp(token, LS_TOKEN) != 0) {
        if (log) log(env, fmi3Error, "logStatusError", "instantiation token does not match");
        return NULL;
    }
    return new_inst(name, (void *)log, env);
}
fmi3Instance fmi3InstantiateScheduledExecution(fmi3String name, fmi3String token, fmi3String resources,
                                               fmi3Boolean visible, fmi3Boolean logging,
                                               fmi3InstanceEnvironment env, fmi3LogMessageCallback log,
                                               fmi3ClockUpdateCallback cu, fmi3LockPreemptionCallback lp,
                                               fmi3UnlockPreemptionCallback up) {
    (void)name; (void)token; (void)resources; (void)visible; (void)logging; (void)cu; (void)lp; (void)up;
    if (log) log(env, fmi3Error, "logStatusError", "only Co-Simulation is provided");
    return NULL;
}
void fmi3FreeInstance(fmi3Instance c) { free_inst((ls_inst *)c); }
fmi3Status fmi3EnterInitializationMode(fmi3Instance c, fmi3Boolean tolDef, fmi3Float64 tol, fmi3Float64 t0,
                                       fmi3Boolean stopDef, fmi3Float64 stop) {
    (void)tolDef; (void)tol; (void)stopDef; (void)stop;
    ls_inst *s = (ls_inst *)c;
    if (!allowed(s, "fmi3EnterInitializationMode", M_INST)) return fmi3Error;
    s->time = s->t0 = t0;
    s->mode = M_INIT;
    return fmi3OK;
}
fmi3Status fmi3ExitInitializationMode(fmi3Instance c) {
    ls_inst *s = (ls_inst *)c;
    if (!allowed(s, "fmi3ExitInitializationMode", M_INIT)) return fmi3Error;
    return exit_init(s) ? fmi3Error : fmi3OK;
}
#define UNSUPPORTED3(fn)                                                  \
    ls_log((ls_inst *)c, 3, "%s is not supported by this FMU", fn); \
    return fmi3Error;
fmi3Status fmi3EnterEventMode(fmi3Instance c) { UNSUPPORTED3("fmi3EnterEventMode") }
fmi3Status fmi3Terminate(fmi3Instance c) {
    ls_inst *s = (ls_inst *)c;
    if (!allowed(s, "fmi3Terminate", M_STEP | M_TERM)) return fmi3Error;
    s->mode = M_TERM;
    return fmi3OK;
}
fmi3Status fmi3Reset(fmi3Instance c) {
    ls_inst *s = (ls_inst *)c;
    if (!s) return fmi3Error;
    m_free(s);
    s->mode = M_INST;
    s->time = s->t0 = 0.0;
    memcpy(s->v, ls_start, sizeof s->v);
    return fmi3OK;
}
fmi3Status fmi3GetFloat64(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, fmi3Float64 values[],
                          size_t nValues) {
    if (nValues != nvr) {
        ls_log((ls_inst *)c, 3, "fmi3GetFloat64: nValues = %zu, expected %zu (scalars)", nValues, nvr);
        return fmi3Error;
    }
    return get_real((ls_inst *)c, "fmi3GetFloat64", vr, nvr, values) ? fmi3Error : fmi3OK;
}
fmi3Status fmi3SetFloat64(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, const fmi3Float64 values[],
                          size_t nValues) {
    if (nValues != nvr) {
        ls_log((ls_inst *)c, 3, "fmi3SetFloat64: nValues = %zu, expected %zu (scalars)", nValues, nvr);
        return fmi3Error;
    }
    return set_real((ls_inst *)c, "fmi3SetFloat64", vr, nvr, values) ? fmi3Error : fmi3OK;
}
#define NOVARS3(NAME, CTYPE)                                                                                  \
    fmi3Status fmi3Get##NAME(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, CTYPE values[],       \
                             size_t nValues) {                                                                \
        (void)vr; (void)values; (void)nValues;                                                                \
        if (nvr == 0) return fmi3OK;                                                                          \
        ls_log((ls_inst *)c, 3, "fmi3Get" #NAME ": this FMU has no " #NAME " variables");                    \
        return fmi3Error;                                                                                     \
    }                                                                                                         \
    fmi3Status fmi3Set##NAME(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, const CTYPE values[], \
                             size_t nValues) {                                                                \
        (void)vr; (void)values; (void)nValues;                                                                \
        if (nvr == 0) return fmi3OK;                                                                          \
        ls_log((ls_inst *)c, 3, "fmi3Set" #NAME ": this FMU has no " #NAME " variables");                    \
        return fmi3Error;                                                                                     \
    }
NOVARS3(Float32, fmi3Float32)
NOVARS3(Int8, fmi3Int8)
NOVARS3(UInt8, fmi3UInt8)
NOVARS3(Int16, fmi3Int16)
NOVARS3(UInt16, fmi3UInt16)
NOVARS3(Int32, fmi3Int32)
NOVARS3(UInt32, fmi3UInt32)
NOVARS3(Int64, fmi3Int64)
NOVARS3(UInt64, fmi3UInt64)
NOVARS3(Boolean, fmi3Boolean)
NOVARS3(String, fmi3String)
fmi3Status fmi3GetBinary(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, size_t sizes[],
                         fmi3Binary values[], size_t nValues) {
    (void)vr; (void)sizes; (void)values; (void)nValues;
    if (nvr == 0) return fmi3OK;
    UNSUPPORTED3("fmi3GetBinary")
}
fmi3Status fmi3SetBinary(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, const size_t sizes[],
                         const fmi3Binary values[], size_t nValues) {
    (void)vr; (void)sizes; (void)values; (void)nValues;
    if (nvr == 0) return fmi3OK;
    UNSUPPORTED3("fmi3SetBinary")
}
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
    (void)need; (void)term; (void)nomChanged; (void)valChanged; (void)nextDef; (void)next;
    UNSUPPORTED3("fmi3UpdateDiscreteStates (Model Exchange)")
}
fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance c) { UNSUPPORTED3("fmi3EnterContinuousTimeMode (Model Exchange)") }
fmi3Status fmi3CompletedIntegratorStep(fmi3Instance c, fmi3Boolean noSet, fmi3Boolean *enterEvent,
                                       fmi3Boolean *terminate) {
    (void)noSet; (void)enterEvent; (void)terminate; UNSUPPORTED3("fmi3CompletedIntegratorStep (Model Exchange)")
}
fmi3Status fmi3SetTime(fmi3Instance c, fmi3Float64 t) { (void)t; UNSUPPORTED3("fmi3SetTime (Model Exchange)") }
fmi3Status fmi3SetContinuousStates(fmi3Instance c, const fmi3Float64 x[], size_t nx) {
    (void)x; (void)nx; UNSUPPORTED3("fmi3SetContinuousStates (Model Exchange)")
}
fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance c, fmi3Float64 dx[], size_t nx) {
    (void)dx; (void)nx; UNSUPPORTED3("fmi3GetContinuousStateDerivatives (Model Exchange)")
}
fmi3Status fmi3GetEventIndicators(fmi3Instance c, fmi3Float64 z[], size_t nz) {
    (void)z; (void)nz; UNSUPPORTED3("fmi3GetEventIndicators (Model Exchange)")
}
fmi3Status fmi3GetContinuousStates(fmi3Instance c, fmi3Float64 x[], size_t nx) {
    (void)x; (void)nx; UNSUPPORTED3("fmi3GetContinuousStates (Model Exchange)")
}
fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance c, fmi3Float64 xn[], size_t nx) {
    (void)xn; (void)nx; UNSUPPORTED3("fmi3GetNominalsOfContinuousStates (Model Exchange)")
}
fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance c, size_t *n) {
    (void)c;
    *n = 0;
    return fmi3OK;
}
fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance c, size_t *n) {
    (void)c;
    *n = 0;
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
    ls_inst *s = (ls_inst *)c;
    int rc = do_step(s, "fmi3DoStep", t, h);
    *eventNeeded = fmi3False;
    *terminate = fmi3False;
    *early = fmi3False;
    *last = s->time;
    return rc ? fmi3Error : fmi3OK;
}
fmi3Status fmi3ActivateModelPartition(fmi3Instance c, fmi3ValueReference vr, fmi3Float64 t) {
    (void)vr; (void)t; UNSUPPORTED3("fmi3ActivateModelPartition")
}

#endif
