/*
 * fmi2_lti.c - FMI 2.0 Co-Simulation front end of the ncs_lti FMU.
 * All maths and variable handling live in lti_core.c; this file maps the
 * FMI 2 calling conventions, the state machine and logging onto it.
 */
#include <stdarg.h>
#include <stdio.h>
#include <string.h>

#include "fmi2Functions.h"
#include "lti_core.h"

typedef enum { PH_INSTANTIATED, PH_INIT, PH_STEP, PH_TERMINATED } Phase;

typedef struct {
    LtiModel m;
    fmi2CallbackFunctions cb;
    char name[128];
    int logging;
    Phase phase;
    fmi2Real last_successful_time;
} Inst;

static void log_msg(Inst *in, fmi2Status st, const char *fmt, ...)
{
    char buf[512], esc[1024];
    size_t i, k = 0;
    va_list ap;
    /* errors and warnings are always reported; the rest only with logging on */
    if (!in->cb.logger || (st == fmi2OK && !in->logging)) return;
    va_start(ap, fmt);
    vsnprintf(buf, sizeof buf, fmt, ap);
    va_end(ap);
    /* the FMI 2 logger treats the message as a printf format: escape '%' */
    for (i = 0; buf[i] && k + 2 < sizeof esc; i++) {
        if (buf[i] == '%') esc[k++] = '%';
        esc[k++] = buf[i];
    }
    esc[k] = '\0';
    in->cb.logger(in->cb.componentEnvironment, in->name, st,
                  st >= fmi2Error ? "logStatusError" : st >= fmi2Warning ? "logStatusWarning" : "logAll",
                  esc);
}

/* Map a core status to FMI 2 and log the core's message if it is not OK. */
static fmi2Status core(Inst *in, LtiStatus st)
{
    static const fmi2Status map[] = {fmi2OK, fmi2Warning, fmi2Discard, fmi2Error, fmi2Fatal};
    if (st != LTI_OK) log_msg(in, map[st], "%s", in->m.msg);
    return map[st];
}

static int check_phase(Inst *in, const char *fn, int allowed_mask)
{
    if (allowed_mask & (1 << in->phase)) return 1;
    log_msg(in, fmi2Error, "%s: not allowed in the current state", fn);
    return 0;
}
#define ALLOW(ph) (1 << (ph))

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[])
{
    (void)nCategories; (void)categories;
    ((Inst *)c)->logging = loggingOn;
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn)
{
    Inst *in;
    (void)fmuGUID; (void)fmuResourceLocation; (void)visible;
    if (!functions || !functions->allocateMemory || !functions->freeMemory) return NULL;
    in = (Inst *)functions->allocateMemory(1, sizeof(Inst));
    if (!in) return NULL;
    memset(in, 0, sizeof *in);
    in->cb = *functions;
    in->logging = loggingOn;
    snprintf(in->name, sizeof in->name, "%s", instanceName ? instanceName : "ncs_lti");
    if (fmuType != fmi2CoSimulation) {
        log_msg(in, fmi2Error, "fmi2Instantiate: ncs_lti supports Co-Simulation only");
        functions->freeMemory(in);
        return NULL;
    }
    lti_reset(&in->m);
    in->phase = PH_INSTANTIATED;
    return in;
}

