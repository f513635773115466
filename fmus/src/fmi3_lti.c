/*
 * fmi3_lti.c - FMI 3.0 Co-Simulation front end of the ncs_lti FMU.
 * All maths and variable handling live in lti_core.c. Every function of the
 * FMI 3 API is defined so that any importer can load the library; those of
 * Model Exchange, Scheduled Execution, clocks and event mode return fmi3Error.
 */
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"
#include "lti_core.h"

typedef enum { PH_INSTANTIATED, PH_INIT, PH_STEP, PH_TERMINATED } Phase;

typedef struct {
    LtiModel m;
    fmi3InstanceEnvironment env;
    fmi3LogMessageCallback logger; /* may be NULL */
    int logging;
    Phase phase;
} Inst;

static void log_msg(Inst *in, fmi3Status st, const char *fmt, ...)
{
    char buf[512];
    va_list ap;
    /* errors and warnings are always reported; the rest only with logging on */
    if (!in || !in->logger || (st == fmi3OK && !in->logging)) return;
    va_start(ap, fmt);
    vsnprintf(buf, sizeof buf, fmt, ap);
    va_end(ap);
    in->logger(in->env, st,
               st >= fmi3Error ? "logStatusError" : st >= fmi3Warning ? "logStatusWarning" : "logAll",
               buf);
}

static fmi3Status core(Inst *in, LtiStatus st)
{
    static const fmi3Status map[] = {fmi3OK, fmi3Warning, fmi3Discard, fmi3Error, fmi3Fatal};
    if (st != LTI_OK) log_msg(in, map[st], "%s", in->m.msg);
    return map[st];
}

static fmi3Status unsupported(fmi3Instance instance, const char *fn)
{
    log_msg((Inst *)instance, fmi3Error, "%s is not supported by ncs_lti (Co-Simulation only)", fn);
    return fmi3Error;
}

static int check_phase(Inst *in, const char *fn, int allowed_mask)
{
    if (allowed_mask & (1 << in->phase)) return 1;
    log_msg(in, fmi3Error, "%s: not allowed in the current state", fn);
    return 0;
}
#define ALLOW(ph) (1 << (ph))

/* ---------------------------------------------------------------- common */

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[])
{
    (void)nCategories; (void)categories;
    ((Inst *)instance)->logging = loggingOn;
    return fmi3OK;
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible,
                                          fmi3Boolean loggingOn, fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage)
{
    (void)instanceName; (void)instantiationToken; (void)resourcePath; (void)visible; (void)loggingOn;
    if (logMessage)
        logMessage(instanceEnvironment, fmi3Error, "logStatusError",
                   "ncs_lti supports Co-Simulation only");
    return NULL;
}

fmi3Instance fmi3InstantiateCoSimulation(fmi3String instanceName, fmi3String instantiationToken,
                                         fmi3String resourcePath, fmi3Boolean visible,
                                         fmi3Boolean loggingOn, fmi3Boolean eventModeUsed,
                                         fmi3Boolean earlyReturnAllowed,
                                         const fmi3ValueReference requiredIntermediateVariables[],
                                         size_t nRequiredIntermediateVariables,
                                         fmi3InstanceEnvironment instanceEnvironment,
                                         fmi3LogMessageCallback logMessage,
                                         fmi3IntermediateUpdateCallback intermediateUpdate)
{
    Inst *in;
    (void)instanceName; (void)instantiationToken; (void)resourcePath; (void)visible;
    (void)earlyReturnAllowed; (void)requiredIntermediateVariables;
    (void)nRequiredIntermediateVariables; (void)intermediateUpdate;
    if (eventModeUsed) {
        if (logMessage)
            logMessage(instanceEnvironment, fmi3Error, "logStatusError",
                       "ncs_lti has no event mode (hasEventMode=false)");
        return NULL;
    }
    in = (Inst *)calloc(1, sizeof(Inst));
    if (!in) return NULL;
    in->env = instanceEnvironment;
    in->logger = logMessage;
    in->logging = loggingOn;
    lti_reset(&in->m);
    in->phase = PH_INSTANTIATED;
    return in;
}

