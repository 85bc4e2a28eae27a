/*
 * The FMI 3.0 front: the fmi3* functions, each checked against the FMI 3.0
 * state machine and then served by the FMI 2.0 front of this binary
 * (front.c, instances.c, derivatives.c, fmustate.c, me.c), so that the fast
 * path, the inner pythonfmu binary and every check of the FMI 2.0 calls are
 * the same for both versions.
 *
 * Variables.  An FMI 3.0 variable is one port of the slave: a scalar or an
 * array whose elements the FMI 2.0 description lists one by one (tau[1] ...
 * tau[6], M[1,1] ... M[6,6], row-major).  Its value reference is the FMI 2.0
 * value reference of its first element; the slave's fast table gives the
 * number of elements of the port that starts at each value reference
 * (Fast.sizes, 0 inside a port) and the type of each (Fast.flags).  A call
 * is translated into the FMI 2.0 call on the elements, in order; an unknown
 * value reference, one of another type, or nValues that is not the number of
 * elements of the variables given is refused with fmi3Error and a message
 * before anything reaches the slave.
 *
 * States.  FMI 3.0 co-simulation without Event Mode (hasEventMode = false),
 * early return or intermediate update: instantiated, initializationMode,
 * stepMode, stepDiscarded, terminated, error, fatal; the bits of shim.h, with
 * stepMode for stepComplete.  Configuration Mode is refused (this FMU has no
 * structural parameters), as are scheduled execution, clocks and the
 * directional derivatives the model description does not declare.
 *
 * Model exchange, for an FMU whose model description declares it (AUVPlant,
 * Actuator; the others refuse fmi3InstantiateModelExchange with a message):
 * the instance is an FMI 2.0 model-exchange one (me.c), in the states of FMI
 * 3.0 model exchange (section 3.2: instantiated, initializationMode,
 * eventMode, continuousTimeMode, terminated, error, fatal) with the masks of
 * the Reference FMUs' fmi3Functions.c.  No events: no event indicators, no
 * discrete states, fmi3UpdateDiscreteStates ends the iteration at once.  A
 * call of one interface on an instance of the other is refused.
 *
 * Logging.  The FMI 2.0 front logs through fmi2CallbackFunctions: here they
 * are an adapter to the host's fmi3LogMessageCallback that also names the
 * FMI 3.0 call a message is about where it names the FMI 2.0 one.
 */
#include "shim.h"  /* first: it defines _GNU_SOURCE */

#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"

static const char *const STATE_NAMES3[N_STATES] = {
    "instantiated", "initializationMode", "stepMode", "stepInProgress",
    "stepDiscarded", "stepCanceled", "terminated", "error", "fatal",
    "eventMode", "continuousTimeMode", /* model exchange */
};

/* The states of FMI 3.0 co-simulation in which each call may be made (FMI
 * 3.0 section 4.3.1 without Event Mode), as bits of shim.h. */
#define MASK3_Get (INITIALIZATION_MODE | STEP_COMPLETE | STEP_FAILED | TERMINATED | ERROR | MODES)
#define MASK3_Set (INSTANTIATED | INITIALIZATION_MODE | STEP_COMPLETE | EVENT_MODE)
#define MASK3_SetFloat64 (MASK3_Set | CONTINUOUS_TIME_MODE)  /* continuous inputs */
#define MASK3_GetOutputDerivatives (STEP_COMPLETE | STEP_FAILED | TERMINATED | ERROR)
#define MASK3_Any (ALIVE | FATAL)
/* ... and of FMI 3.0 model exchange (section 3.2.1, as fmi3Functions.c) */
#define MASK3_EnterEventMode CONTINUOUS_TIME_MODE
#define MASK3_UpdateDiscreteStates EVENT_MODE
#define MASK3_EnterContinuousTimeMode EVENT_MODE
#define MASK3_CompletedIntegratorStep CONTINUOUS_TIME_MODE
#define MASK3_SetTime MODES
#define MASK3_SetContinuousStates CONTINUOUS_TIME_MODE
#define MASK3_Evaluate (INITIALIZATION_MODE | MODES | TERMINATED)

#define STANDARD3(S) ((S)->me ? "FMI 3.0 model exchange" : "FMI 3.0 co-simulation")

/* The FMI 3.0 instance INSTANCE (declared SHIM S), refused unless it is live and in MASK. */
#define ENTER3(CALL, MASK)                                                        \
    Shim *s = find((fmi2Component)instance);                                     \
    if (!s) return fmi3Error;                                                    \
    if (!(s->state & (MASK)))                                                    \
        return (fmi3Status)refuse_as(s, CALL, MASK, STANDARD3(s), STATE_NAMES3);

/* ENTER3 for a call of model exchange: a co-simulation instance refuses it,
 * saying CS_WHY (NULL: that it is not a call of co-simulation). */
#define ENTER3_ME(CALL, MASK, CS_WHY)                                             \
    Shim *s = find((fmi2Component)instance);                                     \
    if (!s) return fmi3Error;                                                    \
    if (!s->me) return not_model_exchange(s, CALL, CS_WHY);                      \
    if (!(s->state & (MASK)))                                                    \
        return (fmi3Status)refuse_as(s, CALL, MASK, STANDARD3(s), STATE_NAMES3);

#define NO_EVENT_MODE "this FMU has no Event Mode in co-simulation (hasEventMode = false)"
#define CO_SIMULATION_ONLY "this FMU is for co-simulation only (no model exchange)"
#define NO_CLOCKS "this FMU has no clocks"

/* -- logging ------------------------------------------------------------------------ */