void fmi2FreeInstance(fmi2Component c)
{
    Inst *in = (Inst *)c;
    if (in) in->cb.freeMemory(in);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{
    Inst *in = (Inst *)c;
    (void)toleranceDefined; (void)tolerance; (void)stopTimeDefined; (void)stopTime;
    if (!check_phase(in, "fmi2SetupExperiment", ALLOW(PH_INSTANTIATED))) return fmi2Error;
    in->m.s.t = startTime;
    in->last_successful_time = startTime;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c)
{
    Inst *in = (Inst *)c;
    if (!check_phase(in, "fmi2EnterInitializationMode", ALLOW(PH_INSTANTIATED))) return fmi2Error;
    in->phase = PH_INIT;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c)
{
    Inst *in = (Inst *)c;
    fmi2Status st;
    if (!check_phase(in, "fmi2ExitInitializationMode", ALLOW(PH_INIT))) return fmi2Error;
    st = core(in, lti_exit_init(&in->m));
    if (st <= fmi2Warning) in->phase = PH_STEP;
    in->last_successful_time = in->m.s.t;
    return st;
}

fmi2Status fmi2Terminate(fmi2Component c)
{
    ((Inst *)c)->phase = PH_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c)
{
    Inst *in = (Inst *)c;
    lti_reset(&in->m);
    in->phase = PH_INSTANTIATED;
    in->last_successful_time = 0.0;
    return fmi2OK;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[])
{
    Inst *in = (Inst *)c;
    size_t i;
    for (i = 0; i < nvr; i++)
        if (lti_get_real(&in->m, vr[i], &value[i]) != LTI_OK) return core(in, LTI_ERROR);
    return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[])
{
    Inst *in = (Inst *)c;
    size_t i;
    for (i = 0; i < nvr; i++) {
        int v;
        if (lti_get_int(&in->m, vr[i], &v) != LTI_OK) return core(in, LTI_ERROR);
        value[i] = v;
    }
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[])
{
    Inst *in = (Inst *)c;
    size_t i;
    if (!check_phase(in, "fmi2SetReal", ALLOW(PH_INSTANTIATED) | ALLOW(PH_INIT) | ALLOW(PH_STEP)))
        return fmi2Error;
    for (i = 0; i < nvr; i++) {
        const LtiStatus st = lti_set_real(&in->m, vr[i], value[i]);
        if (st != LTI_OK) return core(in, st);
    }
    return fmi2OK;
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Integer value[])
{
    Inst *in = (Inst *)c;
    size_t i;
    if (!check_phase(in, "fmi2SetInteger", ALLOW(PH_INSTANTIATED) | ALLOW(PH_INIT))) return fmi2Error;
    for (i = 0; i < nvr; i++) {
        const LtiStatus st = lti_set_int(&in->m, vr[i], value[i]);
        if (st != LTI_OK) return core(in, st);
    }
    return fmi2OK;
}

/* The FMU has no Boolean or String variables. */
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[])
{
    (void)vr; (void)value;
    if (nvr == 0) return fmi2OK;
    log_msg((Inst *)c, fmi2Error, "fmi2GetBoolean: ncs_lti has no Boolean variables");
    return fmi2Error;
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[])
{
    (void)vr; (void)value;
    if (nvr == 0) return fmi2OK;
    log_msg((Inst *)c, fmi2Error, "fmi2GetString: ncs_lti has no String variables");
    return fmi2Error;
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Boolean value[])
{
    (void)vr; (void)value;
    if (nvr == 0) return fmi2OK;
    log_msg((Inst *)c, fmi2Error, "fmi2SetBoolean: ncs_lti has no Boolean variables");
    return fmi2Error;
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         const fmi2String value[])
{
    (void)vr; (void)value;
    if (nvr == 0) return fmi2OK;
    log_msg((Inst *)c, fmi2Error, "fmi2SetString: ncs_lti has no String variables");
    return fmi2Error;
}

/* ---- FMU state: an opaque blob allocated through the importer's callbacks */

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    Inst *in = (Inst *)c;
    if (!*FMUstate) {
        *FMUstate = in->cb.allocateMemory(1, lti_snapshot_size());
        if (!*FMUstate) {
            log_msg(in, fmi2Error, "fmi2GetFMUstate: out of memory");
            return fmi2Error;
        }
    }
    lti_snapshot(&in->m, *FMUstate);
    return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate)
{
    Inst *in = (Inst *)c;
    return core(in, lti_restore(&in->m, FMUstate, lti_snapshot_size()));
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    if (FMUstate && *FMUstate) {
        ((Inst *)c)->cb.freeMemory(*FMUstate);
        *FMUstate = NULL;
    }
    return fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size)
{
    (void)c; (void)FMUstate;
    *size = lti_snapshot_size();
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serializedState[],
                                 size_t size)
{
    Inst *in = (Inst *)c;
    if (size < lti_snapshot_size() || !FMUstate) {
        log_msg(in, fmi2Error, "fmi2SerializeFMUstate: buffer too small or no state");
        return fmi2Error;
    }
    memcpy(serializedState, FMUstate, lti_snapshot_size());
    return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size,
                                   fmi2FMUstate *FMUstate)
{
    Inst *in = (Inst *)c;
    fmi2Status st = core(in, lti_check_snapshot(&in->m, serializedState, size));
    if (st != fmi2OK) return st;
    if (!*FMUstate) *FMUstate = in->cb.allocateMemory(1, size);
    if (!*FMUstate) return fmi2Error;
    memcpy(*FMUstate, serializedState, size);
    return fmi2OK;
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[],
                                        size_t nUnknown, const fmi2ValueReference vKnown_ref[],
                                        size_t nKnown, const fmi2Real dvKnown[], fmi2Real dvUnknown[])
{
    (void)vUnknown_ref; (void)nUnknown; (void)vKnown_ref; (void)nKnown; (void)dvKnown; (void)dvUnknown;
    log_msg((Inst *)c, fmi2Error, "fmi2GetDirectionalDerivative is not provided");
    return fmi2Error;
}

