/*
 * CActuator: the actuator of DESIGN.md eq. (18) as an FMI 2.0 FMU for both
 * Co-Simulation and Model Exchange, written in plain C so that a master can
 * be shown to run a component that was not built with pythonfmu.
 *
 *   Co-Simulation:  fmi2DoStep integrates exactly for cmd held over the step.
 *   Model Exchange: continuous states tau[1..6], derivatives H tau + cmd,
 *                   no event indicators, no time events.
 *
 * Value references (see actuator_model.h and modelDescription.xml):
 *   0 time, 1..6 tau[i], 7..12 der(tau[i]), 13..18 cmd[i], 19..24 H[i].
 */
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "actuator_model.h"

/* Must equal the guid attribute of modelDescription.xml; fmus/cbuild.py
 * checks that it does before compiling. */
#define MODEL_GUID "{5b0b7d0e-3c1a-4f6e-9a57-2f1d6c0a8e21}"

typedef enum {
    MODE_INSTANTIATED,
    MODE_INITIALIZATION,
    MODE_STEP,       /* Co-Simulation, after initialization */
    MODE_EVENT,      /* Model Exchange */
    MODE_CONTINUOUS, /* Model Exchange */
    MODE_TERMINATED
} Mode;

typedef struct {
    ActuatorState s;
    Mode mode;
} Snapshot;

typedef struct {
    Snapshot now;
    fmi2Type type;
    char *instance_name;
    fmi2CallbackFunctions cb;
    fmi2Boolean logging_on;
} Component;

/* ------------------------------------------------------------------------
 * Logging
 * --------------------------------------------------------------------- */

static const char *const LOG_ERROR = "logStatusError";
static const char *const LOG_WARNING = "logStatusWarning";

/* Errors and warnings are always reported: a host that did not switch on
 * debug logging still needs to learn why a call failed.  The message is
 * formatted here because some hosts (fmpy's ctypes logger, for one) do not
 * expand the variadic arguments. */
__attribute__((format(printf, 4, 5))) static void
log_message(const Component *c, fmi2Status status, const char *category, const char *fmt, ...)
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

#define FAIL(c, ...)                                                                               \
    do {                                                                                           \
        log_message((c), fmi2Error, LOG_ERROR, __VA_ARGS__);                                       \
        return fmi2Error;                                                                          \
    } while (0)

static const char *mode_name(Mode m)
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

/* Return fmi2Error (after logging) unless c may call `function` in its current mode. */
#define REQUIRE_MODE(c, function, allowed)                                                         \
    do {                                                                                           \
        if ((c) == NULL) {                                                                         \
            return fmi2Error;                                                                      \
        }                                                                                          \
        if (!((1u << (c)->now.mode) & (allowed))) {                                                \
            FAIL((c), "%s is not allowed in %s", (function), mode_name((c)->now.mode));            \
        }                                                                                          \
    } while (0)

#define M(mode) (1u << (mode))
#define ANY_LIVE_MODE                                                                              \
    (M(MODE_INSTANTIATED) | M(MODE_INITIALIZATION) | M(MODE_STEP) | M(MODE_EVENT) |                \
     M(MODE_CONTINUOUS) | M(MODE_TERMINATED))

/* ------------------------------------------------------------------------
 * Inquire version numbers and set logging status
 * --------------------------------------------------------------------- */

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }

const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component comp, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[])
{
    Component *c = (Component *)comp;
    REQUIRE_MODE(c, "fmi2SetDebugLogging", ANY_LIVE_MODE);
    for (size_t i = 0; i < nCategories; i++) {
        if (strcmp(categories[i], LOG_ERROR) != 0 && strcmp(categories[i], LOG_WARNING) != 0) {
            FAIL(c, "fmi2SetDebugLogging: unknown log category '%s' (categories are %s, %s)",
                 categories[i], LOG_ERROR, LOG_WARNING);
        }
    }
    c->logging_on = loggingOn;
    return fmi2OK;
}