/* The host's logger, kept with each instance (its componentEnvironment). */
typedef struct {
    fmi3InstanceEnvironment env;
    fmi3LogMessageCallback log;
    const char *instantiate;  /* the fmi3Instantiate<TYPE> that made the instance */
} Host3;

/* The FMI 3.0 name of each FMI 2.0 call a message may name. */
static const char *const RENAMED[][2] = {
    {"fmi2GetRealOutputDerivatives", "fmi3GetOutputDerivatives"},
    {"fmi2SerializedFMUstateSize", "fmi3SerializedFMUStateSize"},
    {"fmi2SerializeFMUstate", "fmi3SerializeFMUState"},
    {"fmi2DeSerializeFMUstate", "fmi3DeserializeFMUState"},
    {"fmi2ExitInitializationMode", "fmi3ExitInitializationMode"},
    {"fmi2EnterInitializationMode", "fmi3EnterInitializationMode"},
    {"fmi2SetupExperiment", "fmi3EnterInitializationMode"},
    {"fmi2Instantiate", "fmi3InstantiateCoSimulation"},  /* or ...ModelExchange: log3 */
    {"fmi2GetNominalsOfContinuousStates", "fmi3GetNominalsOfContinuousStates"},
    {"fmi2GetContinuousStates", "fmi3GetContinuousStates"},
    {"fmi2SetContinuousStates", "fmi3SetContinuousStates"},
    {"fmi2GetDerivatives", "fmi3GetContinuousStateDerivatives"},
    {"fmi2GetEventIndicators", "fmi3GetEventIndicators"},
    {"fmi2EnterEventMode", "fmi3EnterEventMode"},
    {"fmi2NewDiscreteStates", "fmi3UpdateDiscreteStates"},
    {"fmi2EnterContinuousTimeMode", "fmi3EnterContinuousTimeMode"},
    {"fmi2CompletedIntegratorStep", "fmi3CompletedIntegratorStep"},
    {"fmi2SetTime", "fmi3SetTime"},
    {"fmi2GetFMUstate", "fmi3GetFMUState"},
    {"fmi2SetFMUstate", "fmi3SetFMUState"},
    {"fmi2FreeFMUstate", "fmi3FreeFMUState"},
    {"fmi2GetInteger", "fmi3GetInt32"},
    {"fmi2SetInteger", "fmi3SetInt32"},
    {"fmi2GetBoolean", "fmi3GetBoolean"},
    {"fmi2SetBoolean", "fmi3SetBoolean"},
    {"fmi2GetString", "fmi3GetString"},
    {"fmi2SetString", "fmi3SetString"},
    {"fmi2GetReal", "fmi3GetFloat64"},
    {"fmi2SetReal", "fmi3SetFloat64"},
    {"fmi2Terminate", "fmi3Terminate"},
    {"fmi2DoStep", "fmi3DoStep"},
    {"fmi2Reset", "fmi3Reset"},
};

/* TEXT with every FMI 2.0 call of RENAMED named as in FMI 3.0, into OUT;
 * fmi2Instantiate as INSTANTIATE. */
static void rename_calls(const char *text, char *out, size_t size, const char *instantiate) {
    size_t j = 0;
    while (*text && j + 1 < size) {
        size_t k, n = 0;
        for (k = 0; k < sizeof(RENAMED) / sizeof(RENAMED[0]); k++) {
            n = strlen(RENAMED[k][0]);
            if (strncmp(text, RENAMED[k][0], n) == 0) break;
        }
        if (k < sizeof(RENAMED) / sizeof(RENAMED[0])) {
            const char *as = instantiate && strcmp(RENAMED[k][0], "fmi2Instantiate") == 0
                             ? instantiate : RENAMED[k][1];
            size_t m = strlen(as);
            if (j + m + 1 >= size) break;
            memcpy(out + j, as, m);
            j += m;
            text += n;
        } else {
            out[j++] = *text++;
        }
    }
    out[j] = '\0';
}

/* The FMI 2.0 logger the front calls: MESSAGE comes formatted, '%' doubled. */
static void log3(fmi2ComponentEnvironment env, fmi2String instance, fmi2Status status,
                 fmi2String category, fmi2String message, ...) {
    Host3 *h = (Host3 *)env;
    char text[16384], out[16384];
    va_list ap;
    (void)instance;
    if (!h || !h->log) return;
    va_start(ap, message);
    vsnprintf(text, sizeof(text), message ? message : "", ap);
    va_end(ap);
    rename_calls(text, out, sizeof(out), h->instantiate);
    h->log(h->env, (fmi3Status)status, category, out);
}

/* Log to the host before there is an instance. */
static void log_host(fmi3LogMessageCallback log, fmi3InstanceEnvironment env, const char *fmt,
                     ...) SHIM_PRINTF(3, 4);
static void log_host(fmi3LogMessageCallback log, fmi3InstanceEnvironment env, const char *fmt,
                     ...) {
    char text[4096];
    va_list ap;
    if (!log) return;
    va_start(ap, fmt);
    vsnprintf(text, sizeof(text), fmt, ap);
    va_end(ap);
    log(env, fmi3Error, "logStatusError", text);
}

static void *allocate(size_t n, size_t size) { return calloc(n, size); }

/* -- instances ---------------------------------------------------------------------- */

const char *fmi3GetVersion(void) { return fmi3Version; }

/* An instance for fmi3Instantiate<TYPE> CALL: the FMI 2.0 one of TYPE, its
 * logger the host's; NULL, logged, if it cannot be made. */