fmi3Instance fmi3InstantiateScheduledExecution(fmi3String instanceName, fmi3String instantiationToken,
                                               fmi3String resourcePath, fmi3Boolean visible,
                                               fmi3Boolean loggingOn,
                                               fmi3InstanceEnvironment instanceEnvironment,
                                               fmi3LogMessageCallback logMessage,
                                               fmi3ClockUpdateCallback clockUpdate,
                                               fmi3LockPreemptionCallback lockPreemption,
                                               fmi3UnlockPreemptionCallback unlockPreemption)
{
    (void)clockUpdate; (void)lockPreemption; (void)unlockPreemption;
    return fmi3InstantiateModelExchange(instanceName, instantiationToken, resourcePath, visible,
                                        loggingOn, instanceEnvironment, logMessage);
}

void fmi3FreeInstance(fmi3Instance instance) { free(instance); }

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined,
                                       fmi3Float64 tolerance, fmi3Float64 startTime,
                                       fmi3Boolean stopTimeDefined, fmi3Float64 stopTime)
{
    Inst *in = (Inst *)instance;
    (void)toleranceDefined; (void)tolerance; (void)stopTimeDefined; (void)stopTime;
    if (!check_phase(in, "fmi3EnterInitializationMode", ALLOW(PH_INSTANTIATED))) return fmi3Error;
    in->m.s.t = startTime;
    in->phase = PH_INIT;
    return fmi3OK;
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance)
{
    Inst *in = (Inst *)instance;
    fmi3Status st;
    if (!check_phase(in, "fmi3ExitInitializationMode", ALLOW(PH_INIT))) return fmi3Error;
    st = core(in, lti_exit_init(&in->m));
    if (st <= fmi3Warning) in->phase = PH_STEP;
    return st;
}

fmi3Status fmi3EnterEventMode(fmi3Instance instance) { return unsupported(instance, "fmi3EnterEventMode"); }

fmi3Status fmi3Terminate(fmi3Instance instance)
{
    ((Inst *)instance)->phase = PH_TERMINATED;
    return fmi3OK;
}

fmi3Status fmi3Reset(fmi3Instance instance)
{
    Inst *in = (Inst *)instance;
    lti_reset(&in->m);
    in->phase = PH_INSTANTIATED;
    return fmi3OK;
}

/* ---------------------------------------------------------- get / set */

fmi3Status fmi3GetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, fmi3Float64 values[], size_t nValues)
{
    Inst *in = (Inst *)instance;
    size_t i;
    if (nValues != nValueReferences) { /* all variables are scalars */
        log_msg(in, fmi3Error, "fmi3GetFloat64: nValues must equal nValueReferences");
        return fmi3Error;
    }
    for (i = 0; i < nValueReferences; i++)
        if (lti_get_real(&in->m, valueReferences[i], &values[i]) != LTI_OK) return core(in, LTI_ERROR);
    return fmi3OK;
}

fmi3Status fmi3SetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, const fmi3Float64 values[], size_t nValues)
{
    Inst *in = (Inst *)instance;
    size_t i;
    if (nValues != nValueReferences) {
        log_msg(in, fmi3Error, "fmi3SetFloat64: nValues must equal nValueReferences");
        return fmi3Error;
    }
    if (!check_phase(in, "fmi3SetFloat64", ALLOW(PH_INSTANTIATED) | ALLOW(PH_INIT) | ALLOW(PH_STEP)))
        return fmi3Error;
    for (i = 0; i < nValueReferences; i++) {
        const LtiStatus st = lti_set_real(&in->m, valueReferences[i], values[i]);
        if (st != LTI_OK) return core(in, st);
    }
    return fmi3OK;
}