/* ------------------------------------------------------------------------
 * Creation and destruction of instances
 * --------------------------------------------------------------------- */

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn)
{
    (void)fmuResourceLocation; /* the model needs no resources */
    (void)visible;             /* nothing to show */
    if (functions == NULL || functions->allocateMemory == NULL || functions->freeMemory == NULL) {
        return NULL; /* nowhere to log to, and no allocator to use */
    }
    const char *name = instanceName != NULL ? instanceName : "CActuator";
    Component *c = (Component *)functions->allocateMemory(1, sizeof(Component));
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

    if (fmuGUID == NULL || strcmp(fmuGUID, MODEL_GUID) != 0) {
        log_message(c, fmi2Error, LOG_ERROR,
                    "fmi2Instantiate: GUID '%s' does not match this binary's %s; the "
                    "modelDescription.xml and the shared library come from different builds",
                    fmuGUID != NULL ? fmuGUID : "(null)", MODEL_GUID);
        fmi2FreeInstance(c);
        return NULL;
    }
    if (fmuType != fmi2ModelExchange && fmuType != fmi2CoSimulation) {
        log_message(c, fmi2Error, LOG_ERROR,
                    "fmi2Instantiate: fmuType %d is neither fmi2ModelExchange (0) nor "
                    "fmi2CoSimulation (1)", (int)fmuType);
        fmi2FreeInstance(c);
        return NULL;
    }
    act_reset(&c->now.s);
    c->now.mode = MODE_INSTANTIATED;
    return c;
}

void fmi2FreeInstance(fmi2Component comp)
{
    Component *c = (Component *)comp;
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
    Component *c = (Component *)comp;
    (void)toleranceDefined; /* the co-simulation step is exact; ME leaves */
    (void)tolerance;        /* the tolerance to the importer's solver      */
    (void)stopTimeDefined;  /* the model is valid for all t */
    (void)stopTime;
    REQUIRE_MODE(c, "fmi2SetupExperiment", M(MODE_INSTANTIATED));
    c->now.s.time = startTime;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component comp)
{
    Component *c = (Component *)comp;
    REQUIRE_MODE(c, "fmi2EnterInitializationMode", M(MODE_INSTANTIATED));
    c->now.mode = MODE_INITIALIZATION;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component comp)
{
    Component *c = (Component *)comp;
    REQUIRE_MODE(c, "fmi2ExitInitializationMode", M(MODE_INITIALIZATION));
    const int i = act_first_unstable_pole(&c->now.s);
    if (i >= 0) {
        /* The instance stays in Initialization Mode so that the importer can
         * correct the parameter and try again. */
        FAIL(c,
             "parameter H[%d] = %g 1/s is not a stable pole: eq. (18) needs H[i] < 0 "
             "(Hurwitz H); set H[%d] to a negative value (default %g)",
             i + 1, c->now.s.H[i], i + 1, ACT_H_DEFAULT);
    }
    for (int k = 0; k < ACT_N; k++) {
        if (!isfinite(c->now.s.tau[k])) {
            FAIL(c, "start value tau[%d] = %g is not finite; give tau[%d] a finite start value",
                 k + 1, c->now.s.tau[k], k + 1);
        }
    }
    c->now.mode = c->type == fmi2CoSimulation ? MODE_STEP : MODE_EVENT;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component comp)
{
    Component *c = (Component *)comp;
    REQUIRE_MODE(c, "fmi2Terminate", M(MODE_STEP) | M(MODE_EVENT) | M(MODE_CONTINUOUS));
    c->now.mode = MODE_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component comp)
{
    Component *c = (Component *)comp;
    REQUIRE_MODE(c, "fmi2Reset", ANY_LIVE_MODE);
    act_reset(&c->now.s);
    c->now.mode = MODE_INSTANTIATED;
    return fmi2OK;
}

/* ------------------------------------------------------------------------
 * Getting and setting variable values
 * --------------------------------------------------------------------- */

