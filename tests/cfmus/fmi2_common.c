/*
 * The FMI 2.0 functions that CActuator and CGain share (see fmi2_common.h):
 * what differs between the two models comes from FMI2_MODEL.
 */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <string.h>

#include "fmi2_common.h"

void log_message(const Instance *c, fmi2Status status, const char *category, const char *fmt,
                 ...)
{
    if (c == NULL || c->cb.logger == NULL) {
        return;
    }
    if (status == fmi2OK && !c->logging_on) {
        return;
    }
    char msg[512];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof msg, fmt, ap);
    va_end(ap);
    c->cb.logger(c->cb.componentEnvironment, c->instance_name, status, category, msg);
}

const char *mode_name(Mode m)
{
    switch (m) {
    case MODE_INSTANTIATED: return "Instantiated";
    case MODE_INITIALIZATION: return "Initialization Mode";
    case MODE_STEP: return "Step Mode";
    case MODE_EVENT: return "Event Mode";
    case MODE_CONTINUOUS: return "Continuous-Time Mode";
    case MODE_TERMINATED: return "Terminated";
    }
    return "unknown mode";
}

/* ------------------------------------------------------------------------
 * Inquire version numbers and set logging status
 * --------------------------------------------------------------------- */

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }

const char *fmi2GetVersion(void) { return fmi2Version; }

static int is_log_category(const char *name)
{
    for (const char *const *k = FMI2_MODEL.log_categories; *k != NULL; k++) {
        if (strcmp(name, *k) == 0) {
            return 1;
        }
    }
    return 0;
}

fmi2Status fmi2SetDebugLogging(fmi2Component comp, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[])
{
    Instance *c = (Instance *)comp;
    REQUIRE_MODE(c, "fmi2SetDebugLogging", ANY_MODE);
    for (size_t i = 0; i < nCategories; i++) {
        if (!is_log_category(categories[i])) {
            char known[256] = "";
            for (const char *const *k = FMI2_MODEL.log_categories; *k != NULL; k++) {
                snprintf(known + strlen(known), sizeof known - strlen(known), "%s%s",
                         k == FMI2_MODEL.log_categories ? "" : ", ", *k);
            }
            FAIL(c, "fmi2SetDebugLogging: unknown log category '%s' (categories of %s: %s)",
                 categories[i], FMI2_MODEL.identifier, known);
        }
    }
    c->logging_on = loggingOn;
    return fmi2OK;
}

/* ------------------------------------------------------------------------
 * Creation and destruction of instances
 * --------------------------------------------------------------------- */

static const char *offered_types(void)
{
    switch (FMI2_MODEL.types) {
    case M(fmi2ModelExchange): return "Model Exchange only";
    case M(fmi2CoSimulation): return "Co-Simulation only";
    }
    return "Model Exchange (fmuType 0) and Co-Simulation (fmuType 1)";
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn)
{
    (void)fmuResourceLocation; /* the models need no resources */
    (void)visible;             /* nothing to show */
    if (functions == NULL || functions->allocateMemory == NULL || functions->freeMemory == NULL) {
        return NULL; /* nowhere to log to, and no allocator to use */
    }
    const char *name = instanceName != NULL ? instanceName : FMI2_MODEL.identifier;
    Instance *c = (Instance *)functions->allocateMemory(1, FMI2_MODEL.instance_size);
    if (c == NULL) {
        return NULL;
    }
    c->cb = *functions;
    c->logging_on = loggingOn;
    c->type = fmuType;
    c->instance_name = (char *)functions->allocateMemory(strlen(name) + 1, 1);
    if (c->instance_name == NULL) {
        functions->freeMemory(c);
        return NULL;
    }
    strcpy(c->instance_name, name);

    if (fmuGUID == NULL || strcmp(fmuGUID, FMI2_MODEL.guid) != 0) {
        log_message(c, fmi2Error, LOG_ERROR,
                    "fmi2Instantiate: GUID '%s' does not match this binary's %s; the "
                    "modelDescription.xml and the shared library come from different builds",
                    fmuGUID != NULL ? fmuGUID : "(null)", FMI2_MODEL.guid);
        fmi2FreeInstance(c);
        return NULL;
    }
    if ((fmuType != fmi2ModelExchange && fmuType != fmi2CoSimulation) ||
        !(M(fmuType) & FMI2_MODEL.types)) {
        log_message(c, fmi2Error, LOG_ERROR,
                    "fmi2Instantiate: %s offers %s (fmuType %d requested)",
                    FMI2_MODEL.identifier, offered_types(), (int)fmuType);
        fmi2FreeInstance(c);
        return NULL;
    }
    FMI2_MODEL.reset(c);
    c->mode = MODE_INSTANTIATED;
    return c;
}

