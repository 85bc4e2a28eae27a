/*
 * CGain: y = k u + c as an FMI 2.0 Co-Simulation FMU in plain C.
 *
 * The output follows the input without a step (direct feedthrough,
 * declared in ModelStructure): fmi2GetReal of y evaluates k u + c with the
 * u last set.  Two gains connected in a ring, g1.y -> g2.u and
 * g2.y -> g1.u, are the smallest algebraic loop; it has the unique solution
 *
 *     y1 = (c1 + k1 c2) / (1 - k1 k2),   y2 = k2 y1 + c2   (k1 k2 != 1),
 *
 * and fixed-point iteration converges to it if and only if |k1 k2| < 1.
 *
 * Value references (see modelDescription.xml): 0 k, 1 c, 2 u, 3 y.
 */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <string.h>

#include "fmi2Functions.h"

/* Must equal the guid attribute of modelDescription.xml; fmus/cbuild.py
 * checks that it does before compiling. */
#define MODEL_GUID "{c4f1a8e2-5d37-4b69-8e0a-7b2d9f6c1e53}"

#define VR_K 0u
#define VR_C 1u
#define VR_U 2u
#define VR_Y 3u
#define VR_COUNT 4u

typedef enum { MODE_INSTANTIATED, MODE_INITIALIZATION, MODE_STEP, MODE_TERMINATED } Mode;

typedef struct {
    double time;
    double k, c, u;
    Mode mode;
    char *instance_name;
    fmi2CallbackFunctions cb;
} Component;

/* The start values of modelDescription.xml. */
static void gain_reset(Component *c)
{
    c->time = 0.0;
    c->k = 1.0;
    c->c = 0.0;
    c->u = 0.0;
    c->mode = MODE_INSTANTIATED;
}

static const char *const LOG_ERROR = "logStatusError";

/* Only errors are logged, and always, so that a host that did not switch
 * on debug logging still learns why a call failed.  The message is formatted here:
 * some hosts do not expand the variadic arguments. */
__attribute__((format(printf, 3, 4))) static void log_error(const Component *c,
                                                              const char *category,
                                                              const char *fmt, ...)
{
    if (c == NULL || c->cb.logger == NULL) {
        return;
    }
    char msg[512];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof msg, fmt, ap);
    va_end(ap);
    c->cb.logger(c->cb.componentEnvironment, c->instance_name, fmi2Error, category, msg);
}

#define FAIL(c, ...)                                                                               \
    do {                                                                                           \
        log_error((c), LOG_ERROR, __VA_ARGS__);                                                    \
        return fmi2Error;                                                                          \
    } while (0)

static const char *mode_name(Mode m)
{
    switch (m) {
    case MODE_INSTANTIATED: return "Instantiated";
    case MODE_INITIALIZATION: return "Initialization Mode";
    case MODE_STEP: return "Step Mode";
    case MODE_TERMINATED: return "Terminated";
    }
    return "unknown mode";
}

#define M(mode) (1u << (mode))
#define ANY_MODE (M(MODE_INSTANTIATED) | M(MODE_INITIALIZATION) | M(MODE_STEP) | M(MODE_TERMINATED))

/* Return fmi2Error (after logging) unless c may call `function` now. */
#define REQUIRE_MODE(c, function, allowed)                                                         \
    do {                                                                                           \
        if ((c) == NULL) {                                                                         \
            return fmi2Error;                                                                      \
        }                                                                                          \
        if (!(M((c)->mode) & (allowed))) {                                                         \
            FAIL((c), "%s is not allowed in %s", (function), mode_name((c)->mode));                \
        }                                                                                          \
    } while (0)

/* For the parts of the API this FMU does not offer. */
#define UNSUPPORTED(function, why)                                                                 \
    Component *c = (Component *)comp;                                                              \
    REQUIRE_MODE(c, function, ANY_MODE);                                                           \
    FAIL(c, "%s is not supported: %s", function, why)

/* ------------------------------------------------------------------------
 * Version, logging, instantiation
 * --------------------------------------------------------------------- */

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }

const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component comp, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[])
{
    Component *c = (Component *)comp;
    (void)loggingOn; /* errors are always logged, and nothing else is */
    REQUIRE_MODE(c, "fmi2SetDebugLogging", ANY_MODE);
    for (size_t i = 0; i < nCategories; i++) {
        if (strcmp(categories[i], LOG_ERROR) != 0) {
            FAIL(c, "fmi2SetDebugLogging: unknown log category '%s' (the category is %s)",
                 categories[i], LOG_ERROR);
        }
    }
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn)
{
    (void)fmuResourceLocation; /* the model needs no resources */
    (void)visible;             /* nothing to show */
    (void)loggingOn;           /* errors are always logged, and nothing else is */
    if (functions == NULL || functions->allocateMemory == NULL || functions->freeMemory == NULL) {
        return NULL; /* nowhere to log to, and no allocator to use */
    }
    const char *name = instanceName != NULL ? instanceName : "CGain";
    Component *c = (Component *)functions->allocateMemory(1, sizeof(Component));
    if (c == NULL) {
        return NULL;
    }
    c->cb = *functions;
    c->instance_name = (char *)functions->allocateMemory(strlen(name) + 1, 1);
    if (c->instance_name == NULL) {
        functions->freeMemory(c);
        return NULL;
    }
    strcpy(c->instance_name, name);
    if (fmuGUID == NULL || strcmp(fmuGUID, MODEL_GUID) != 0) {
        log_error(c, LOG_ERROR,
                  "fmi2Instantiate: GUID '%s' does not match this binary's %s; the "
                  "modelDescription.xml and the shared library come from different builds",
                  fmuGUID != NULL ? fmuGUID : "(null)", MODEL_GUID);
        fmi2FreeInstance(c);
        return NULL;
    }
    if (fmuType != fmi2CoSimulation) {
        log_error(c, LOG_ERROR,
                  "fmi2Instantiate: CGain offers Co-Simulation only (fmuType %d requested)",
                  (int)fmuType);
        fmi2FreeInstance(c);
        return NULL;
    }
    gain_reset(c);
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
    (void)toleranceDefined; /* y = k u + c is exact */
    (void)tolerance;
    (void)stopTimeDefined; /* valid for all t */
    (void)stopTime;
    REQUIRE_MODE(c, "fmi2SetupExperiment", M(MODE_INSTANTIATED));
    c->time = startTime;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component comp)
{
    Component *c = (Component *)comp;
    REQUIRE_MODE(c, "fmi2EnterInitializationMode", M(MODE_INSTANTIATED));
    c->mode = MODE_INITIALIZATION;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component comp)
{
    Component *c = (Component *)comp;
    REQUIRE_MODE(c, "fmi2ExitInitializationMode", M(MODE_INITIALIZATION));
    if (!isfinite(c->k) || !isfinite(c->c)) {
        FAIL(c, "parameters k = %g and c = %g must be finite", c->k, c->c);
    }
    c->mode = MODE_STEP;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component comp)
{
    Component *c = (Component *)comp;
    REQUIRE_MODE(c, "fmi2Terminate", M(MODE_STEP));
    c->mode = MODE_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component comp)
{
    Component *c = (Component *)comp;
    REQUIRE_MODE(c, "fmi2Reset", ANY_MODE);
    gain_reset(c);
    return fmi2OK;
}

/* ------------------------------------------------------------------------
 * Getting and setting variable values
 * --------------------------------------------------------------------- */

fmi2Status fmi2GetReal(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                       fmi2Real value[])
{
    Component *c = (Component *)comp;
    REQUIRE_MODE(c, "fmi2GetReal", M(MODE_INITIALIZATION) | M(MODE_STEP) | M(MODE_TERMINATED));
    for (size_t i = 0; i < nvr; i++) {
        switch (vr[i]) {
        case VR_K: value[i] = c->k; break;
        case VR_C: value[i] = c->c; break;
        case VR_U: value[i] = c->u; break;
        case VR_Y: value[i] = c->k * c->u + c->c; break;
        default:
            FAIL(c, "fmi2GetReal: no Real variable has value reference %u (valid: 0 k, 1 c, 2 u, "
                    "3 y)", vr[i]);
        }
    }
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                       const fmi2Real value[])
{
    Component *c = (Component *)comp;
    REQUIRE_MODE(c, "fmi2SetReal", M(MODE_INSTANTIATED) | M(MODE_INITIALIZATION) | M(MODE_STEP));
    const int before_start = c->mode != MODE_STEP;
    for (size_t i = 0; i < nvr; i++) {
        if (vr[i] == VR_U) {
            c->u = value[i];
        } else if (vr[i] == VR_K && before_start) {
            c->k = value[i];
        } else if (vr[i] == VR_C && before_start) {
            c->c = value[i];
        } else if (vr[i] < VR_COUNT) {
            FAIL(c, "fmi2SetReal: value reference %u cannot be set in %s (k and c are fixed "
                    "parameters, y is an output; after initialization only u can be set)",
                 vr[i], mode_name(c->mode));
        } else {
            FAIL(c, "fmi2SetReal: no Real variable has value reference %u (valid: 0 k, 1 c, 2 u, "
                    "3 y)", vr[i]);
        }
    }
    return fmi2OK;
}

