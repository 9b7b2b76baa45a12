/*
 * fmi3Functions.c - FMI 3.0 ModelExchange + CoSimulation adapter over engine.c.
 * Every function checks the instance and the lifecycle mode, logs the reason of any error
 * through the importer's logMessage callback and returns fmi3Error instead of crashing.
 */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "engine.h"
#include "fmi3Functions.h"

#define INST(c) ((ls_instance *)(c))
#define CHECK(c, fn, modes)                                                                          \
    do {                                                                                             \
        if (!ls_valid(INST(c))) return fmi3Error;                                                    \
        if (!ls_allowed(INST(c), fn, modes)) return fmi3Error;                                       \
    } while (0)
#define ME_CHECK(c, fn, modes)                                                                       \
    do {                                                                                             \
        if (!ls_valid(INST(c))) return fmi3Error;                                                    \
        if (INST(c)->kind != LS_MODEL_EXCHANGE) {                                                    \
            ls_log(INST(c), LS_ERROR, "logStatusError", "%s: only for ModelExchange instances", fn); \
            return fmi3Error;                                                                        \
        }                                                                                            \
        CHECK(c, fn, modes);                                                                         \
    } while (0)
#define CS_CHECK(c, fn, modes)                                                                       \
    do {                                                                                             \
        if (!ls_valid(INST(c))) return fmi3Error;                                                    \
        if (INST(c)->kind != LS_CO_SIMULATION) {                                                     \
            ls_log(INST(c), LS_ERROR, "logStatusError", "%s: only for CoSimulation instances", fn);  \
            return fmi3Error;                                                                        \
        }                                                                                            \
        CHECK(c, fn, modes);                                                                         \
    } while (0)

#define GET_MODES (LS_INIT | LS_EVENT | LS_CONT | LS_STEP | LS_TERMINATED | LS_ERROR_MODE)
#define SET_MODES (LS_INSTANTIATED | LS_INIT | LS_EVENT | LS_CONT | LS_STEP)

static void fmi3_log(ls_instance *inst, ls_status status, const char *category, const char *message) {
    fmi3LogMessageCallback cb = (fmi3LogMessageCallback)(inst->callbacks);
    if (cb) cb(inst->env, (fmi3Status)status, category, message);
}

static fmi3Instance instantiate(ls_kind kind, fmi3String instanceName, fmi3String token, fmi3Boolean loggingOn,
                                fmi3InstanceEnvironment env, fmi3LogMessageCallback logMessage) {
    ls_status status;
    ls_instance *inst;
    inst = ls_instantiate(3, kind, instanceName, token, fmi3_log, env, (const void *)logMessage, NULL, NULL,
                          loggingOn ? 1 : 0, &status);
    if (!inst) {
        return NULL; /* the reason was logged by ls_instantiate */
    }
    return (fmi3Instance)inst;
}

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance c, fmi3Boolean loggingOn, size_t nCategories, const fmi3String categories[]) {
    size_t i;
    CHECK(c, "fmi3SetDebugLogging", LS_ANY_MODE);
    for (i = 0; i < nCategories; i++) {
        const char *k = categories ? categories[i] : NULL;
        if (!k || (strcmp(k, "logCalls") && strcmp(k, "logStatusWarning") && strcmp(k, "logStatusError"))) {
            ls_log(INST(c), LS_ERROR, "logStatusError", "fmi3SetDebugLogging: unknown log category '%s'",
                   k ? k : "(null)");
            return fmi3Error;
        }
    }
    INST(c)->logging_on = loggingOn ? 1 : 0;
    return fmi3OK;
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage) {
    (void)resourcePath;
    (void)visible;
    return instantiate(LS_MODEL_EXCHANGE, instanceName, instantiationToken, loggingOn, instanceEnvironment, logMessage);
}