static fmi3Instance instantiate3(const char *call, fmi2Type type, fmi3String name,
                                 fmi3String token, fmi3String resourcePath, fmi3Boolean visible,
                                 fmi3Boolean loggingOn, fmi3InstanceEnvironment env,
                                 fmi3LogMessageCallback logMessage) {
    char resources[4200], folder[4096];
    char *expected = model_guid();
    if (expected && (!token || strcmp(token, expected) != 0)) {
        log_host(logMessage, env, "%s: instantiationToken '%s' is not this FMU's ('%s', "
                 "modelDescription.xml); the host read another modelDescription", call,
                 token ? token : "(null)", expected);
        free(expected);
        return NULL;
    }
    free(expected);
    /* pythonfmu's binary takes the FMI 2.0 resource URI (file:// + path on
     * POSIX, file:/// + path on Windows); without a path, the FMU's own */
    if (!resourcePath || !resourcePath[0]) {
        if (fmu_folder(folder, sizeof(folder) - 16)) {
            log_host(logMessage, env, "%s: no resourcePath given and this binary's folder is "
                     "unknown; give the path of the FMU's resources folder", call);
            return NULL;
        }
        strcat(folder, "/resources");
        resourcePath = folder;
    }
#ifdef _WIN32
    const char *scheme = "file:///";
#else
    const char *scheme = "file://";
#endif
    int n = snprintf(resources, sizeof(resources), "%s%s", scheme, resourcePath);
    if (n < 0 || n >= (int)sizeof(resources)) {
        log_host(logMessage, env, "%s: resourcePath is longer than %zu characters", call,
                 sizeof(resources) - 16);
        return NULL;
    }
    while (n > (int)strlen(scheme) && (resources[n - 1] == '/' || resources[n - 1] == '\\'))
        resources[--n] = '\0';
    Host3 *h = (Host3 *)calloc(1, sizeof(Host3));
    if (!h) return NULL;
    h->env = env;
    h->log = logMessage;
    h->instantiate = call;
    fmi2CallbackFunctions functions = {log3, allocate, free, NULL, h};
    Shim *s = (Shim *)fmi2Instantiate(name, type, token, resources, &functions, visible,
                                      loggingOn);
    if (!s) free(h);
    return s;
}

fmi3Instance fmi3InstantiateCoSimulation(
    fmi3String name, fmi3String token, fmi3String resourcePath, fmi3Boolean visible,
    fmi3Boolean loggingOn, fmi3Boolean eventModeUsed, fmi3Boolean earlyReturnAllowed,
    const fmi3ValueReference requiredIntermediateVariables[],
    size_t nRequiredIntermediateVariables, fmi3InstanceEnvironment env,
    fmi3LogMessageCallback logMessage, fmi3IntermediateUpdateCallback intermediateUpdate) {
    const char *call = "fmi3InstantiateCoSimulation";
    (void)earlyReturnAllowed;  /* this FMU never returns early */
    (void)requiredIntermediateVariables;
    (void)intermediateUpdate;
    if (eventModeUsed) {
        log_host(logMessage, env, "%s: this FMU has no Event Mode (hasEventMode = false); "
                 "instantiate it with eventModeUsed = false", call);
        return NULL;
    }
    if (nRequiredIntermediateVariables > 0) {
        log_host(logMessage, env, "%s: this FMU provides no intermediate update "
                 "(providesIntermediateUpdate = false); instantiate it with no required "
                 "intermediate variables", call);
        return NULL;
    }
    return instantiate3(call, fmi2CoSimulation, name, token, resourcePath, visible, loggingOn,
                        env, logMessage);
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String name, fmi3String token,
                                          fmi3String resourcePath, fmi3Boolean visible,
                                          fmi3Boolean loggingOn, fmi3InstanceEnvironment env,
                                          fmi3LogMessageCallback logMessage) {
    const char *call = "fmi3InstantiateModelExchange";
    /* where the description cannot be read, fmi2Instantiate asks the slave */
    if (model_exchange_declared() == 0) {
        log_host(logMessage, env, "%s: this FMU is for co-simulation only (its model "
                 "description declares no ModelExchange: the model has no continuous states); "
                 "instantiate it with fmi3InstantiateCoSimulation", call);
        return NULL;
    }
    return instantiate3(call, fmi2ModelExchange, name, token, resourcePath, visible, loggingOn,
                        env, logMessage);
}

void fmi3FreeInstance(fmi3Instance instance) {
    Shim *s = find((fmi2Component)instance);
    if (!s) return;
    Host3 *h = s->host.logger == log3 ? (Host3 *)s->host.componentEnvironment : NULL;
    fmi2FreeInstance(s);
    free(h);
}

#define REFUSED_AT_INSTANTIATION(FN, ...)                                          \
    fmi3Instance FN(fmi3String name, fmi3String token, fmi3String resourcePath,      \
                    fmi3Boolean visible, fmi3Boolean loggingOn,                     \
                    fmi3InstanceEnvironment env, fmi3LogMessageCallback logMessage,  \
                    ##__VA_ARGS__) {                                                \
        log_host(logMessage, env, "%s: this FMU has no scheduled execution; "       \
                 "instantiate it with fmi3InstantiateCoSimulation", #FN);           \
        return NULL;                                                                \
    }

REFUSED_AT_INSTANTIATION(fmi3InstantiateScheduledExecution, fmi3ClockUpdateCallback clockUpdate,
                         fmi3LockPreemptionCallback lockPreemption,
                         fmi3UnlockPreemptionCallback unlockPreemption)

/* -- the state machine -------------------------------------------------------------- */

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t n,
                               const fmi3String categories[]) {
    ENTER3("fmi3SetDebugLogging", MASK_SetDebugLogging)
    return (fmi3Status)fmi2SetDebugLogging(s, loggingOn, n, categories);
}

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean tolDef,
                                       fmi3Float64 tol, fmi3Float64 t0, fmi3Boolean stopDef,
                                       fmi3Float64 stop) {
    ENTER3("fmi3EnterInitializationMode", MASK_EnterInitializationMode)
    fmi2Status st = fmi2SetupExperiment(s, tolDef, tol, t0, stopDef, stop);
    if (st > fmi2Warning) return (fmi3Status)st;
    fmi2Status entered = fmi2EnterInitializationMode(s);
    return (fmi3Status)(entered > st ? entered : st);
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance) {
    ENTER3("fmi3ExitInitializationMode", MASK_ExitInitializationMode)
    return (fmi3Status)fmi2ExitInitializationMode(s);
}