fmi2Status fmi2GetReal(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                       fmi2Real value[])
{
    Component *c = (Component *)comp;
    REQUIRE_MODE(c, "fmi2GetReal", ANY_LIVE_MODE);
    const ActuatorState *s = &c->now.s;
    for (size_t k = 0; k < nvr; k++) {
        const fmi2ValueReference r = vr[k];
        if (r == VR_TIME) {
            value[k] = s->time;
        } else if (r >= VR_TAU && r < VR_TAU + ACT_N) {
            value[k] = s->tau[r - VR_TAU];
        } else if (r >= VR_DER_TAU && r < VR_DER_TAU + ACT_N) {
            const unsigned i = r - VR_DER_TAU;
            value[k] = s->H[i] * s->tau[i] + s->cmd[i];
        } else if (r >= VR_CMD && r < VR_CMD + ACT_N) {
            value[k] = s->cmd[r - VR_CMD];
        } else if (r >= VR_H && r < VR_H + ACT_N) {
            value[k] = s->H[r - VR_H];
        } else {
            FAIL(c, "fmi2GetReal: no Real variable has value reference %u (valid: 0..%u)", r,
                 VR_COUNT - 1);
        }
    }
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                       const fmi2Real value[])
{
    Component *c = (Component *)comp;
    REQUIRE_MODE(c, "fmi2SetReal",
                 M(MODE_INSTANTIATED) | M(MODE_INITIALIZATION) | M(MODE_STEP) | M(MODE_EVENT) |
                     M(MODE_CONTINUOUS));
    ActuatorState *s = &c->now.s;
    const int before_start = c->now.mode == MODE_INSTANTIATED || c->now.mode == MODE_INITIALIZATION;
    char name[32];
    for (size_t k = 0; k < nvr; k++) {
        const fmi2ValueReference r = vr[k];
        if (r >= VR_CMD && r < VR_CMD + ACT_N) {
            s->cmd[r - VR_CMD] = value[k];
        } else if (r >= VR_H && r < VR_H + ACT_N && before_start) {
            s->H[r - VR_H] = value[k];
        } else if (r >= VR_TAU && r < VR_TAU + ACT_N && before_start) {
            s->tau[r - VR_TAU] = value[k];
        } else if (r < VR_COUNT) {
            /* H is a fixed parameter and tau a state: after initialization
             * only the inputs may change (fmi2SetContinuousStates sets tau in
             * Model Exchange). */
            FAIL(c, "fmi2SetReal: %s cannot be set in %s (after initialization only cmd[1..6] "
                    "can be set)", act_variable_name(r, name, sizeof name), mode_name(c->now.mode));
        } else {
            FAIL(c, "fmi2SetReal: no Real variable has value reference %u (valid: 0..%u)", r,
                 VR_COUNT - 1);
        }
    }
    return fmi2OK;
}

/* The model has no Integer, Boolean or String variables: an empty request
 * succeeds, any value reference is an error. */
#define NO_VARIABLES_OF_TYPE(function, type_name)                                                  \
    Component *c = (Component *)comp;                                                              \
    (void)value;                                                                                   \
    REQUIRE_MODE(c, function, ANY_LIVE_MODE);                                                      \
    if (nvr > 0) {                                                                                 \
        FAIL(c, "%s: the model has no " type_name " variables (value reference %u requested)",     \
             function, vr[0]);                                                                     \
    }                                                                                              \
    return fmi2OK

fmi2Status fmi2GetInteger(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Integer value[])
{
    NO_VARIABLES_OF_TYPE("fmi2GetInteger", "Integer");
}

fmi2Status fmi2GetBoolean(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Boolean value[])
{
    NO_VARIABLES_OF_TYPE("fmi2GetBoolean", "Boolean");
}

fmi2Status fmi2GetString(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                         fmi2String value[])
{
    NO_VARIABLES_OF_TYPE("fmi2GetString", "String");
}

fmi2Status fmi2SetInteger(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Integer value[])
{
    NO_VARIABLES_OF_TYPE("fmi2SetInteger", "Integer");
}