fmi3Instance fmi3InstantiateCoSimulation(fmi3String instanceName, fmi3String instantiationToken,
                                         fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                         fmi3Boolean eventModeUsed, fmi3Boolean earlyReturnAllowed,
                                         const fmi3ValueReference requiredIntermediateVariables[],
                                         size_t nRequiredIntermediateVariables,
                                         fmi3InstanceEnvironment instanceEnvironment,
                                         fmi3LogMessageCallback logMessage,
                                         fmi3IntermediateUpdateCallback intermediateUpdate) {
    (void)resourcePath; (void)visible; (void)earlyReturnAllowed; (void)requiredIntermediateVariables;
    (void)nRequiredIntermediateVariables; (void)intermediateUpdate;
    if (eventModeUsed) {
        if (logMessage)
            logMessage(instanceEnvironment, fmi3Error, "logStatusError",
                       "fmi3InstantiateCoSimulation: eventModeUsed requested but this FMU has no event mode "
                       "in co-simulation (hasEventMode = false)");
        return NULL;
    }
    return instantiate(LS_CO_SIMULATION, instanceName, instantiationToken, loggingOn, instanceEnvironment, logMessage);
}

fmi3Instance fmi3InstantiateScheduledExecution(fmi3String instanceName, fmi3String instantiationToken,
                                               fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                               fmi3InstanceEnvironment instanceEnvironment,
                                               fmi3LogMessageCallback logMessage, fmi3ClockUpdateCallback clockUpdate,
                                               fmi3LockPreemptionCallback lockPreemption,
                                               fmi3UnlockPreemptionCallback unlockPreemption) {
    (void)instanceName; (void)instantiationToken; (void)resourcePath; (void)visible; (void)loggingOn;
    (void)clockUpdate; (void)lockPreemption; (void)unlockPreemption;
    if (logMessage)
        logMessage(instanceEnvironment, fmi3Error, "logStatusError",
                   "fmi3InstantiateScheduledExecution: this FMU supports ModelExchange and CoSimulation only");
    return NULL;
}

void fmi3FreeInstance(fmi3Instance c) {
    if (!ls_valid(INST(c))) return;
    ls_free(INST(c));
}

fmi3Status fmi3EnterInitializationMode(fmi3Instance c, fmi3Boolean toleranceDefined, fmi3Float64 tolerance,
                                       fmi3Float64 startTime, fmi3Boolean stopTimeDefined, fmi3Float64 stopTime) {
    ls_instance *inst = INST(c);
    (void)toleranceDefined;
    (void)tolerance;
    CHECK(c, "fmi3EnterInitializationMode", LS_INSTANTIATED);
    if (!isfinite(startTime) || (stopTimeDefined && !(stopTime >= startTime))) {
        ls_log(inst, LS_ERROR, "logStatusError", "fmi3EnterInitializationMode: bad start time %g / stop time %g",
               startTime, stopTime);
        return fmi3Error;
    }
    inst->start_time = startTime;
    inst->time = startTime;
    inst->stop_time_defined = stopTimeDefined ? 1 : 0;
    inst->stop_time = stopTime;
    inst->mode = LS_INIT;
    return fmi3OK;
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance c) {
    ls_instance *inst = INST(c);
    CHECK(c, "fmi3ExitInitializationMode", LS_INIT);
    inst->xdot_valid = 0;
    if (ls_compute_derivatives(inst) != LS_OK) return fmi3Error;
    inst->mode = inst->kind == LS_CO_SIMULATION ? LS_STEP : LS_EVENT;
    return fmi3OK;
}

fmi3Status fmi3EnterEventMode(fmi3Instance c) {
    ME_CHECK(c, "fmi3EnterEventMode", LS_EVENT | LS_CONT);
    INST(c)->mode = LS_EVENT;
    return fmi3OK;
}

fmi3Status fmi3Terminate(fmi3Instance c) {
    CHECK(c, "fmi3Terminate", LS_EVENT | LS_CONT | LS_STEP | LS_ERROR_MODE);
    INST(c)->mode = LS_TERMINATED;
    return fmi3OK;
}

fmi3Status fmi3Reset(fmi3Instance c) {
    CHECK(c, "fmi3Reset", LS_ANY_MODE);
    ls_reset(INST(c));
    return fmi3OK;
}

/* ---------------------------------------------------------------- getters and setters */

static fmi3Status count_check(fmi3Instance c, const char *fn, size_t nvr, size_t nValues) {
    if (nvr != nValues) {
        ls_log(INST(c), LS_ERROR, "logStatusError",
               "%s: %zu values for %zu value references (all variables of this FMU are scalars)", fn, nValues, nvr);
        return fmi3Error;
    }
    return fmi3OK;
}

