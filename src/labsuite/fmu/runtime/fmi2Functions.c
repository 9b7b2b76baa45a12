/*
 * fmi2Functions.c - FMI 2.0 ModelExchange + CoSimulation adapter over engine.c.
 * Every function checks the instance and the lifecycle mode, logs the reason of any error
 * through the importer's logger and returns fmi2Error instead of crashing.
 */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "engine.h"
#include "fmi2Functions.h"

#define INST(c) ((ls_instance *)(c))
#define CHECK(c, fn, modes)                                                                          \
    do {                                                                                             \
        if (!ls_valid(INST(c))) return fmi2Error;                                                    \
        if (!ls_allowed(INST(c), fn, modes)) return fmi2Error;                                       \
    } while (0)

/* The message is passed as the format string with every '%' doubled, so that importers that do not
 * expand the variadic arguments (e.g. ctypes callbacks) still see the text. */
static void fmi2_log(ls_instance *inst, ls_status status, const char *category, const char *message) {
    const fmi2CallbackFunctions *cb = (const fmi2CallbackFunctions *)inst->callbacks;
    char buf[2100];
    size_t i, k = 0;
    if (!cb || !cb->logger) return;
    for (i = 0; message[i] && k + 2 < sizeof buf; i++) {
        if (message[i] == '%') buf[k++] = '%';
        buf[k++] = message[i];
    }
    buf[k] = 0;
    cb->logger(cb->componentEnvironment, inst->name, (fmi2Status)status, category, buf);
}

static fmi2Status fail(ls_instance *inst, ls_status s) {
    (void)inst;
    return (fmi2Status)s;
}

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    size_t i;
    CHECK(c, "fmi2SetDebugLogging", LS_ANY_MODE);
    for (i = 0; i < nCategories; i++) {
        const char *k = categories ? categories[i] : NULL;
        if (!k || (strcmp(k, "logCalls") && strcmp(k, "logStatusWarning") && strcmp(k, "logStatusError"))) {
            ls_log(INST(c), LS_ERROR, "logStatusError", "fmi2SetDebugLogging: unknown log category '%s'",
                   k ? k : "(null)");
            return fmi2Error;
        }
    }
    INST(c)->logging_on = loggingOn ? 1 : 0;
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn) {
    ls_status status;
    ls_instance *inst;
    (void)fmuResourceLocation;
    (void)visible;
    if (!functions || !functions->logger) return NULL; /* nowhere to report anything */
    if (fmuType != fmi2ModelExchange && fmuType != fmi2CoSimulation) {
        functions->logger(functions->componentEnvironment, instanceName, fmi2Error, "logStatusError",
                          "fmi2Instantiate: unknown fmuType %d", (int)fmuType);
        return NULL;
    }
    inst = ls_instantiate(2, fmuType == fmi2CoSimulation ? LS_CO_SIMULATION : LS_MODEL_EXCHANGE, instanceName,
                          fmuGUID, fmi2_log, functions->componentEnvironment, functions,
                          functions->allocateMemory, functions->freeMemory, loggingOn ? 1 : 0, &status);
    return (fmi2Component)inst;
}

void fmi2FreeInstance(fmi2Component c) {
    if (!ls_valid(INST(c))) return;
    ls_free(INST(c));
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    ls_instance *inst = INST(c);
    (void)toleranceDefined;
    (void)tolerance;
    CHECK(c, "fmi2SetupExperiment", LS_INSTANTIATED);
    if (!isfinite(startTime) || (stopTimeDefined && !(stopTime >= startTime))) {
        ls_log(inst, LS_ERROR, "logStatusError", "fmi2SetupExperiment: bad start time %g / stop time %g", startTime,
               stopTime);
        return fmi2Error;
    }
    inst->start_time = startTime;
    inst->time = startTime;
    inst->stop_time_defined = stopTimeDefined ? 1 : 0;
    inst->stop_time = stopTime;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    CHECK(c, "fmi2EnterInitializationMode", LS_INSTANTIATED);
    INST(c)->mode = LS_INIT;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    ls_instance *inst = INST(c);
    CHECK(c, "fmi2ExitInitializationMode", LS_INIT);
    inst->xdot_valid = 0;
    if (ls_compute_derivatives(inst) != LS_OK) return fmi2Error;
    inst->mode = inst->kind == LS_CO_SIMULATION ? LS_STEP : LS_EVENT;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c) {
    CHECK(c, "fmi2Terminate", LS_EVENT | LS_CONT | LS_STEP | LS_ERROR_MODE);
    INST(c)->mode = LS_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c) {
    CHECK(c, "fmi2Reset", LS_ANY_MODE);
    ls_reset(INST(c));
    return fmi2OK;
}