fmi3Status fmi3Terminate(fmi3Instance instance) {
    ENTER3("fmi3Terminate", MASK_Terminate)
    return (fmi3Status)fmi2Terminate(s);
}

fmi3Status fmi3Reset(fmi3Instance instance) {
    ENTER3("fmi3Reset", MASK_Reset)
    return (fmi3Status)fmi2Reset(s);
}

fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 t, fmi3Float64 h,
                      fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                      fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation,
                      fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime) {
    ENTER3("fmi3DoStep", MASK_DoStep)
    fmi2Status st = fmi2DoStep(s, t, h, noSetFMUStatePriorToCurrentPoint);
    if (eventHandlingNeeded) *eventHandlingNeeded = fmi3False;
    if (terminateSimulation) *terminateSimulation = fmi3False;
    if (earlyReturn) *earlyReturn = fmi3False;
    if (lastSuccessfulTime) *lastSuccessfulTime = s->time;
    return (fmi3Status)st;
}

/* -- variables ---------------------------------------------------------------------- */

/* The FMI 2.0 value references of the elements of some FMI 3.0 variables. */
typedef struct {
    fmi2ValueReference small[128];
    fmi2ValueReference *vr;
    size_t n;
    Fast *fast;
} Elements;

static void release(Elements *e) {
    if (e->vr != e->small) free(e->vr);
}

static const char *type_of(int bits) {
    switch (bits) {
    case F_REAL: return "Float64";
    case F_INTEGER: return "Int32";
    case F_STRING: return "String";
    default: return "Boolean";
    }
}

/* The type bit of a variable of FLAGS: a Real without F_REAL (der(x), computed
 * by the slave on read) is a Float64 too. */
static int type_bits(uint8_t flags) {
    int kind = flags & (F_INTEGER | F_STRING | F_BOOLEAN);
    return kind ? kind : F_REAL;
}

/* The elements of VR[0..NVR-1], each a variable with the flag BITS; 0 if they
 * hold NVALUES values (VALUES not NULL where there are any), else 1, logged. */
static int elements(Shim *s, const char *call, const fmi3ValueReference vr[], size_t nvr,
                    const void *values, size_t nvalues, int bits, Elements *e) {
    size_t i, total = 0;
    e->vr = e->small;
    e->n = 0;
    e->fast = fast_table(s);
    if (!e->fast || !e->fast->sizes) {
        shim_log(s, fmi2Error, "%s: the slave has not announced its variables (its fast "
                 "table); nothing was done", call);
        return 1;
    }
    if (nvr > 0 && !vr) {
        shim_log(s, fmi2Error, "%s: valueReferences is NULL with nValueReferences = %zu; "
                 "nothing was done", call, nvr);
        return 1;
    }
    for (i = 0; i < nvr; i++) {
        uint32_t size = vr[i] < (fmi3ValueReference)e->fast->n ? e->fast->sizes[vr[i]] : 0;
        if (size == 0 || !(type_bits(e->fast->flags[vr[i]]) & bits)) {
            shim_log(s, fmi2Error, "%s: value reference %u is not a %s variable of this FMU "
                     "(modelDescription.xml lists them); nothing was done", call,
                     (unsigned)vr[i], type_of(bits));
            return 1;
        }
        total += size;
    }
    if (total != nvalues) {
        shim_log(s, fmi2Error, "%s: nValues = %zu, but the %zu variables given hold %zu "
                 "values (an array holds all its elements); nothing was done", call, nvalues,
                 nvr, total);
        return 1;
    }
    if (total > 0 && !values) {
        shim_log(s, fmi2Error, "%s: values is NULL with nValues = %zu; nothing was done", call,
                 nvalues);
        return 1;
    }
    if (total > sizeof(e->small) / sizeof(e->small[0])) {
        e->vr = (fmi2ValueReference *)malloc(total * sizeof(fmi2ValueReference));
        if (!e->vr) {
            e->vr = e->small;
            shim_log(s, fmi2Error, "%s: out of memory", call);
            return 1;
        }
    }
    for (i = 0; i < nvr; i++)
        for (uint32_t k = 0; k < e->fast->sizes[vr[i]]; k++) e->vr[e->n++] = vr[i] + k;
    return 0;
}

/* CALL (fmi3Get or fmi3Set of a type) as the function NAME, served by FN2, the
 * FMI 2.0 call of the elements. */
#define TRANSFER(NAME, CALL, MASK, BITS, CONST, T, FN2)                             \
    fmi3Status NAME(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, \
                    CONST T values[], size_t nValues) {                             \
        ENTER3(CALL, MASK)                                                          \
        Elements e;                                                                 \
        if (elements(s, CALL, vr, nvr, values, nValues, BITS, &e)) return fmi3Error; \
        fmi2Status st = e.n ? FN2(s, e.vr, e.n, values) : fmi2OK;                   \
        release(&e);                                                                \
        return (fmi3Status)st;                                                      \
    }