static fmi3Status no_variables(fmi3Instance c, const char *fn, const fmi3ValueReference vr[], size_t nvr) {
    if (nvr == 0) return fmi3OK;
    ls_log(INST(c), LS_ERROR, "logStatusError",
           "%s: unknown value reference %u (this FMU has only Float64 variables)", fn, vr ? vr[0] : 0u);
    return fmi3Error;
}

fmi3Status fmi3GetFloat64(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, fmi3Float64 values[],
                          size_t nValues) {
    CHECK(c, "fmi3GetFloat64", GET_MODES);
    if (count_check(c, "fmi3GetFloat64", nvr, nValues) != fmi3OK) return fmi3Error;
    return (fmi3Status)ls_get_real(INST(c), vr, nvr, values);
}

fmi3Status fmi3SetFloat64(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, const fmi3Float64 values[],
                          size_t nValues) {
    CHECK(c, "fmi3SetFloat64", SET_MODES);
    if (count_check(c, "fmi3SetFloat64", nvr, nValues) != fmi3OK) return fmi3Error;
    return (fmi3Status)ls_set_real(INST(c), vr, nvr, values);
}

#define NO_GETTER(NAME, TYPE)                                                                        \
    fmi3Status NAME(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, TYPE values[], size_t nValues) { \
        (void)values; (void)nValues;                                                                 \
        CHECK(c, #NAME, GET_MODES);                                                                  \
        return no_variables(c, #NAME, vr, nvr);                                                      \
    }
#define NO_SETTER(NAME, TYPE)                                                                        \
    fmi3Status NAME(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, const TYPE values[], size_t nValues) { \
        (void)values; (void)nValues;                                                                 \
        CHECK(c, #NAME, SET_MODES);                                                                  \
        return no_variables(c, #NAME, vr, nvr);                                                      \
    }

NO_GETTER(fmi3GetFloat32, fmi3Float32)
NO_GETTER(fmi3GetInt8, fmi3Int8)
NO_GETTER(fmi3GetUInt8, fmi3UInt8)
NO_GETTER(fmi3GetInt16, fmi3Int16)
NO_GETTER(fmi3GetUInt16, fmi3UInt16)
NO_GETTER(fmi3GetInt32, fmi3Int32)
NO_GETTER(fmi3GetUInt32, fmi3UInt32)
NO_GETTER(fmi3GetInt64, fmi3Int64)
NO_GETTER(fmi3GetUInt64, fmi3UInt64)
NO_GETTER(fmi3GetBoolean, fmi3Boolean)
NO_GETTER(fmi3GetString, fmi3String)
NO_SETTER(fmi3SetFloat32, fmi3Float32)
NO_SETTER(fmi3SetInt8, fmi3Int8)
NO_SETTER(fmi3SetUInt8, fmi3UInt8)
NO_SETTER(fmi3SetInt16, fmi3Int16)
NO_SETTER(fmi3SetUInt16, fmi3UInt16)
NO_SETTER(fmi3SetInt32, fmi3Int32)
NO_SETTER(fmi3SetUInt32, fmi3UInt32)
NO_SETTER(fmi3SetInt64, fmi3Int64)
NO_SETTER(fmi3SetUInt64, fmi3UInt64)
NO_SETTER(fmi3SetBoolean, fmi3Boolean)
NO_SETTER(fmi3SetString, fmi3String)

fmi3Status fmi3GetBinary(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, size_t valueSizes[],
                         fmi3Binary values[], size_t nValues) {
    (void)valueSizes; (void)values; (void)nValues;
    CHECK(c, "fmi3GetBinary", GET_MODES);
    return no_variables(c, "fmi3GetBinary", vr, nvr);
}

fmi3Status fmi3SetBinary(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, const size_t valueSizes[],
                         const fmi3Binary values[], size_t nValues) {
    (void)valueSizes; (void)values; (void)nValues;
    CHECK(c, "fmi3SetBinary", SET_MODES);
    return no_variables(c, "fmi3SetBinary", vr, nvr);
}

fmi3Status fmi3GetClock(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, fmi3Clock values[]) {
    (void)values;
    CHECK(c, "fmi3GetClock", LS_ANY_MODE);
    return no_variables(c, "fmi3GetClock", vr, nvr);
}

fmi3Status fmi3SetClock(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, const fmi3Clock values[]) {
    (void)values;
    CHECK(c, "fmi3SetClock", LS_ANY_MODE);
    return no_variables(c, "fmi3SetClock", vr, nvr);
}

/* ---------------------------------------------------------------- dependencies */

fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance c, fmi3ValueReference valueReference,
                                               size_t *nDependencies) {
    (void)valueReference; (void)nDependencies;
    CHECK(c, "fmi3GetNumberOfVariableDependencies", LS_ANY_MODE);
    ls_log(INST(c), LS_ERROR, "logStatusError",
           "fmi3GetNumberOfVariableDependencies: not provided (providesPerElementDependencies = false; "
           "see ModelStructure in modelDescription.xml)");
    return fmi3Error;
}

fmi3Status fmi3GetVariableDependencies(fmi3Instance c, fmi3ValueReference dependent, size_t elementIndicesOfDependent[],
                                       fmi3ValueReference independents[], size_t elementIndicesOfIndependents[],
                                       fmi3DependencyKind dependencyKinds[], size_t nDependencies) {
    (void)dependent; (void)elementIndicesOfDependent; (void)independents; (void)elementIndicesOfIndependents;
    (void)dependencyKinds; (void)nDependencies;
    CHECK(c, "fmi3GetVariableDependencies", LS_ANY_MODE);
    ls_log(INST(c), LS_ERROR, "logStatusError",
           "fmi3GetVariableDependencies: not provided (providesPerElementDependencies = false)");
    return fmi3Error;
}

/* ---------------------------------------------------------------- FMU state */

#define STATE_MODES (LS_INSTANTIATED | LS_INIT | LS_EVENT | LS_CONT | LS_STEP | LS_TERMINATED | LS_ERROR_MODE)

fmi3Status fmi3GetFMUState(fmi3Instance c, fmi3FMUState *FMUState) {
    CHECK(c, "fmi3GetFMUState", STATE_MODES);
    return (fmi3Status)ls_state_get(INST(c), FMUState);
}

fmi3Status fmi3SetFMUState(fmi3Instance c, fmi3FMUState FMUState) {
    CHECK(c, "fmi3SetFMUState", STATE_MODES);
    return (fmi3Status)ls_state_set(INST(c), FMUState);
}

fmi3Status fmi3FreeFMUState(fmi3Instance c, fmi3FMUState *FMUState) {
    CHECK(c, "fmi3FreeFMUState", LS_ANY_MODE);
    return (fmi3Status)ls_state_free(INST(c), FMUState);
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance c, fmi3FMUState FMUState, size_t *size) {
    (void)FMUState;
    CHECK(c, "fmi3SerializedFMUStateSize", LS_ANY_MODE);
    if (!size) return fmi3Error;
    *size = ls_state_size();
    return fmi3OK;
}

fmi3Status fmi3SerializeFMUState(fmi3Instance c, fmi3FMUState FMUState, fmi3Byte serializedState[], size_t size) {
    CHECK(c, "fmi3SerializeFMUState", LS_ANY_MODE);
    return (fmi3Status)ls_state_serialize(INST(c), FMUState, (char *)serializedState, size);
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance c, const fmi3Byte serializedState[], size_t size,
                                   fmi3FMUState *FMUState) {
    CHECK(c, "fmi3DeserializeFMUState", LS_ANY_MODE);
    return (fmi3Status)ls_state_deserialize(INST(c), (const char *)serializedState, size, FMUState);
}

/* ---------------------------------------------------------------- derivatives */

#define DER_MODES (LS_INIT | LS_EVENT | LS_CONT | LS_STEP | LS_TERMINATED | LS_ERROR_MODE)

fmi3Status fmi3GetDirectionalDerivative(fmi3Instance c, const fmi3ValueReference unknowns[], size_t nUnknowns,
                                        const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[],
                                        size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity) {
    CHECK(c, "fmi3GetDirectionalDerivative", DER_MODES);
    if (nSeed != nKnowns || nSensitivity != nUnknowns) {
        ls_log(INST(c), LS_ERROR, "logStatusError",
               "fmi3GetDirectionalDerivative: nSeed (%zu) must equal nKnowns (%zu) and nSensitivity (%zu) nUnknowns (%zu)",
               nSeed, nKnowns, nSensitivity, nUnknowns);
        return fmi3Error;
    }
    return (fmi3Status)ls_directional_derivative(INST(c), unknowns, nUnknowns, knowns, nKnowns, seed, sensitivity, 0);
}

fmi3Status fmi3GetAdjointDerivative(fmi3Instance c, const fmi3ValueReference unknowns[], size_t nUnknowns,
                                    const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[],
                                    size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity) {
    CHECK(c, "fmi3GetAdjointDerivative", DER_MODES);
    if (nSeed != nUnknowns || nSensitivity != nKnowns) {
        ls_log(INST(c), LS_ERROR, "logStatusError",
               "fmi3GetAdjointDerivative: nSeed (%zu) must equal nUnknowns (%zu) and nSensitivity (%zu) nKnowns (%zu)",
               nSeed, nUnknowns, nSensitivity, nKnowns);
        return fmi3Error;
    }
    return (fmi3Status)ls_directional_derivative(INST(c), unknowns, nUnknowns, knowns, nKnowns, seed, sensitivity, 1);
}

/* ---------------------------------------------------------------- configuration, clocks */

static fmi3Status unsupported(fmi3Instance c, const char *fn, const char *why) {
    CHECK(c, fn, LS_ANY_MODE);
    ls_log(INST(c), LS_ERROR, "logStatusError", "%s: %s", fn, why);
    return fmi3Error;
}

fmi3Status fmi3EnterConfigurationMode(fmi3Instance c) {
    return unsupported(c, "fmi3EnterConfigurationMode", "this FMU has no structural parameters");
}

fmi3Status fmi3ExitConfigurationMode(fmi3Instance c) {
    return unsupported(c, "fmi3ExitConfigurationMode", "this FMU has no structural parameters");
}

fmi3Status fmi3GetIntervalDecimal(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, fmi3Float64 intervals[],
                                  fmi3IntervalQualifier qualifiers[]) {
    (void)intervals; (void)qualifiers;
    CHECK(c, "fmi3GetIntervalDecimal", LS_ANY_MODE);
    return no_variables(c, "fmi3GetIntervalDecimal", vr, nvr);
}

fmi3Status fmi3GetIntervalFraction(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, fmi3UInt64 counters[],
                                   fmi3UInt64 resolutions[], fmi3IntervalQualifier qualifiers[]) {
    (void)counters; (void)resolutions; (void)qualifiers;
    CHECK(c, "fmi3GetIntervalFraction", LS_ANY_MODE);
    return no_variables(c, "fmi3GetIntervalFraction", vr, nvr);
}

fmi3Status fmi3GetShiftDecimal(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, fmi3Float64 shifts[]) {
    (void)shifts;
    CHECK(c, "fmi3GetShiftDecimal", LS_ANY_MODE);
    return no_variables(c, "fmi3GetShiftDecimal", vr, nvr);
}

fmi3Status fmi3GetShiftFraction(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, fmi3UInt64 counters[],
                                fmi3UInt64 resolutions[]) {
    (void)counters; (void)resolutions;
    CHECK(c, "fmi3GetShiftFraction", LS_ANY_MODE);
    return no_variables(c, "fmi3GetShiftFraction", vr, nvr);
}

fmi3Status fmi3SetIntervalDecimal(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                                  const fmi3Float64 intervals[]) {
    (void)intervals;
    CHECK(c, "fmi3SetIntervalDecimal", LS_ANY_MODE);
    return no_variables(c, "fmi3SetIntervalDecimal", vr, nvr);
}

fmi3Status fmi3SetIntervalFraction(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                                   const fmi3UInt64 counters[], const fmi3UInt64 resolutions[]) {
    (void)counters; (void)resolutions;
    CHECK(c, "fmi3SetIntervalFraction", LS_ANY_MODE);
    return no_variables(c, "fmi3SetIntervalFraction", vr, nvr);
}

fmi3Status fmi3SetShiftDecimal(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, const fmi3Float64 shifts[]) {
    (void)shifts;
    CHECK(c, "fmi3SetShiftDecimal", LS_ANY_MODE);
    return no_variables(c, "fmi3SetShiftDecimal", vr, nvr);
}

fmi3Status fmi3SetShiftFraction(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, const fmi3UInt64 counters[],
                                const fmi3UInt64 resolutions[]) {
    (void)counters; (void)resolutions;
    CHECK(c, "fmi3SetShiftFraction", LS_ANY_MODE);
    return no_variables(c, "fmi3SetShiftFraction", vr, nvr);
}

fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance c) {
    CHECK(c, "fmi3EvaluateDiscreteStates", LS_INIT | LS_EVENT | LS_STEP);
    return fmi3OK;
}

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance c, fmi3Boolean *discreteStatesNeedUpdate,
                                    fmi3Boolean *terminateSimulation, fmi3Boolean *nominalsOfContinuousStatesChanged,
                                    fmi3Boolean *valuesOfContinuousStatesChanged, fmi3Boolean *nextEventTimeDefined,
                                    fmi3Float64 *nextEventTime) {
    CHECK(c, "fmi3UpdateDiscreteStates", LS_EVENT);
    if (discreteStatesNeedUpdate) *discreteStatesNeedUpdate = fmi3False;
    if (terminateSimulation) *terminateSimulation = fmi3False;
    if (nominalsOfContinuousStatesChanged) *nominalsOfContinuousStatesChanged = fmi3False;
    if (valuesOfContinuousStatesChanged) *valuesOfContinuousStatesChanged = fmi3False;
    if (nextEventTimeDefined) *nextEventTimeDefined = fmi3False;
    if (nextEventTime) *nextEventTime = 0.0;
    return fmi3OK;
}

/* ---------------------------------------------------------------- Model Exchange */

fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance c) {
    ME_CHECK(c, "fmi3EnterContinuousTimeMode", LS_EVENT);
    INST(c)->mode = LS_CONT;
    return fmi3OK;
}