/* The model has only Real variables: an empty request of another type
 * succeeds, a value reference is an error. */
#define NO_VARIABLES_OF_TYPE(function, type_name)                                                  \
    Component *c = (Component *)comp;                                                              \
    (void)value;                                                                                   \
    REQUIRE_MODE(c, function, ANY_MODE);                                                           \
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
 * FMU state and partial derivatives: not offered
 * --------------------------------------------------------------------- */

#define NO_STATE "canGetAndSetFMUstate is false (the gain has no state but its inputs)"

fmi2Status fmi2GetFMUstate(fmi2Component comp, fmi2FMUstate *FMUstate)
{
    (void)FMUstate;
    UNSUPPORTED("fmi2GetFMUstate", NO_STATE);
}

fmi2Status fmi2SetFMUstate(fmi2Component comp, fmi2FMUstate FMUstate)
{
    (void)FMUstate;
    UNSUPPORTED("fmi2SetFMUstate", NO_STATE);
}

fmi2Status fmi2FreeFMUstate(fmi2Component comp, fmi2FMUstate *FMUstate)
{
    (void)FMUstate;
    UNSUPPORTED("fmi2FreeFMUstate", NO_STATE);
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component comp, fmi2FMUstate FMUstate, size_t *size)
{
    (void)FMUstate;
    (void)size;
    UNSUPPORTED("fmi2SerializedFMUstateSize", NO_STATE);
}

fmi2Status fmi2SerializeFMUstate(fmi2Component comp, fmi2FMUstate FMUstate,
                                 fmi2Byte serializedState[], size_t size)
{
    (void)FMUstate;
    (void)serializedState;
    (void)size;
    UNSUPPORTED("fmi2SerializeFMUstate", NO_STATE);
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component comp, const fmi2Byte serializedState[],
                                   size_t size, fmi2FMUstate *FMUstate)
{
    (void)serializedState;
    (void)size;
    (void)FMUstate;
    UNSUPPORTED("fmi2DeSerializeFMUstate", NO_STATE);
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component comp, const fmi2ValueReference vUnknown_ref[],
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
    UNSUPPORTED("fmi2GetDirectionalDerivative",
                "providesDirectionalDerivative is false; dy/du is the parameter k");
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
    REQUIRE_MODE(c, "fmi2SetRealInputDerivatives", ANY_MODE);
    if (nvr > 0) {
        FAIL(c, "fmi2SetRealInputDerivatives: input derivatives are not supported "
                "(canInterpolateInputs is false)");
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
    REQUIRE_MODE(c, "fmi2GetRealOutputDerivatives", ANY_MODE);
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
    (void)noSetFMUStatePriorToCurrentPoint; /* there is no state to keep */
    REQUIRE_MODE(c, "fmi2DoStep", M(MODE_STEP));
    if (!(communicationStepSize >= 0.0) || !isfinite(communicationStepSize)) {
        FAIL(c, "fmi2DoStep at t = %.17g s: communication step size %g s is not a finite "
                "non-negative number", currentCommunicationPoint, communicationStepSize);
    }
    /* Nothing to integrate: y follows u at once, only the clock advances. */
    c->time = currentCommunicationPoint + communicationStepSize;
    return fmi2OK;
}

fmi2Status fmi2CancelStep(fmi2Component comp)
{
    UNSUPPORTED("fmi2CancelStep", "fmi2DoStep is synchronous, there is no step to cancel");
}

fmi2Status fmi2GetStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Status *value)
{
    (void)s;
    (void)value;
    UNSUPPORTED("fmi2GetStatus", "fmi2DoStep is synchronous and never returns fmi2Pending");
}

fmi2Status fmi2GetRealStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Real *value)
{
    Component *c = (Component *)comp;
    REQUIRE_MODE(c, "fmi2GetRealStatus", ANY_MODE);
    if (s != fmi2LastSuccessfulTime) {
        FAIL(c, "fmi2GetRealStatus: only fmi2LastSuccessfulTime (%d) is available, not %d",
             (int)fmi2LastSuccessfulTime, (int)s);
    }
    *value = c->time;
    return fmi2OK;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Integer *value)
{
    (void)s;
    (void)value;
    UNSUPPORTED("fmi2GetIntegerStatus", "no Integer status is defined for Co-Simulation");
}

fmi2Status fmi2GetBooleanStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Boolean *value)
{
    Component *c = (Component *)comp;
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
    (void)s;
    (void)value;
    UNSUPPORTED("fmi2GetStringStatus", "fmi2DoStep is synchronous, there is no pending status");
}