fmi3Status fmi3GetInt32(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, fmi3Int32 values[], size_t nValues)
{
    Inst *in = (Inst *)instance;
    size_t i;
    if (nValues != nValueReferences) {
        log_msg(in, fmi3Error, "fmi3GetInt32: nValues must equal nValueReferences");
        return fmi3Error;
    }
    for (i = 0; i < nValueReferences; i++) {
        int v;
        if (lti_get_int(&in->m, valueReferences[i], &v) != LTI_OK) return core(in, LTI_ERROR);
        values[i] = v;
    }
    return fmi3OK;
}

fmi3Status fmi3SetInt32(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, const fmi3Int32 values[], size_t nValues)
{
    Inst *in = (Inst *)instance;
    size_t i;
    if (nValues != nValueReferences) {
        log_msg(in, fmi3Error, "fmi3SetInt32: nValues must equal nValueReferences");
        return fmi3Error;
    }
    if (!check_phase(in, "fmi3SetInt32", ALLOW(PH_INSTANTIATED) | ALLOW(PH_INIT))) return fmi3Error;
    for (i = 0; i < nValueReferences; i++) {
        const LtiStatus st = lti_set_int(&in->m, valueReferences[i], values[i]);
        if (st != LTI_OK) return core(in, st);
    }
    return fmi3OK;
}

/* The FMU has no variables of the remaining types: any non-empty access fails. */
#define NO_VARS_GETSET(fn, T)                                                                   \
    fmi3Status fn(fmi3Instance instance, const fmi3ValueReference valueReferences[],             \
                  size_t nValueReferences, T values[], size_t nValues)                          \
    {                                                                                            \
        (void)valueReferences; (void)values; (void)nValues;                                      \
        return nValueReferences == 0 ? fmi3OK : unsupported(instance, #fn);                      \
    }
NO_VARS_GETSET(fmi3GetFloat32, fmi3Float32)
NO_VARS_GETSET(fmi3GetInt8, fmi3Int8)
NO_VARS_GETSET(fmi3GetUInt8, fmi3UInt8)
NO_VARS_GETSET(fmi3GetInt16, fmi3Int16)
NO_VARS_GETSET(fmi3GetUInt16, fmi3UInt16)
NO_VARS_GETSET(fmi3GetUInt32, fmi3UInt32)
NO_VARS_GETSET(fmi3GetInt64, fmi3Int64)
NO_VARS_GETSET(fmi3GetUInt64, fmi3UInt64)
NO_VARS_GETSET(fmi3GetBoolean, fmi3Boolean)
NO_VARS_GETSET(fmi3GetString, fmi3String)
NO_VARS_GETSET(fmi3SetFloat32, const fmi3Float32)
NO_VARS_GETSET(fmi3SetInt8, const fmi3Int8)
NO_VARS_GETSET(fmi3SetUInt8, const fmi3UInt8)
NO_VARS_GETSET(fmi3SetInt16, const fmi3Int16)
NO_VARS_GETSET(fmi3SetUInt16, const fmi3UInt16)
NO_VARS_GETSET(fmi3SetUInt32, const fmi3UInt32)
NO_VARS_GETSET(fmi3SetInt64, const fmi3Int64)
NO_VARS_GETSET(fmi3SetUInt64, const fmi3UInt64)
NO_VARS_GETSET(fmi3SetBoolean, const fmi3Boolean)
NO_VARS_GETSET(fmi3SetString, const fmi3String)

fmi3Status fmi3GetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                         size_t nValueReferences, size_t valueSizes[], fmi3Binary values[], size_t nValues)
{
    (void)valueReferences; (void)valueSizes; (void)values; (void)nValues;
    return nValueReferences == 0 ? fmi3OK : unsupported(instance, "fmi3GetBinary");
}

fmi3Status fmi3SetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                         size_t nValueReferences, const size_t valueSizes[], const fmi3Binary values[],
                         size_t nValues)
{
    (void)valueReferences; (void)valueSizes; (void)values; (void)nValues;
    return nValueReferences == 0 ? fmi3OK : unsupported(instance, "fmi3SetBinary");
}