fmi2Status fmi2SetBoolean(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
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
 * FMU state: a snapshot is a copy of the model state and the mode, so a
 * restore is bit-identical.  The serialized form is that copy behind a
 * header that rejects a buffer from another model or build.
 * --------------------------------------------------------------------- */

#define SNAPSHOT_MAGIC 0x43416374u /* "CAct" */

typedef struct {
    unsigned magic;
    unsigned size;
} SnapshotHeader;

fmi2Status fmi2GetFMUstate(fmi2Component comp, fmi2FMUstate *FMUstate)
{
    Component *c = (Component *)comp;
    REQUIRE_MODE(c, "fmi2GetFMUstate", ANY_LIVE_MODE);
    Snapshot *snap = (Snapshot *)*FMUstate;
    if (snap == NULL) {
        snap = (Snapshot *)c->cb.allocateMemory(1, sizeof(Snapshot));
        if (snap == NULL) {
            FAIL(c, "fmi2GetFMUstate: out of memory for a %zu-byte state", sizeof(Snapshot));
        }
    }
    *snap = c->now;
    *FMUstate = snap;
    return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component comp, fmi2FMUstate FMUstate)
{
    Component *c = (Component *)comp;
    REQUIRE_MODE(c, "fmi2SetFMUstate", ANY_LIVE_MODE);
    if (FMUstate == NULL) {
        FAIL(c, "fmi2SetFMUstate: the state is NULL; pass one from fmi2GetFMUstate");
    }
    c->now = *(const Snapshot *)FMUstate;
    return fmi2OK;
}

fmi2Status fmi2FreeFMUstate(fmi2Component comp, fmi2FMUstate *FMUstate)
{
    Component *c = (Component *)comp;
    REQUIRE_MODE(c, "fmi2FreeFMUstate", ANY_LIVE_MODE);
    if (FMUstate != NULL && *FMUstate != NULL) {
        c->cb.freeMemory(*FMUstate);
        *FMUstate = NULL;
    }
    return fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component comp, fmi2FMUstate FMUstate, size_t *size)
{
    Component *c = (Component *)comp;
    (void)FMUstate; /* every snapshot has the same size */
    REQUIRE_MODE(c, "fmi2SerializedFMUstateSize", ANY_LIVE_MODE);
    *size = sizeof(SnapshotHeader) + sizeof(Snapshot);
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component comp, fmi2FMUstate FMUstate,
                                 fmi2Byte serializedState[], size_t size)
{
    Component *c = (Component *)comp;
    REQUIRE_MODE(c, "fmi2SerializeFMUstate", ANY_LIVE_MODE);
    const size_t need = sizeof(SnapshotHeader) + sizeof(Snapshot);
    if (FMUstate == NULL || size < need) {
        FAIL(c, "fmi2SerializeFMUstate: need a state and a buffer of %zu bytes (got %zu); ask "
                "fmi2SerializedFMUstateSize", need, size);
    }
    const SnapshotHeader header = {SNAPSHOT_MAGIC, (unsigned)sizeof(Snapshot)};
    memcpy(serializedState, &header, sizeof header);
    memcpy(serializedState + sizeof header, FMUstate, sizeof(Snapshot));
    return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component comp, const fmi2Byte serializedState[],
                                   size_t size, fmi2FMUstate *FMUstate)
{
    Component *c = (Component *)comp;
    REQUIRE_MODE(c, "fmi2DeSerializeFMUstate", ANY_LIVE_MODE);
    SnapshotHeader header;
    const size_t need = sizeof header + sizeof(Snapshot);
    if (size != need) {
        FAIL(c, "fmi2DeSerializeFMUstate: %zu bytes given, a CActuator state has %zu", size,
             need);
    }
    memcpy(&header, serializedState, sizeof header);
    if (header.magic != SNAPSHOT_MAGIC || header.size != sizeof(Snapshot)) {
        FAIL(c, "fmi2DeSerializeFMUstate: the bytes are not a state serialized by this CActuator "
                "build");
    }
    fmi2FMUstate target = *FMUstate;
    if (target == NULL) {
        target = c->cb.allocateMemory(1, sizeof(Snapshot));
        if (target == NULL) {
            FAIL(c, "fmi2DeSerializeFMUstate: out of memory for a %zu-byte state",
                 sizeof(Snapshot));
        }
    }
    memcpy(target, serializedState + sizeof header, sizeof(Snapshot));
    *FMUstate = target;
    return fmi2OK;
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component comp, const fmi2ValueReference vUnknown_ref[],
                                        size_t nUnknown, const fmi2ValueReference vKnown_ref[],
                                        size_t nKnown, const fmi2Real dvKnown[],
                                        fmi2Real dvUnknown[])
{
    Component *c = (Component *)comp;
    (void)vUnknown_ref;
    (void)nUnknown;
    (void)vKnown_ref;
    (void)nKnown;
    (void)dvKnown;
    (void)dvUnknown;
    REQUIRE_MODE(c, "fmi2GetDirectionalDerivative", ANY_LIVE_MODE);
    FAIL(c, "fmi2GetDirectionalDerivative is not provided (providesDirectionalDerivative is "
            "false); the Jacobian is diag(H[1..6]) with respect to tau and the identity with "
            "respect to cmd");
}

/* ------------------------------------------------------------------------
 * Model Exchange
 * --------------------------------------------------------------------- */

fmi2Status fmi2EnterEventMode(fmi2Component comp)
{
    Component *c = (Component *)comp;
    REQUIRE_MODE(c, "fmi2EnterEventMode", M(MODE_EVENT) | M(MODE_CONTINUOUS));
    c->now.mode = MODE_EVENT;
    return fmi2OK;
}

fmi2Status fmi2NewDiscreteStates(fmi2Component comp, fmi2EventInfo *eventInfo)
{
    Component *c = (Component *)comp;
    REQUIRE_MODE(c, "fmi2NewDiscreteStates", M(MODE_EVENT));
    /* The model has no discrete states and no events of its own. */
    eventInfo->newDiscreteStatesNeeded = fmi2False;
    eventInfo->terminateSimulation = fmi2False;
    eventInfo->nominalsOfContinuousStatesChanged = fmi2False;
    eventInfo->valuesOfContinuousStatesChanged = fmi2False;
    eventInfo->nextEventTimeDefined = fmi2False;
    eventInfo->nextEventTime = 0.0;
    return fmi2OK;
}

fmi2Status fmi2EnterContinuousTimeMode(fmi2Component comp)
{
    Component *c = (Component *)comp;
    REQUIRE_MODE(c, "fmi2EnterContinuousTimeMode", M(MODE_EVENT));
    c->now.mode = MODE_CONTINUOUS;
    return fmi2OK;
}

fmi2Status fmi2CompletedIntegratorStep(fmi2Component comp,
                                       fmi2Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi2Boolean *enterEventMode,
                                       fmi2Boolean *terminateSimulation)
{
    Component *c = (Component *)comp;
    (void)noSetFMUStatePriorToCurrentPoint; /* snapshots are kept by the importer */
    REQUIRE_MODE(c, "fmi2CompletedIntegratorStep", M(MODE_CONTINUOUS));
    *enterEventMode = fmi2False;
    *terminateSimulation = fmi2False;
    return fmi2OK;
}

fmi2Status fmi2SetTime(fmi2Component comp, fmi2Real time)
{
    Component *c = (Component *)comp;
    REQUIRE_MODE(c, "fmi2SetTime", M(MODE_EVENT) | M(MODE_CONTINUOUS));
    c->now.s.time = time;
    return fmi2OK;
}

static fmi2Status check_nx(Component *c, const char *function, size_t nx)
{
    if (nx != ACT_N) {
        FAIL(c, "%s: nx = %zu, but the model has %d continuous states (tau[1..6])", function, nx,
             ACT_N);
    }
    return fmi2OK;
}

fmi2Status fmi2SetContinuousStates(fmi2Component comp, const fmi2Real x[], size_t nx)
{
    Component *c = (Component *)comp;
    REQUIRE_MODE(c, "fmi2SetContinuousStates", M(MODE_EVENT) | M(MODE_CONTINUOUS));
    if (check_nx(c, "fmi2SetContinuousStates", nx) != fmi2OK) {
        return fmi2Error;
    }
    memcpy(c->now.s.tau, x, sizeof c->now.s.tau);
    return fmi2OK;
}

fmi2Status fmi2GetDerivatives(fmi2Component comp, fmi2Real derivatives[], size_t nx)
{
    Component *c = (Component *)comp;
    REQUIRE_MODE(c, "fmi2GetDerivatives",
                 M(MODE_INITIALIZATION) | M(MODE_EVENT) | M(MODE_CONTINUOUS) | M(MODE_TERMINATED));
    if (check_nx(c, "fmi2GetDerivatives", nx) != fmi2OK) {
        return fmi2Error;
    }
    const int i = act_first_nonfinite_cmd(&c->now.s);
    if (i >= 0) {
        FAIL(c, "fmi2GetDerivatives at t = %.17g s: input cmd[%d] = %g is not finite; check the "
                "signal connected to cmd[%d]", c->now.s.time, i + 1, c->now.s.cmd[i], i + 1);
    }
    act_derivatives(&c->now.s, derivatives);
    return fmi2OK;
}

fmi2Status fmi2GetEventIndicators(fmi2Component comp, fmi2Real eventIndicators[], size_t ni)
{
    Component *c = (Component *)comp;
    (void)eventIndicators;
    REQUIRE_MODE(c, "fmi2GetEventIndicators", ANY_LIVE_MODE);
    if (ni != 0) {
        FAIL(c, "fmi2GetEventIndicators: ni = %zu, but the model has no event indicators", ni);
    }
    return fmi2OK;
}

fmi2Status fmi2GetContinuousStates(fmi2Component comp, fmi2Real x[], size_t nx)
{
    Component *c = (Component *)comp;
    REQUIRE_MODE(c, "fmi2GetContinuousStates", ANY_LIVE_MODE);
    if (check_nx(c, "fmi2GetContinuousStates", nx) != fmi2OK) {
        return fmi2Error;
    }
    memcpy(x, c->now.s.tau, sizeof c->now.s.tau);
    return fmi2OK;
}

fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component comp, fmi2Real x_nominal[], size_t nx)
{
    Component *c = (Component *)comp;
    REQUIRE_MODE(c, "fmi2GetNominalsOfContinuousStates", ANY_LIVE_MODE);
    if (check_nx(c, "fmi2GetNominalsOfContinuousStates", nx) != fmi2OK) {
        return fmi2Error;
    }
    /* No better scale is known a priori: tau ranges from N to hundreds of N. */
    for (int i = 0; i < ACT_N; i++) {
        x_nominal[i] = 1.0;
    }
    return fmi2OK;
}