fmi3Status fmi3CompletedIntegratorStep(fmi3Instance c, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi3Boolean *enterEventMode, fmi3Boolean *terminateSimulation) {
    (void)noSetFMUStatePriorToCurrentPoint;
    ME_CHECK(c, "fmi3CompletedIntegratorStep", LS_CONT);
    if (enterEventMode) *enterEventMode = fmi3False;
    if (terminateSimulation) *terminateSimulation = fmi3False;
    return fmi3OK;
}

fmi3Status fmi3SetTime(fmi3Instance c, fmi3Float64 time) {
    ME_CHECK(c, "fmi3SetTime", LS_EVENT | LS_CONT);
    return (fmi3Status)ls_set_time(INST(c), time);
}

fmi3Status fmi3SetContinuousStates(fmi3Instance c, const fmi3Float64 continuousStates[], size_t nContinuousStates) {
    ME_CHECK(c, "fmi3SetContinuousStates", LS_EVENT | LS_CONT);
    return (fmi3Status)ls_set_states(INST(c), continuousStates, nContinuousStates);
}

fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance c, fmi3Float64 derivatives[], size_t nContinuousStates) {
    ls_instance *inst = INST(c);
    ME_CHECK(c, "fmi3GetContinuousStateDerivatives", LS_INIT | LS_EVENT | LS_CONT | LS_TERMINATED | LS_ERROR_MODE);
    if (nContinuousStates != LS_NX || !derivatives) {
        ls_log(inst, LS_ERROR, "logStatusError", "fmi3GetContinuousStateDerivatives: expected %d, got %zu", LS_NX,
               nContinuousStates);
        return fmi3Error;
    }
    if (ls_compute_derivatives(inst) != LS_OK) return fmi3Error;
    memcpy(derivatives, inst->xdot, sizeof inst->xdot);
    return fmi3OK;
}