static TRANSFER(get_float64, "fmi3GetFloat64", MASK3_Get, F_REAL, , fmi3Float64, fmi2GetReal)

/* The independent variable, time, has the value reference after the slave's
 * last (fmus/fmi3.py); fmi3GetFloat64 serves it from the front's time. */
fmi3Status fmi3GetFloat64(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                          fmi3Float64 values[], size_t nValues) {
    Shim *s = find((fmi2Component)instance);
    Fast *f = s && s->state != FATAL ? fast_table(s) : NULL;
    size_t i, at = 0;
    for (i = 0; f && vr && i < nvr && vr[i] != (fmi3ValueReference)f->n; i++) {}
    if (!f || !vr || i == nvr) return get_float64(instance, vr, nvr, values, nValues);
    if (!(s->state & MASK3_Get))
        return (fmi3Status)refuse_as(s, "fmi3GetFloat64", MASK3_Get, STANDARD3(s), STATE_NAMES3);
    fmi3Status worst = fmi3OK;
    for (i = 0; i < nvr; i++) {  /* one call a variable, time among them */
        size_t size = vr[i] == (fmi3ValueReference)f->n ? 1
                      : vr[i] < (fmi3ValueReference)f->n ? f->sizes[vr[i]] : 0;
        if (size == 0 || at + size > nValues || !values) {
            return get_float64(instance, &vr[i], 1, values ? values + at : NULL,
                               at < nValues ? nValues - at : 0);
        }
        if (vr[i] == (fmi3ValueReference)f->n) {
            values[at] = s->time;
        } else {
            fmi3Status st = get_float64(instance, &vr[i], 1, values + at, size);
            if (st > fmi3Warning) return st;
            if (st > worst) worst = st;
        }
        at += size;
    }
    if (at != nValues) {
        shim_log(s, fmi2Error, "fmi3GetFloat64: nValues = %zu, but the %zu variables given hold "
                 "%zu values (an array holds all its elements)", nValues, nvr, at);
        return fmi3Error;
    }
    return worst;
}
TRANSFER(fmi3SetFloat64, "fmi3SetFloat64", MASK3_SetFloat64, F_REAL, const, fmi3Float64, fmi2SetReal)
TRANSFER(fmi3GetInt32, "fmi3GetInt32", MASK3_Get, F_INTEGER, , fmi3Int32, fmi2GetInteger)
TRANSFER(fmi3SetInt32, "fmi3SetInt32", MASK3_Set, F_INTEGER, const, fmi3Int32, fmi2SetInteger)
TRANSFER(fmi3GetString, "fmi3GetString", MASK3_Get, F_STRING, , fmi3String, fmi2GetString)
TRANSFER(fmi3SetString, "fmi3SetString", MASK3_Set, F_STRING, const, fmi3String, fmi2SetString)

/* Booleans: fmi3Boolean is a bool, fmi2Boolean an int. */
fmi3Status fmi3GetBoolean(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                          fmi3Boolean values[], size_t nValues) {
    ENTER3("fmi3GetBoolean", MASK3_Get)
    Elements e;
    if (elements(s, "fmi3GetBoolean", vr, nvr, values, nValues, F_BOOLEAN, &e)) return fmi3Error;
    fmi2Boolean *b = (fmi2Boolean *)calloc(e.n + 1, sizeof(fmi2Boolean));
    fmi2Status st = b ? fmi2GetBoolean(s, e.vr, e.n, b) : fmi2Error;
    for (size_t i = 0; b && st <= fmi2Warning && i < e.n; i++) values[i] = b[i] != fmi2False;
    free(b);
    release(&e);
    return (fmi3Status)st;
}

fmi3Status fmi3SetBoolean(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                          const fmi3Boolean values[], size_t nValues) {
    ENTER3("fmi3SetBoolean", MASK3_Set)
    Elements e;
    if (elements(s, "fmi3SetBoolean", vr, nvr, values, nValues, F_BOOLEAN, &e)) return fmi3Error;
    fmi2Boolean *b = (fmi2Boolean *)calloc(e.n + 1, sizeof(fmi2Boolean));
    for (size_t i = 0; b && i < e.n; i++) b[i] = values[i] ? fmi2True : fmi2False;
    fmi2Status st = b ? fmi2SetBoolean(s, e.vr, e.n, b) : fmi2Error;
    free(b);
    release(&e);
    return (fmi3Status)st;
}