/* ------------------------------------------------------------------------
 * Co-Simulation
 * --------------------------------------------------------------------- */

fmi2Status fmi2SetRealInputDerivatives(fmi2Component comp, const fmi2ValueReference vr[],
                                       size_t nvr, const fmi2Integer order[],
                                       const fmi2Real value[])
{
    Component *c = (Component *)comp;
    (void)vr;
    (void)order;
    (void)value;
    REQUIRE_MODE(c, "fmi2SetRealInputDerivatives", ANY_LIVE_MODE);
    if (nvr > 0) {
        FAIL(c, "fmi2SetRealInputDerivatives: input derivatives are not supported "
                "(canInterpolateInputs is false); cmd is held constant over a step");
    }
    return fmi2OK;
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component comp, const fmi2ValueReference vr[],
                                        size_t nvr, const fmi2Integer order[], fmi2Real value[])
{
    Component *c = (Component *)comp;
    (void)vr;
    (void)order;
    (void)value;
    REQUIRE_MODE(c, "fmi2GetRealOutputDerivatives", ANY_LIVE_MODE);
    if (nvr > 0) {
        FAIL(c, "fmi2GetRealOutputDerivatives: output derivatives are not provided "
                "(maxOutputDerivativeOrder is 0)");
    }
    return fmi2OK;
}