fmi3Status fmi3GetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, fmi3Clock values[])
{
    (void)valueReferences; (void)values;
    return nValueReferences == 0 ? fmi3OK : unsupported(instance, "fmi3GetClock");
}

fmi3Status fmi3SetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, const fmi3Clock values[])
{
    (void)valueReferences; (void)values;
    return nValueReferences == 0 ? fmi3OK : unsupported(instance, "fmi3SetClock");
}

fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance instance, fmi3ValueReference valueReference,
                                               size_t *nDependencies)
{
    (void)valueReference; (void)nDependencies;
    return unsupported(instance, "fmi3GetNumberOfVariableDependencies");
}

fmi3Status fmi3GetVariableDependencies(fmi3Instance instance, fmi3ValueReference dependent,
                                       size_t elementIndicesOfDependent[], fmi3ValueReference independents[],
                                       size_t elementIndicesOfIndependents[],
                                       fmi3DependencyKind dependencyKinds[], size_t nDependencies)
{
    (void)dependent; (void)elementIndicesOfDependent; (void)independents;
    (void)elementIndicesOfIndependents; (void)dependencyKinds; (void)nDependencies;
    return unsupported(instance, "fmi3GetVariableDependencies");
}

/* ------------------------------------------------------------- FMU state */

fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *FMUState)
{
    Inst *in = (Inst *)instance;
    if (!*FMUState && !(*FMUState = malloc(lti_snapshot_size()))) {
        log_msg(in, fmi3Error, "fmi3GetFMUState: out of memory");
        return fmi3Error;
    }
    lti_snapshot(&in->m, *FMUState);
    return fmi3OK;
}

fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState FMUState)
{
    Inst *in = (Inst *)instance;
    return core(in, lti_restore(&in->m, FMUState, lti_snapshot_size()));
}

fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *FMUState)
{
    (void)instance;
    if (FMUState) {
        free(*FMUState);
        *FMUState = NULL;
    }
    return fmi3OK;
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState FMUState, size_t *size)
{
    (void)instance; (void)FMUState;
    *size = lti_snapshot_size();
    return fmi3OK;
}

fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState FMUState, fmi3Byte serializedState[],
                                 size_t size)
{
    if (size < lti_snapshot_size() || !FMUState) {
        log_msg((Inst *)instance, fmi3Error, "fmi3SerializeFMUState: buffer too small or no state");
        return fmi3Error;
    }
    memcpy(serializedState, FMUState, lti_snapshot_size());
    return fmi3OK;
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte serializedState[], size_t size,
                                   fmi3FMUState *FMUState)
{
    Inst *in = (Inst *)instance;
    const fmi3Status st = core(in, lti_check_snapshot(&in->m, serializedState, size));
    if (st != fmi3OK) return st;
    if (!*FMUState && !(*FMUState = malloc(size))) return fmi3Error;
    memcpy(*FMUState, serializedState, size);
    return fmi3OK;
}

/* ------------------------------------------- not provided / other interfaces */

fmi3Status fmi3GetDirectionalDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[],
                                        size_t nUnknowns, const fmi3ValueReference knowns[], size_t nKnowns,
                                        const fmi3Float64 seed[], size_t nSeed, fmi3Float64 sensitivity[],
                                        size_t nSensitivity)
{
    (void)unknowns; (void)nUnknowns; (void)knowns; (void)nKnowns; (void)seed; (void)nSeed;
    (void)sensitivity; (void)nSensitivity;
    return unsupported(instance, "fmi3GetDirectionalDerivative");
}

fmi3Status fmi3GetAdjointDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[],
                                    size_t nUnknowns, const fmi3ValueReference knowns[], size_t nKnowns,
                                    const fmi3Float64 seed[], size_t nSeed, fmi3Float64 sensitivity[],
                                    size_t nSensitivity)
{
    (void)unknowns; (void)nUnknowns; (void)knowns; (void)nKnowns; (void)seed; (void)nSeed;
    (void)sensitivity; (void)nSensitivity;
    return unsupported(instance, "fmi3GetAdjointDerivative");
}