/* A type this FMU has no variables of: an empty call succeeds, any other is refused. */
#define NO_SUCH_TYPE(NAME, MASK, CONST, T, TYPE)                                     \
    fmi3Status NAME(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, \
                    CONST T values[], size_t nValues) {                             \
        ENTER3(#NAME, MASK)                                                         \
        (void)values; (void)nValues;                                                \
        if (nvr == 0) return fmi3OK;                                                \
        shim_log(s, fmi2Error, "%s: value reference %u is not a " TYPE " variable of this " \
                 "FMU (it has none); nothing was done", #NAME, vr ? (unsigned)vr[0] : 0u); \
        return fmi3Error;                                                           \
    }

NO_SUCH_TYPE(fmi3GetFloat32, MASK3_Get, , fmi3Float32, "Float32")
NO_SUCH_TYPE(fmi3SetFloat32, MASK3_Set, const, fmi3Float32, "Float32")
NO_SUCH_TYPE(fmi3GetInt8, MASK3_Get, , fmi3Int8, "Int8")
NO_SUCH_TYPE(fmi3SetInt8, MASK3_Set, const, fmi3Int8, "Int8")
NO_SUCH_TYPE(fmi3GetUInt8, MASK3_Get, , fmi3UInt8, "UInt8")
NO_SUCH_TYPE(fmi3SetUInt8, MASK3_Set, const, fmi3UInt8, "UInt8")
NO_SUCH_TYPE(fmi3GetInt16, MASK3_Get, , fmi3Int16, "Int16")
NO_SUCH_TYPE(fmi3SetInt16, MASK3_Set, const, fmi3Int16, "Int16")
NO_SUCH_TYPE(fmi3GetUInt16, MASK3_Get, , fmi3UInt16, "UInt16")
NO_SUCH_TYPE(fmi3SetUInt16, MASK3_Set, const, fmi3UInt16, "UInt16")
NO_SUCH_TYPE(fmi3GetUInt32, MASK3_Get, , fmi3UInt32, "UInt32")
NO_SUCH_TYPE(fmi3SetUInt32, MASK3_Set, const, fmi3UInt32, "UInt32")
NO_SUCH_TYPE(fmi3GetInt64, MASK3_Get, , fmi3Int64, "Int64")
NO_SUCH_TYPE(fmi3SetInt64, MASK3_Set, const, fmi3Int64, "Int64")
NO_SUCH_TYPE(fmi3GetUInt64, MASK3_Get, , fmi3UInt64, "UInt64")
NO_SUCH_TYPE(fmi3SetUInt64, MASK3_Set, const, fmi3UInt64, "UInt64")

fmi3Status fmi3GetBinary(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                         size_t valueSizes[], fmi3Binary values[], size_t nValues) {
    ENTER3("fmi3GetBinary", MASK3_Get)
    (void)valueSizes; (void)values; (void)nValues;
    if (nvr == 0) return fmi3OK;
    shim_log(s, fmi2Error, "fmi3GetBinary: value reference %u is not a Binary variable of this "
             "FMU (it has none); nothing was done", vr ? (unsigned)vr[0] : 0u);
    return fmi3Error;
}

fmi3Status fmi3SetBinary(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                         const size_t valueSizes[], const fmi3Binary values[], size_t nValues) {
    ENTER3("fmi3SetBinary", MASK3_Set)
    (void)valueSizes; (void)values; (void)nValues;
    if (nvr == 0) return fmi3OK;
    shim_log(s, fmi2Error, "fmi3SetBinary: value reference %u is not a Binary variable of this "
             "FMU (it has none); nothing was done", vr ? (unsigned)vr[0] : 0u);
    return fmi3Error;
}

/* -- derivatives and states --------------------------------------------------------- */

fmi3Status fmi3GetOutputDerivatives(fmi3Instance instance, const fmi3ValueReference vr[],
                                    size_t nvr, const fmi3Int32 orders[], fmi3Float64 values[],
                                    size_t nValues) {
    const char *call = "fmi3GetOutputDerivatives";
    ENTER3("fmi3GetOutputDerivatives", MASK3_GetOutputDerivatives)
    Elements e;
    if (nvr > 0 && !orders) {
        shim_log(s, fmi2Error, "%s: orders is NULL; nothing was read", call);
        return fmi3Error;
    }
    if (elements(s, call, vr, nvr, values, nValues, F_REAL, &e)) return fmi3Error;
    fmi2Integer *o = (fmi2Integer *)malloc((e.n + 1) * sizeof(fmi2Integer));
    size_t j = 0;
    for (size_t i = 0; o && i < nvr; i++)
        for (uint32_t k = 0; k < e.fast->sizes[vr[i]]; k++) o[j++] = orders[i];
    /* called when empty too: an FMU that serves none says so */
    fmi2Status st = o ? fmi2GetRealOutputDerivatives(s, e.vr, e.n, o, values) : fmi2Error;
    free(o);
    release(&e);
    return (fmi3Status)st;
}

fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *state) {
    ENTER3("fmi3GetFMUState", MASK_FMUstate)
    return (fmi3Status)fmi2GetFMUstate(s, (fmi2FMUstate *)state);
}

fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState state) {
    ENTER3("fmi3SetFMUState", MASK_FMUstate)
    return (fmi3Status)fmi2SetFMUstate(s, (fmi2FMUstate)state);
}

fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *state) {
    ENTER3("fmi3FreeFMUState", MASK_FMUstate)
    /* fmusim 0.0.39 passes the state itself, not the address of its variable;
     * that is told apart for sure (no host variable lies inside a state this
     * front allocated) and the state is freed */
    for (State *w = s->states; state && w; w = w->next) {
        if ((void *)w == (void *)state) {
            fmi2FMUstate own = w;
            if (s->logging)
                shim_log(s, fmi2OK, "fmi3FreeFMUState: given the state %p itself instead of "
                         "the address of its variable; it was freed", (void *)w);
            return (fmi3Status)fmi2FreeFMUstate(s, &own);
        }
    }
    return (fmi3Status)fmi2FreeFMUstate(s, (fmi2FMUstate *)state);
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState state, size_t *size) {
    ENTER3("fmi3SerializedFMUStateSize", MASK_FMUstate)
    return (fmi3Status)fmi2SerializedFMUstateSize(s, (fmi2FMUstate)state, size);
}

fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState state, fmi3Byte bytes[],
                                 size_t size) {
    ENTER3("fmi3SerializeFMUState", MASK_FMUstate)
    return (fmi3Status)fmi2SerializeFMUstate(s, (fmi2FMUstate)state, (fmi2Byte *)bytes, size);
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte bytes[], size_t size,
                                   fmi3FMUState *state) {
    ENTER3("fmi3DeserializeFMUState", MASK_FMUstate)
    return (fmi3Status)fmi2DeSerializeFMUstate(s, (const fmi2Byte *)bytes, size,
                                               (fmi2FMUstate *)state);
}

/* -- model exchange ----------------------------------------------------------------- */

/* CALL, of model exchange, refused by the co-simulation instance S: WHY, or
 * that it is not a call of co-simulation, or that this FMU has none. */
static fmi3Status not_model_exchange(Shim *s, const char *call, const char *why) {
    if (why)
        shim_log(s, fmi2Error, "%s: %s; the call was ignored", call, why);
    else if (model_exchange_declared() > 0)
        refuse_as(s, call, 0, STANDARD3(s), STATE_NAMES3);
    else
        shim_log(s, fmi2Error, "%s: " CO_SIMULATION_ONLY "; the call was ignored", call);
    return fmi3Error;
}

fmi3Status fmi3EnterEventMode(fmi3Instance instance) {
    ENTER3_ME("fmi3EnterEventMode", MASK3_EnterEventMode, NO_EVENT_MODE)
    return (fmi3Status)fmi2EnterEventMode(s);
}

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean *discreteStatesNeedUpdate,
                                    fmi3Boolean *terminateSimulation,
                                    fmi3Boolean *nominalsOfContinuousStatesChanged,
                                    fmi3Boolean *valuesOfContinuousStatesChanged,
                                    fmi3Boolean *nextEventTimeDefined,
                                    fmi3Float64 *nextEventTime) {
    ENTER3_ME("fmi3UpdateDiscreteStates", MASK3_UpdateDiscreteStates, NO_EVENT_MODE)
    fmi2EventInfo info;
    fmi2Status st = fmi2NewDiscreteStates(s, &info);
    if (st > fmi2Warning) return (fmi3Status)st;
    /* FMI 3.0 lets the host pass NULL for what it does not want */
    if (discreteStatesNeedUpdate) *discreteStatesNeedUpdate = info.newDiscreteStatesNeeded;
    if (terminateSimulation) *terminateSimulation = info.terminateSimulation;
    if (nominalsOfContinuousStatesChanged)
        *nominalsOfContinuousStatesChanged = info.nominalsOfContinuousStatesChanged;
    if (valuesOfContinuousStatesChanged)
        *valuesOfContinuousStatesChanged = info.valuesOfContinuousStatesChanged;
    if (nextEventTimeDefined) *nextEventTimeDefined = info.nextEventTimeDefined;
    if (nextEventTime) *nextEventTime = info.nextEventTime;
    return (fmi3Status)st;
}

fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance) {
    ENTER3_ME("fmi3EnterContinuousTimeMode", MASK3_EnterContinuousTimeMode, NULL)
    return (fmi3Status)fmi2EnterContinuousTimeMode(s);
}

fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance,
                                       fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi3Boolean *enterEventMode,
                                       fmi3Boolean *terminateSimulation) {
    ENTER3_ME("fmi3CompletedIntegratorStep", MASK3_CompletedIntegratorStep, NULL)
    fmi2Boolean event = fmi2False, stop = fmi2False;
    fmi2Status st = fmi2CompletedIntegratorStep(s, noSetFMUStatePriorToCurrentPoint,
                                                enterEventMode ? &event : NULL,
                                                terminateSimulation ? &stop : NULL);
    if (st <= fmi2Warning) {
        *enterEventMode = event != fmi2False;
        *terminateSimulation = stop != fmi2False;
    }
    return (fmi3Status)st;
}

fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time) {
    ENTER3_ME("fmi3SetTime", MASK3_SetTime, NULL)
    return (fmi3Status)fmi2SetTime(s, time);
}

fmi3Status fmi3SetContinuousStates(fmi3Instance instance, const fmi3Float64 x[], size_t nx) {
    ENTER3_ME("fmi3SetContinuousStates", MASK3_SetContinuousStates, NULL)
    return (fmi3Status)fmi2SetContinuousStates(s, x, nx);
}

fmi3Status fmi3GetContinuousStates(fmi3Instance instance, fmi3Float64 x[], size_t nx) {
    ENTER3_ME("fmi3GetContinuousStates", MASK3_Evaluate, NULL)
    return (fmi3Status)fmi2GetContinuousStates(s, x, nx);
}

/* FMI 3.0 allows the next two in initializationMode, FMI 2.0 does not: me.c's
 * functions without the FMI 2.0 check */
fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance instance, fmi3Float64 dx[],
                                             size_t nx) {
    ENTER3_ME("fmi3GetContinuousStateDerivatives", MASK3_Evaluate, NULL)
    return (fmi3Status)me_derivatives(s, "fmi3GetContinuousStateDerivatives", dx, nx);
}

fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance instance, fmi3Float64 nominals[],
                                             size_t nx) {
    ENTER3_ME("fmi3GetNominalsOfContinuousStates", MASK3_Evaluate, NULL)
    return (fmi3Status)me_nominals(s, "fmi3GetNominalsOfContinuousStates", nominals, nx);
}

fmi3Status fmi3GetEventIndicators(fmi3Instance instance, fmi3Float64 z[], size_t nz) {
    ENTER3_ME("fmi3GetEventIndicators", MASK3_Evaluate, NULL)
    return (fmi3Status)fmi2GetEventIndicators(s, z, nz);
}

fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t *nx) {
    ENTER3_ME("fmi3GetNumberOfContinuousStates", MASK3_Any, NULL)
    Fast *f = fast_table(s);
    if (!nx || !f) {
        shim_log(s, fmi2Error, "fmi3GetNumberOfContinuousStates: %s; the call was ignored",
                 nx ? "the slave did not announce its value table" : "nContinuousStates is NULL");
        return fmi3Error;
    }
    *nx = (size_t)f->nx;
    return fmi3OK;
}

fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t *nz) {
    ENTER3_ME("fmi3GetNumberOfEventIndicators", MASK3_Any, NULL)
    if (!nz) {
        shim_log(s, fmi2Error, "fmi3GetNumberOfEventIndicators: nEventIndicators is NULL; the "
                 "call was ignored");
        return fmi3Error;
    }
    *nz = 0;
    return fmi3OK;
}

/* -- what this FMU does not do ------------------------------------------------------ */

/* FN(instance, ...) refused in every state with WHY. */
#define REFUSED(FN, WHY, ...)                                                         \
    fmi3Status FN(fmi3Instance instance, ##__VA_ARGS__) {                           \
        ENTER3(#FN, MASK3_Any)                                                      \
        shim_log(s, fmi2Error, "%s: %s; the call was ignored", #FN, WHY);           \
        return fmi3Error;                                                           \
    }

fmi3Status fmi3EnterStepMode(fmi3Instance instance) {
    ENTER3("fmi3EnterStepMode", MASK3_Any)
    if (s->me) return (fmi3Status)refuse_as(s, "fmi3EnterStepMode", 0, STANDARD3(s), STATE_NAMES3);
    shim_log(s, fmi2Error, "fmi3EnterStepMode: " NO_EVENT_MODE " and is in Step Mode after "
             "initialization; the call was ignored");
    return fmi3Error;
}

REFUSED(fmi3EvaluateDiscreteStates, "this FMU has no discrete states "
        "(providesEvaluateDiscreteStates = false)")
REFUSED(fmi3EnterConfigurationMode, "this FMU has no structural parameters to configure")
REFUSED(fmi3ExitConfigurationMode, "this FMU has no structural parameters to configure")
REFUSED(fmi3GetNumberOfVariableDependencies, "this FMU does not provide per-element "
        "dependencies (providesPerElementDependencies = false; its ModelStructure lists them)",
        fmi3ValueReference valueReference, size_t *nDependencies)
REFUSED(fmi3GetVariableDependencies, "this FMU does not provide per-element dependencies "
        "(providesPerElementDependencies = false; its ModelStructure lists them)",
        fmi3ValueReference dependent, size_t elementIndicesOfDependent[],
        fmi3ValueReference independents[], size_t elementIndicesOfIndependents[],
        fmi3DependencyKind dependencyKinds[], size_t nDependencies)
REFUSED(fmi3GetDirectionalDerivative, "this FMU provides no directional derivatives "
        "(providesDirectionalDerivatives = false)", const fmi3ValueReference unknowns[],
        size_t nUnknowns, const fmi3ValueReference knowns[], size_t nKnowns,
        const fmi3Float64 seed[], size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity)
REFUSED(fmi3GetAdjointDerivative, "this FMU provides no adjoint derivatives "
        "(providesAdjointDerivatives = false)", const fmi3ValueReference unknowns[],
        size_t nUnknowns, const fmi3ValueReference knowns[], size_t nKnowns,
        const fmi3Float64 seed[], size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity)
REFUSED(fmi3GetClock, NO_CLOCKS, const fmi3ValueReference vr[], size_t nvr, fmi3Clock values[])
REFUSED(fmi3SetClock, NO_CLOCKS, const fmi3ValueReference vr[], size_t nvr,
        const fmi3Clock values[])
REFUSED(fmi3GetIntervalDecimal, NO_CLOCKS, const fmi3ValueReference vr[], size_t nvr,
        fmi3Float64 intervals[], fmi3IntervalQualifier qualifiers[])
REFUSED(fmi3GetIntervalFraction, NO_CLOCKS, const fmi3ValueReference vr[], size_t nvr,
        fmi3UInt64 counters[], fmi3UInt64 resolutions[], fmi3IntervalQualifier qualifiers[])
REFUSED(fmi3GetShiftDecimal, NO_CLOCKS, const fmi3ValueReference vr[], size_t nvr,
        fmi3Float64 shifts[])
REFUSED(fmi3GetShiftFraction, NO_CLOCKS, const fmi3ValueReference vr[], size_t nvr,
        fmi3UInt64 counters[], fmi3UInt64 resolutions[])
REFUSED(fmi3SetIntervalDecimal, NO_CLOCKS, const fmi3ValueReference vr[], size_t nvr,
        const fmi3Float64 intervals[])
REFUSED(fmi3SetIntervalFraction, NO_CLOCKS, const fmi3ValueReference vr[], size_t nvr,
        const fmi3UInt64 counters[], const fmi3UInt64 resolutions[])
REFUSED(fmi3SetShiftDecimal, NO_CLOCKS, const fmi3ValueReference vr[], size_t nvr,
        const fmi3Float64 shifts[])
REFUSED(fmi3SetShiftFraction, NO_CLOCKS, const fmi3ValueReference vr[], size_t nvr,
        const fmi3UInt64 counters[], const fmi3UInt64 resolutions[])
REFUSED(fmi3ActivateModelPartition, NO_CLOCKS, fmi3ValueReference clockReference,
        fmi3Float64 activationTime)