void fmi2FreeInstance(fmi2Component comp)
{
    Instance *c = (Instance *)comp;
    if (c == NULL) {
        return;
    }
    fmi2CallbackFreeMemory free_memory = c->cb.freeMemory;
    free_memory(c->instance_name);
    free_memory(c);
}

/* ------------------------------------------------------------------------
 * Initialization, termination, reset
 * --------------------------------------------------------------------- */

fmi2Status fmi2SetupExperiment(fmi2Component comp, fmi2Boolean toleranceDefined,
                               fmi2Real tolerance, fmi2Real startTime,
                               fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{
    Instance *c = (Instance *)comp;
    (void)toleranceDefined; /* a co-simulation step of these models is exact; Model */
    (void)tolerance;        /* Exchange leaves the tolerance to the importer's solver */
    (void)stopTimeDefined;  /* the models are valid for all t */
    (void)stopTime;
    REQUIRE_MODE(c, "fmi2SetupExperiment", M(MODE_INSTANTIATED));
    *FMI2_MODEL.clock(c) = startTime;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component comp)
{
    Instance *c = (Instance *)comp;
    REQUIRE_MODE(c, "fmi2EnterInitializationMode", M(MODE_INSTANTIATED));
    c->mode = MODE_INITIALIZATION;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component comp)
{
    Instance *c = (Instance *)comp;
    REQUIRE_MODE(c, "fmi2ExitInitializationMode", M(MODE_INITIALIZATION));
    /* On a refusal the instance stays in Initialization Mode, so that the
     * importer can correct the value and try again. */
    if (FMI2_MODEL.check_start(c) != fmi2OK) {
        return fmi2Error;
    }
    c->mode = c->type == fmi2CoSimulation ? MODE_STEP : MODE_EVENT;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component comp)
{
    Instance *c = (Instance *)comp;
    REQUIRE_MODE(c, "fmi2Terminate", M(MODE_STEP) | M(MODE_EVENT) | M(MODE_CONTINUOUS));
    c->mode = MODE_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component comp)
{
    Instance *c = (Instance *)comp;
    REQUIRE_MODE(c, "fmi2Reset", ANY_MODE);
    FMI2_MODEL.reset(c);
    c->mode = MODE_INSTANTIATED;
    return fmi2OK;
}

/* ------------------------------------------------------------------------
 * Integer, Boolean and String variables: most models have none, so an
 * empty request succeeds and any value reference is an error.  The Integer
 * and Boolean ones are weak: a model that has such variables (CCounter)
 * defines its own.
 * --------------------------------------------------------------------- */

#define NO_VARIABLES_OF_TYPE(function, type_name)                                                  \
    Instance *c = (Instance *)comp;                                                                \
    (void)value;                                                                                   \
    REQUIRE_MODE(c, function, ANY_MODE);                                                           \
    if (nvr > 0) {                                                                                 \
        FAIL(c, "%s: the model has no " type_name " variables (value reference %u requested)",     \
             function, vr[0]);                                                                     \
    }                                                                                              \
    return fmi2OK

__attribute__((weak)) fmi2Status fmi2GetInteger(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Integer value[])
{
    NO_VARIABLES_OF_TYPE("fmi2GetInteger", "Integer");
}

__attribute__((weak)) fmi2Status fmi2GetBoolean(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Boolean value[])
{
    NO_VARIABLES_OF_TYPE("fmi2GetBoolean", "Boolean");
}

fmi2Status fmi2GetString(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                         fmi2String value[])
{
    NO_VARIABLES_OF_TYPE("fmi2GetString", "String");
}

__attribute__((weak)) fmi2Status fmi2SetInteger(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Integer value[])
{
    NO_VARIABLES_OF_TYPE("fmi2SetInteger", "Integer");
}

__attribute__((weak)) fmi2Status fmi2SetBoolean(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Boolean value[])
{
    NO_VARIABLES_OF_TYPE("fmi2SetBoolean", "Boolean");
}

fmi2Status fmi2SetString(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                         const fmi2String value[])
{
    NO_VARIABLES_OF_TYPE("fmi2SetString", "String");
}

/* ------------------------------------------------------------------------
 * FMU state and partial derivatives: most models offer neither (weak: a
 * model that does, CActuator, defines its own)
 * --------------------------------------------------------------------- */

#define NO_STATE "canGetAndSetFMUstate is false"

__attribute__((weak)) fmi2Status fmi2GetFMUstate(fmi2Component comp, fmi2FMUstate *FMUstate)
{
    (void)FMUstate;
    UNSUPPORTED("fmi2GetFMUstate", NO_STATE);
}

__attribute__((weak)) fmi2Status fmi2SetFMUstate(fmi2Component comp, fmi2FMUstate FMUstate)
{
    (void)FMUstate;
    UNSUPPORTED("fmi2SetFMUstate", NO_STATE);
}

__attribute__((weak)) fmi2Status fmi2FreeFMUstate(fmi2Component comp, fmi2FMUstate *FMUstate)
{
    (void)FMUstate;
    UNSUPPORTED("fmi2FreeFMUstate", NO_STATE);
}

__attribute__((weak)) fmi2Status fmi2SerializedFMUstateSize(fmi2Component comp, fmi2FMUstate FMUstate, size_t *size)
{
    (void)FMUstate;
    (void)size;
    UNSUPPORTED("fmi2SerializedFMUstateSize", NO_STATE);
}

__attribute__((weak)) fmi2Status fmi2SerializeFMUstate(fmi2Component comp, fmi2FMUstate FMUstate,
                                 fmi2Byte serializedState[], size_t size)
{
    (void)FMUstate;
    (void)serializedState;
    (void)size;
    UNSUPPORTED("fmi2SerializeFMUstate", NO_STATE);
}

__attribute__((weak)) fmi2Status fmi2DeSerializeFMUstate(fmi2Component comp, const fmi2Byte serializedState[],
                                   size_t size, fmi2FMUstate *FMUstate)
{
    (void)serializedState;
    (void)size;
    (void)FMUstate;
    UNSUPPORTED("fmi2DeSerializeFMUstate", NO_STATE);
}

__attribute__((weak)) fmi2Status fmi2GetDirectionalDerivative(fmi2Component comp, const fmi2ValueReference vUnknown_ref[],
                                        size_t nUnknown, const fmi2ValueReference vKnown_ref[],
                                        size_t nKnown, const fmi2Real dvKnown[],
                                        fmi2Real dvUnknown[])
{
    (void)vUnknown_ref;
    (void)nUnknown;
    (void)vKnown_ref;
    (void)nKnown;
    (void)dvKnown;
    (void)dvUnknown;
    UNSUPPORTED("fmi2GetDirectionalDerivative", "providesDirectionalDerivative is false");
}

/* ------------------------------------------------------------------------
 * Co-Simulation
 * --------------------------------------------------------------------- */

fmi2Status fmi2SetRealInputDerivatives(fmi2Component comp, const fmi2ValueReference vr[],
                                       size_t nvr, const fmi2Integer order[],
                                       const fmi2Real value[])
{
    Instance *c = (Instance *)comp;
    (void)vr;
    (void)order;
    (void)value;
    REQUIRE_MODE(c, "fmi2SetRealInputDerivatives", ANY_MODE);
    if (nvr > 0) {
        FAIL(c, "fmi2SetRealInputDerivatives: input derivatives are not supported "
                "(canInterpolateInputs is false); inputs are held constant over a step");
    }
    return fmi2OK;
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component comp, const fmi2ValueReference vr[],
                                        size_t nvr, const fmi2Integer order[], fmi2Real value[])
{
    Instance *c = (Instance *)comp;
    REQUIRE_MODE(c, "fmi2GetRealOutputDerivatives", ANY_MODE);
    if (FMI2_MODEL.output_derivatives != NULL) {
        return FMI2_MODEL.output_derivatives(c, vr, nvr, order, value);
    }
    if (nvr > 0) {
        FAIL(c, "fmi2GetRealOutputDerivatives: output derivatives are not provided "
                "(maxOutputDerivativeOrder is 0)");
    }
    return fmi2OK;
}

fmi2Status fmi2DoStep(fmi2Component comp, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize, fmi2Boolean noSetFMUStatePriorToCurrentPoint)
{
    Instance *c = (Instance *)comp;
    (void)noSetFMUStatePriorToCurrentPoint; /* a model's state costs nothing to keep */
    REQUIRE_MODE(c, "fmi2DoStep", M(MODE_STEP));
    const double h = communicationStepSize;
    if (!(h >= 0.0) || !isfinite(h)) {
        FAIL(c, "fmi2DoStep at t = %.17g s: communication step size %g s is not a finite "
                "non-negative number", currentCommunicationPoint, h);
    }
    return FMI2_MODEL.do_step(c, currentCommunicationPoint, h);
}

fmi2Status fmi2CancelStep(fmi2Component comp)
{
    UNSUPPORTED("fmi2CancelStep", "fmi2DoStep is synchronous, there is no step to cancel");
}

fmi2Status fmi2GetStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Status *value)
{
    Instance *c = (Instance *)comp;
    (void)value;
    REQUIRE_MODE(c, "fmi2GetStatus", ANY_MODE);
    FAIL(c, "fmi2GetStatus: status kind %d is not available; fmi2DoStep is synchronous and "
            "never returns fmi2Pending", (int)s);
}