/* ---- Co-Simulation */

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[])
{
    (void)vr; (void)nvr; (void)order; (void)value;
    log_msg((Inst *)c, fmi2Error, "fmi2SetRealInputDerivatives: inputs are zero-order held");
    return fmi2Error;
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[])
{
    (void)vr; (void)nvr; (void)order; (void)value;
    log_msg((Inst *)c, fmi2Error, "fmi2GetRealOutputDerivatives is not provided");
    return fmi2Error;
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize, fmi2Boolean noSetFMUStatePriorToCurrentPoint)
{
    Inst *in = (Inst *)c;
    fmi2Status st;
    if (!check_phase(in, "fmi2DoStep", ALLOW(PH_STEP))) return fmi2Error;
    if (noSetFMUStatePriorToCurrentPoint) lti_promise_no_rollback(&in->m, currentCommunicationPoint);
    st = core(in, lti_do_step(&in->m, currentCommunicationPoint, communicationStepSize));
    in->last_successful_time = in->m.s.t; /* unchanged on discard/error */
    return st;
}

fmi2Status fmi2CancelStep(fmi2Component c)
{
    log_msg((Inst *)c, fmi2Error, "fmi2CancelStep: doStep is synchronous");
    return fmi2Error;
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value)
{
    (void)s; (void)value;
    log_msg((Inst *)c, fmi2Error, "fmi2GetStatus: doStep is synchronous");
    return fmi2Error;
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value)
{
    if (s != fmi2LastSuccessfulTime) {
        log_msg((Inst *)c, fmi2Error, "fmi2GetRealStatus: only fmi2LastSuccessfulTime is provided");
        return fmi2Error;
    }
    *value = ((Inst *)c)->last_successful_time;
    return fmi2OK;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value)
{
    (void)s; (void)value;
    log_msg((Inst *)c, fmi2Error, "fmi2GetIntegerStatus: no integer status is provided");
    return fmi2Error;
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value)
{
    if (s != fmi2Terminated) {
        log_msg((Inst *)c, fmi2Error, "fmi2GetBooleanStatus: only fmi2Terminated is provided");
        return fmi2Error;
    }
    *value = ((Inst *)c)->m.terminated ? fmi2True : fmi2False; /* fault 'terminate' only */
    return fmi2OK;
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value)
{
    (void)s; (void)value;
    log_msg((Inst *)c, fmi2Error, "fmi2GetStringStatus: no string status is provided");
    return fmi2Error;
}

/* ---- Model Exchange: not supported, defined so that loaders resolving every
 * FMI 2 symbol still load the library */

static fmi2Status no_me(fmi2Component c, const char *fn)
{
    log_msg((Inst *)c, fmi2Error, "%s: ncs_lti supports Co-Simulation only", fn);
    return fmi2Error;
}

fmi2Status fmi2EnterEventMode(fmi2Component c) { return no_me(c, "fmi2EnterEventMode"); }

fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *fmi2eventInfo)
{
    (void)fmi2eventInfo;
    return no_me(c, "fmi2NewDiscreteStates");
}

fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c) { return no_me(c, "fmi2EnterContinuousTimeMode"); }

fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi2Boolean *enterEventMode, fmi2Boolean *terminateSimulation)
{
    (void)noSetFMUStatePriorToCurrentPoint; (void)enterEventMode; (void)terminateSimulation;
    return no_me(c, "fmi2CompletedIntegratorStep");
}

fmi2Status fmi2SetTime(fmi2Component c, fmi2Real time)
{
    (void)time;
    return no_me(c, "fmi2SetTime");
}

fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx)
{
    (void)x; (void)nx;
    return no_me(c, "fmi2SetContinuousStates");
}

fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real derivatives[], size_t nx)
{
    (void)derivatives; (void)nx;
    return no_me(c, "fmi2GetDerivatives");
}

fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real eventIndicators[], size_t ni)
{
    (void)eventIndicators; (void)ni;
    return no_me(c, "fmi2GetEventIndicators");
}

fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx)
{
    (void)x; (void)nx;
    return no_me(c, "fmi2GetContinuousStates");
}

fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x_nominal[], size_t nx)
{
    (void)x_nominal; (void)nx;
    return no_me(c, "fmi2GetNominalsOfContinuousStates");
}