fmi3Status fmi3GetEventIndicators(fmi3Instance c, fmi3Float64 eventIndicators[], size_t nEventIndicators) {
    (void)eventIndicators;
    ME_CHECK(c, "fmi3GetEventIndicators", LS_INIT | LS_EVENT | LS_CONT | LS_TERMINATED | LS_ERROR_MODE);
    if (nEventIndicators != 0) {
        ls_log(INST(c), LS_ERROR, "logStatusError", "fmi3GetEventIndicators: this FMU has 0 event indicators, got %zu",
               nEventIndicators);
        return fmi3Error;
    }
    return fmi3OK;
}

fmi3Status fmi3GetContinuousStates(fmi3Instance c, fmi3Float64 continuousStates[], size_t nContinuousStates) {
    ME_CHECK(c, "fmi3GetContinuousStates", LS_INIT | LS_EVENT | LS_CONT | LS_TERMINATED | LS_ERROR_MODE);
    if (nContinuousStates != LS_NX || !continuousStates) {
        ls_log(INST(c), LS_ERROR, "logStatusError", "fmi3GetContinuousStates: expected %d, got %zu", LS_NX,
               nContinuousStates);
        return fmi3Error;
    }
    memcpy(continuousStates, INST(c)->x, sizeof INST(c)->x);
    return fmi3OK;
}

fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance c, fmi3Float64 nominals[], size_t nContinuousStates) {
    size_t i;
    ME_CHECK(c, "fmi3GetNominalsOfContinuousStates", LS_INSTANTIATED | LS_INIT | LS_EVENT | LS_CONT | LS_TERMINATED | LS_ERROR_MODE);
    if (nContinuousStates != LS_NX || !nominals) {
        ls_log(INST(c), LS_ERROR, "logStatusError", "fmi3GetNominalsOfContinuousStates: expected %d, got %zu", LS_NX,
               nContinuousStates);
        return fmi3Error;
    }
    for (i = 0; i < nContinuousStates; i++) nominals[i] = 1.0;
    return fmi3OK;
}

fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance c, size_t *nEventIndicators) {
    CHECK(c, "fmi3GetNumberOfEventIndicators", LS_ANY_MODE);
    if (!nEventIndicators) return fmi3Error;
    *nEventIndicators = 0;
    return fmi3OK;
}

fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance c, size_t *nContinuousStates) {
    CHECK(c, "fmi3GetNumberOfContinuousStates", LS_ANY_MODE);
    if (!nContinuousStates) return fmi3Error;
    *nContinuousStates = LS_NX;
    return fmi3OK;
}

/* ---------------------------------------------------------------- Co-Simulation */