#define GET_MODES (LS_INIT | LS_EVENT | LS_CONT | LS_STEP | LS_TERMINATED | LS_ERROR_MODE)

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
    CHECK(c, "fmi2GetReal", GET_MODES);
    return fail(INST(c), ls_get_real(INST(c), vr, nvr, value));
}

static fmi2Status no_variables(fmi2Component c, const char *fn, const fmi2ValueReference vr[], size_t nvr) {
    if (nvr == 0) return fmi2OK;
    ls_log(INST(c), LS_ERROR, "logStatusError", "%s: unknown value reference %u (this FMU has only Real variables)",
           fn, vr ? vr[0] : 0u);
    return fmi2Error;
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[]) {
    (void)value;
    CHECK(c, "fmi2GetInteger", GET_MODES);
    return no_variables(c, "fmi2GetInteger", vr, nvr);
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[]) {
    (void)value;
    CHECK(c, "fmi2GetBoolean", GET_MODES);
    return no_variables(c, "fmi2GetBoolean", vr, nvr);
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[]) {
    (void)value;
    CHECK(c, "fmi2GetString", GET_MODES);
    return no_variables(c, "fmi2GetString", vr, nvr);
}

#define SET_MODES (LS_INSTANTIATED | LS_INIT | LS_EVENT | LS_CONT | LS_STEP)

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]) {
    CHECK(c, "fmi2SetReal", SET_MODES);
    return fail(INST(c), ls_set_real(INST(c), vr, nvr, value));
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[]) {
    (void)value;
    CHECK(c, "fmi2SetInteger", SET_MODES);
    return no_variables(c, "fmi2SetInteger", vr, nvr);
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[]) {
    (void)value;
    CHECK(c, "fmi2SetBoolean", SET_MODES);
    return no_variables(c, "fmi2SetBoolean", vr, nvr);
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[]) {
    (void)value;
    CHECK(c, "fmi2SetString", SET_MODES);
    return no_variables(c, "fmi2SetString", vr, nvr);
}

#define STATE_MODES (LS_INSTANTIATED | LS_INIT | LS_EVENT | LS_CONT | LS_STEP | LS_TERMINATED | LS_ERROR_MODE)

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    CHECK(c, "fmi2GetFMUstate", STATE_MODES);
    return fail(INST(c), ls_state_get(INST(c), FMUstate));
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate) {
    CHECK(c, "fmi2SetFMUstate", STATE_MODES);
    return fail(INST(c), ls_state_set(INST(c), FMUstate));
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    CHECK(c, "fmi2FreeFMUstate", LS_ANY_MODE);
    return fail(INST(c), ls_state_free(INST(c), FMUstate));
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size) {
    (void)FMUstate;
    CHECK(c, "fmi2SerializedFMUstateSize", LS_ANY_MODE);
    if (!size) return fmi2Error;
    *size = ls_state_size();
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serializedState[], size_t size) {
    CHECK(c, "fmi2SerializeFMUstate", LS_ANY_MODE);
    return fail(INST(c), ls_state_serialize(INST(c), FMUstate, serializedState, size));
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size,
                                   fmi2FMUstate *FMUstate) {
    CHECK(c, "fmi2DeSerializeFMUstate", LS_ANY_MODE);
    return fail(INST(c), ls_state_deserialize(INST(c), serializedState, size, FMUstate));
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[], size_t nUnknown,
                                        const fmi2ValueReference vKnown_ref[], size_t nKnown,
                                        const fmi2Real dvKnown[], fmi2Real dvUnknown[]) {
    CHECK(c, "fmi2GetDirectionalDerivative", LS_INIT | LS_EVENT | LS_CONT | LS_STEP | LS_TERMINATED | LS_ERROR_MODE);
    return fail(INST(c), ls_directional_derivative(INST(c), vUnknown_ref, nUnknown, vKnown_ref, nKnown, dvKnown,
                                                   dvUnknown, 0));
}