fmi2Status fmi2GetRealStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Real *value)
{
    Instance *c = (Instance *)comp;
    REQUIRE_MODE(c, "fmi2GetRealStatus", ANY_MODE);
    if (s != fmi2LastSuccessfulTime) {
        FAIL(c, "fmi2GetRealStatus: only fmi2LastSuccessfulTime (%d) is available, not %d",
             (int)fmi2LastSuccessfulTime, (int)s);
    }
    *value = *FMI2_MODEL.clock(c);
    return fmi2OK;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Integer *value)
{
    Instance *c = (Instance *)comp;
    (void)value;
    REQUIRE_MODE(c, "fmi2GetIntegerStatus", ANY_MODE);
    FAIL(c, "fmi2GetIntegerStatus: status kind %d is not available", (int)s);
}

fmi2Status fmi2GetBooleanStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Boolean *value)
{
    Instance *c = (Instance *)comp;
    REQUIRE_MODE(c, "fmi2GetBooleanStatus", ANY_MODE);
    if (s != fmi2Terminated) {
        FAIL(c, "fmi2GetBooleanStatus: only fmi2Terminated (%d) is available, not %d",
             (int)fmi2Terminated, (int)s);
    }
    *value = fmi2False; /* the slave never asks to stop */
    return fmi2OK;
}

fmi2Status fmi2GetStringStatus(fmi2Component comp, const fmi2StatusKind s, fmi2String *value)
{
    Instance *c = (Instance *)comp;
    (void)value;
    REQUIRE_MODE(c, "fmi2GetStringStatus", ANY_MODE);
    FAIL(c, "fmi2GetStringStatus: status kind %d is not available", (int)s);
}