fmi2Status fmi2DoStep(fmi2Component comp, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize, fmi2Boolean noSetFMUStatePriorToCurrentPoint)
{
    Component *c = (Component *)comp;
    (void)noSetFMUStatePriorToCurrentPoint; /* a snapshot costs nothing to keep */
    REQUIRE_MODE(c, "fmi2DoStep", M(MODE_STEP));
    const double h = communicationStepSize;
    if (!(h >= 0.0) || !isfinite(h)) {
        FAIL(c, "fmi2DoStep at t = %.17g s: communication step size %g s is not a finite "
                "non-negative number", currentCommunicationPoint, h);
    }
    const int i = act_first_nonfinite_cmd(&c->now.s);
    if (i >= 0) {
        FAIL(c, "fmi2DoStep at t = %.17g s: input cmd[%d] = %g is not finite, so tau[%d] cannot "
                "be integrated; the state is left at its value before the step. Check the signal "
                "connected to cmd[%d]", currentCommunicationPoint, i + 1, c->now.s.cmd[i], i + 1,
             i + 1);
    }
    /* The model is autonomous, so the master's clock is taken as is: a step
     * after fmi2SetFMUstate or with accumulated rounding in t needs no
     * reconciliation. */
    c->now.s.time = currentCommunicationPoint;
    act_exact_step(&c->now.s, h);
    return fmi2OK;
}