/* ---------------------------------------------------------------- Model Exchange */

#define ME_CHECK(c, fn, modes)                                                                       \
    do {                                                                                             \
        if (!ls_valid(INST(c))) return fmi2Error;                                                    \
        if (INST(c)->kind != LS_MODEL_EXCHANGE) {                                                    \
            ls_log(INST(c), LS_ERROR, "logStatusError", "%s: only for ModelExchange instances", fn); \
            return fmi2Error;                                                                        \
        }                                                                                            \
        CHECK(c, fn, modes);                                                                         \
    } while (0)

fmi2Status fmi2EnterEventMode(fmi2Component c) {
    ME_CHECK(c, "fmi2EnterEventMode", LS_EVENT | LS_CONT);
    INST(c)->mode = LS_EVENT;
    return fmi2OK;
}

fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *eventInfo) {
    ME_CHECK(c, "fmi2NewDiscreteStates", LS_EVENT);
    if (!eventInfo) return fmi2Error;
    eventInfo->newDiscreteStatesNeeded = fmi2False;
    eventInfo->terminateSimulation = fmi2False;
    eventInfo->nominalsOfContinuousStatesChanged = fmi2False;
    eventInfo->valuesOfContinuousStatesChanged = fmi2False;
    eventInfo->nextEventTimeDefined = fmi2False;
    eventInfo->nextEventTime = 0.0;
    return fmi2OK;
}

fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c) {
    ME_CHECK(c, "fmi2EnterContinuousTimeMode", LS_EVENT);
    INST(c)->mode = LS_CONT;
    return fmi2OK;
}

fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi2Boolean *enterEventMode, fmi2Boolean *terminateSimulation) {
    (void)noSetFMUStatePriorToCurrentPoint;
    ME_CHECK(c, "fmi2CompletedIntegratorStep", LS_CONT);
    if (enterEventMode) *enterEventMode = fmi2False;
    if (terminateSimulation) *terminateSimulation = fmi2False;
    return fmi2OK;
}

fmi2Status fmi2SetTime(fmi2Component c, fmi2Real time) {
    ME_CHECK(c, "fmi2SetTime", LS_EVENT | LS_CONT);
    return fail(INST(c), ls_set_time(INST(c), time));
}

fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx) {
    ME_CHECK(c, "fmi2SetContinuousStates", LS_EVENT | LS_CONT);
    return fail(INST(c), ls_set_states(INST(c), x, nx));
}

fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real derivatives[], size_t nx) {
    ls_instance *inst = INST(c);
    ME_CHECK(c, "fmi2GetDerivatives", LS_INIT | LS_EVENT | LS_CONT | LS_TERMINATED | LS_ERROR_MODE);
    if (nx != LS_NX || !derivatives) {
        ls_log(inst, LS_ERROR, "logStatusError", "fmi2GetDerivatives: expected %d derivatives, got %zu", LS_NX, nx);
        return fmi2Error;
    }
    if (ls_compute_derivatives(inst) != LS_OK) return fmi2Error;
    memcpy(derivatives, inst->xdot, sizeof inst->xdot);
    return fmi2OK;
}

fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real eventIndicators[], size_t ni) {
    (void)eventIndicators;
    ME_CHECK(c, "fmi2GetEventIndicators", LS_INIT | LS_EVENT | LS_CONT | LS_TERMINATED | LS_ERROR_MODE);
    if (ni != 0) {
        ls_log(INST(c), LS_ERROR, "logStatusError", "fmi2GetEventIndicators: this FMU has 0 event indicators, got %zu", ni);
        return fmi2Error;
    }
    return fmi2OK;
}

fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx) {
    ME_CHECK(c, "fmi2GetContinuousStates", LS_INIT | LS_EVENT | LS_CONT | LS_TERMINATED | LS_ERROR_MODE);
    if (nx != LS_NX || !x) {
        ls_log(INST(c), LS_ERROR, "logStatusError", "fmi2GetContinuousStates: expected %d states, got %zu", LS_NX, nx);
        return fmi2Error;
    }
    memcpy(x, INST(c)->x, sizeof INST(c)->x);
    return fmi2OK;
}

fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x_nominal[], size_t nx) {
    size_t i;
    ME_CHECK(c, "fmi2GetNominalsOfContinuousStates", LS_INSTANTIATED | LS_EVENT | LS_CONT | LS_TERMINATED | LS_ERROR_MODE);
    if (nx != LS_NX || !x_nominal) {
        ls_log(INST(c), LS_ERROR, "logStatusError", "fmi2GetNominalsOfContinuousStates: expected %d, got %zu", LS_NX, nx);
        return fmi2Error;
    }
    for (i = 0; i < nx; i++) x_nominal[i] = 1.0;
    return fmi2OK;
}

/* ---------------------------------------------------------------- Co-Simulation */

#define CS_CHECK(c, fn, modes)                                                                       \
    do {                                                                                             \
        if (!ls_valid(INST(c))) return fmi2Error;                                                    \
        if (INST(c)->kind != LS_CO_SIMULATION) {                                                     \
            ls_log(INST(c), LS_ERROR, "logStatusError", "%s: only for CoSimulation instances", fn);  \
            return fmi2Error;                                                                        \
        }                                                                                            \
        CHECK(c, fn, modes);                                                                         \
    } while (0)

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    (void)vr; (void)order; (void)value;
    CS_CHECK(c, "fmi2SetRealInputDerivatives", LS_INSTANTIATED | LS_INIT | LS_STEP);
    if (nvr == 0) return fmi2OK;
    ls_log(INST(c), LS_ERROR, "logStatusError",
           "fmi2SetRealInputDerivatives: not supported (canInterpolateInputs = false; inputs are held constant)");
    return fmi2Error;
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[]) {
    (void)vr; (void)order; (void)value;
    CS_CHECK(c, "fmi2GetRealOutputDerivatives", LS_STEP | LS_TERMINATED | LS_ERROR_MODE);
    if (nvr == 0) return fmi2OK;
    ls_log(INST(c), LS_ERROR, "logStatusError",
           "fmi2GetRealOutputDerivatives: not supported (maxOutputDerivativeOrder = 0)");
    return fmi2Error;
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentCommunicationPoint) {
    ls_status s;
    (void)noSetFMUStatePriorToCurrentCommunicationPoint;
    CS_CHECK(c, "fmi2DoStep", LS_STEP);
    s = ls_do_step(INST(c), currentCommunicationPoint, communicationStepSize);
    return (fmi2Status)s;
}

fmi2Status fmi2CancelStep(fmi2Component c) {
    CS_CHECK(c, "fmi2CancelStep", LS_STEP);
    ls_log(INST(c), LS_ERROR, "logStatusError", "fmi2CancelStep: doStep is synchronous, there is nothing to cancel");
    return fmi2Error;
}

static fmi2Status status_query(fmi2Component c, const char *fn, fmi2StatusKind s) {
    CS_CHECK(c, fn, LS_STEP | LS_TERMINATED | LS_ERROR_MODE);
    ls_log(INST(c), LS_ERROR, "logStatusError", "%s: status kind %d not available (doStep is synchronous)", fn, (int)s);
    return fmi2Discard;
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    (void)value;
    return status_query(c, "fmi2GetStatus", s);
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    CS_CHECK(c, "fmi2GetRealStatus", LS_STEP | LS_TERMINATED | LS_ERROR_MODE);
    if (s == fmi2LastSuccessfulTime && value) {
        *value = INST(c)->time;
        return fmi2OK;
    }
    return status_query(c, "fmi2GetRealStatus", s);
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    (void)value;
    return status_query(c, "fmi2GetIntegerStatus", s);
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    if (s == fmi2Terminated && value) {
        CS_CHECK(c, "fmi2GetBooleanStatus", LS_STEP | LS_TERMINATED | LS_ERROR_MODE);
        *value = fmi2False;
        return fmi2OK;
    }
    return status_query(c, "fmi2GetBooleanStatus", s);
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    (void)value;
    return status_query(c, "fmi2GetStringStatus", s);
}