fmi3Status fmi3EnterStepMode(fmi3Instance c) {
    CS_CHECK(c, "fmi3EnterStepMode", LS_EVENT);
    INST(c)->mode = LS_STEP;
    return fmi3OK;
}

fmi3Status fmi3GetOutputDerivatives(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, const fmi3Int32 orders[],
                                    fmi3Float64 values[], size_t nValues) {
    (void)vr; (void)orders; (void)values; (void)nValues;
    CS_CHECK(c, "fmi3GetOutputDerivatives", LS_STEP | LS_TERMINATED | LS_ERROR_MODE);
    if (nvr == 0) return fmi3OK;
    ls_log(INST(c), LS_ERROR, "logStatusError", "fmi3GetOutputDerivatives: not supported (maxOutputDerivativeOrder = 0)");
    return fmi3Error;
}

fmi3Status fmi3DoStep(fmi3Instance c, fmi3Float64 currentCommunicationPoint, fmi3Float64 communicationStepSize,
                      fmi3Boolean noSetFMUStatePriorToCurrentPoint, fmi3Boolean *eventHandlingNeeded,
                      fmi3Boolean *terminateSimulation, fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime) {
    ls_status s;
    (void)noSetFMUStatePriorToCurrentPoint;
    CS_CHECK(c, "fmi3DoStep", LS_STEP);
    s = ls_do_step(INST(c), currentCommunicationPoint, communicationStepSize);
    if (eventHandlingNeeded) *eventHandlingNeeded = fmi3False;
    if (terminateSimulation) *terminateSimulation = fmi3False;
    if (earlyReturn) *earlyReturn = fmi3False;
    if (lastSuccessfulTime) *lastSuccessfulTime = INST(c)->time;
    return (fmi3Status)s;
}

fmi3Status fmi3ActivateModelPartition(fmi3Instance c, fmi3ValueReference clockReference, fmi3Float64 activationTime) {
    (void)clockReference; (void)activationTime;
    return unsupported(c, "fmi3ActivateModelPartition", "this FMU supports no Scheduled Execution");
}