fmi2Status fmi2CancelStep(fmi2Component comp)
{
    Component *c = (Component *)comp;
    REQUIRE_MODE(c, "fmi2CancelStep", ANY_LIVE_MODE);
    FAIL(c, "fmi2CancelStep: fmi2DoStep is synchronous, there is no step to cancel");
}

fmi2Status fmi2GetStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Status *value)
{
    Component *c = (Component *)comp;
    (void)value;
    REQUIRE_MODE(c, "fmi2GetStatus", ANY_LIVE_MODE);
    FAIL(c, "fmi2GetStatus: status kind %d is not available; fmi2DoStep is synchronous and "
            "never returns fmi2Pending", (int)s);
}

fmi2Status fmi2GetRealStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Real *value)
{
    Component *c = (Component *)comp;
    REQUIRE_MODE(c, "fmi2GetRealStatus", ANY_LIVE_MODE);
    if (s != fmi2LastSuccessfulTime) {
        FAIL(c, "fmi2GetRealStatus: only fmi2LastSuccessfulTime (%d) is available, not %d",
             (int)fmi2LastSuccessfulTime, (int)s);
    }
    *value = c->now.s.time;
    return fmi2OK;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Integer *value)
{
    Component *c = (Component *)comp;
    (void)value;
    REQUIRE_MODE(c, "fmi2GetIntegerStatus", ANY_LIVE_MODE);
    FAIL(c, "fmi2GetIntegerStatus: status kind %d is not available", (int)s);
}

fmi2Status fmi2GetBooleanStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Boolean *value)
{
    Component *c = (Component *)comp;
    REQUIRE_MODE(c, "fmi2GetBooleanStatus", ANY_LIVE_MODE);
    if (s != fmi2Terminated) {
        FAIL(c, "fmi2GetBooleanStatus: only fmi2Terminated (%d) is available, not %d",
             (int)fmi2Terminated, (int)s);
    }
    *value = fmi2False; /* the slave never asks to stop */
    return fmi2OK;
}

fmi2Status fmi2GetStringStatus(fmi2Component comp, const fmi2StatusKind s, fmi2String *value)
{
    Component *c = (Component *)comp;
    (void)value;
    REQUIRE_MODE(c, "fmi2GetStringStatus", ANY_LIVE_MODE);
    FAIL(c, "fmi2GetStringStatus: status kind %d is not available", (int)s);
}