fmi3Status fmi3EnterConfigurationMode(fmi3Instance instance)
{
    return unsupported(instance, "fmi3EnterConfigurationMode");
}

fmi3Status fmi3ExitConfigurationMode(fmi3Instance instance)
{
    return unsupported(instance, "fmi3ExitConfigurationMode");
}

fmi3Status fmi3GetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                  size_t nValueReferences, fmi3Float64 intervals[],
                                  fmi3IntervalQualifier qualifiers[])
{
    (void)valueReferences; (void)nValueReferences; (void)intervals; (void)qualifiers;
    return unsupported(instance, "fmi3GetIntervalDecimal");
}

fmi3Status fmi3GetIntervalFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                   size_t nValueReferences, fmi3UInt64 counters[], fmi3UInt64 resolutions[],
                                   fmi3IntervalQualifier qualifiers[])
{
    (void)valueReferences; (void)nValueReferences; (void)counters; (void)resolutions; (void)qualifiers;
    return unsupported(instance, "fmi3GetIntervalFraction");
}

fmi3Status fmi3GetShiftDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                               size_t nValueReferences, fmi3Float64 shifts[])
{
    (void)valueReferences; (void)nValueReferences; (void)shifts;
    return unsupported(instance, "fmi3GetShiftDecimal");
}

fmi3Status fmi3GetShiftFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                size_t nValueReferences, fmi3UInt64 counters[], fmi3UInt64 resolutions[])
{
    (void)valueReferences; (void)nValueReferences; (void)counters; (void)resolutions;
    return unsupported(instance, "fmi3GetShiftFraction");
}

fmi3Status fmi3SetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                  size_t nValueReferences, const fmi3Float64 intervals[])
{
    (void)valueReferences; (void)nValueReferences; (void)intervals;
    return unsupported(instance, "fmi3SetIntervalDecimal");
}

fmi3Status fmi3SetIntervalFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                   size_t nValueReferences, const fmi3UInt64 counters[],
                                   const fmi3UInt64 resolutions[])
{
    (void)valueReferences; (void)nValueReferences; (void)counters; (void)resolutions;
    return unsupported(instance, "fmi3SetIntervalFraction");
}

fmi3Status fmi3SetShiftDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                               size_t nValueReferences, const fmi3Float64 shifts[])
{
    (void)valueReferences; (void)nValueReferences; (void)shifts;
    return unsupported(instance, "fmi3SetShiftDecimal");
}

fmi3Status fmi3SetShiftFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                size_t nValueReferences, const fmi3UInt64 counters[],
                                const fmi3UInt64 resolutions[])
{
    (void)valueReferences; (void)nValueReferences; (void)counters; (void)resolutions;
    return unsupported(instance, "fmi3SetShiftFraction");
}

fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance instance)
{
    return unsupported(instance, "fmi3EvaluateDiscreteStates");
}

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean *discreteStatesNeedUpdate,
                                    fmi3Boolean *terminateSimulation,
                                    fmi3Boolean *nominalsOfContinuousStatesChanged,
                                    fmi3Boolean *valuesOfContinuousStatesChanged,
                                    fmi3Boolean *nextEventTimeDefined, fmi3Float64 *nextEventTime)
{
    (void)discreteStatesNeedUpdate; (void)terminateSimulation; (void)nominalsOfContinuousStatesChanged;
    (void)valuesOfContinuousStatesChanged; (void)nextEventTimeDefined; (void)nextEventTime;
    return unsupported(instance, "fmi3UpdateDiscreteStates");
}

fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance)
{
    return unsupported(instance, "fmi3EnterContinuousTimeMode");
}

fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi3Boolean *enterEventMode, fmi3Boolean *terminateSimulation)
{
    (void)noSetFMUStatePriorToCurrentPoint; (void)enterEventMode; (void)terminateSimulation;
    return unsupported(instance, "fmi3CompletedIntegratorStep");
}

fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time)
{
    (void)time;
    return unsupported(instance, "fmi3SetTime");
}

fmi3Status fmi3SetContinuousStates(fmi3Instance instance, const fmi3Float64 continuousStates[],
                                   size_t nContinuousStates)
{
    (void)continuousStates; (void)nContinuousStates;
    return unsupported(instance, "fmi3SetContinuousStates");
}

fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance instance, fmi3Float64 derivatives[],
                                             size_t nContinuousStates)
{
    (void)derivatives; (void)nContinuousStates;
    return unsupported(instance, "fmi3GetContinuousStateDerivatives");
}

fmi3Status fmi3GetEventIndicators(fmi3Instance instance, fmi3Float64 eventIndicators[],
                                  size_t nEventIndicators)
{
    (void)eventIndicators; (void)nEventIndicators;
    return unsupported(instance, "fmi3GetEventIndicators");
}

fmi3Status fmi3GetContinuousStates(fmi3Instance instance, fmi3Float64 continuousStates[],
                                   size_t nContinuousStates)
{
    (void)continuousStates; (void)nContinuousStates;
    return unsupported(instance, "fmi3GetContinuousStates");
}

fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance instance, fmi3Float64 nominals[],
                                             size_t nContinuousStates)
{
    (void)nominals; (void)nContinuousStates;
    return unsupported(instance, "fmi3GetNominalsOfContinuousStates");
}

fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t *nEventIndicators)
{
    (void)nEventIndicators;
    return unsupported(instance, "fmi3GetNumberOfEventIndicators");
}

fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t *nContinuousStates)
{
    (void)nContinuousStates;
    return unsupported(instance, "fmi3GetNumberOfContinuousStates");
}

fmi3Status fmi3ActivateModelPartition(fmi3Instance instance, fmi3ValueReference clockReference,
                                      fmi3Float64 activationTime)
{
    (void)clockReference; (void)activationTime;
    return unsupported(instance, "fmi3ActivateModelPartition");
}

/* ------------------------------------------------------------ Co-Simulation */

fmi3Status fmi3EnterStepMode(fmi3Instance instance)
{
    /* only reachable from event mode, which this FMU never enters */
    Inst *in = (Inst *)instance;
    return check_phase(in, "fmi3EnterStepMode", ALLOW(PH_STEP)) ? fmi3OK : fmi3Error;
}

fmi3Status fmi3GetOutputDerivatives(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                    size_t nValueReferences, const fmi3Int32 orders[], fmi3Float64 values[],
                                    size_t nValues)
{
    (void)valueReferences; (void)nValueReferences; (void)orders; (void)values; (void)nValues;
    return unsupported(instance, "fmi3GetOutputDerivatives");
}

fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint,
                      fmi3Float64 communicationStepSize, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                      fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation,
                      fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime)
{
    Inst *in = (Inst *)instance;
    fmi3Status st;
    *eventHandlingNeeded = fmi3False;
    *terminateSimulation = fmi3False;
    *earlyReturn = fmi3False;
    if (!check_phase(in, "fmi3DoStep", ALLOW(PH_STEP))) {
        *lastSuccessfulTime = in->m.s.t;
        return fmi3Error;
    }
    if (noSetFMUStatePriorToCurrentPoint) lti_promise_no_rollback(&in->m, currentCommunicationPoint);
    st = core(in, lti_do_step(&in->m, currentCommunicationPoint, communicationStepSize));
    *lastSuccessfulTime = in->m.s.t; /* t + h on success, t on discard/error */
    if (in->m.terminated) { /* asked to stop: said by the flag, the step itself is discarded */
        *terminateSimulation = fmi3True;
        st = fmi3OK;
    }
    return st;
}
