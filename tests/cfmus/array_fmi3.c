/*
 * CArray3: an FMI 3.0 Co-Simulation FMU in plain C whose ports are FMI 3.0
 * arrays and numbers of other types than Float64, so that a master can be
 * shown exchanging them:
 *
 *   vr  name   type     causality             what
 *    0  time   Float64  independent
 *    1  n      UInt64   structuralParameter   size of K, u, y, x (1..3, start 3)
 *    2  K      Float64  parameter [n, n]      gain matrix, tunable, start identity
 *    3  u      Float64  input [n]            a non-finite element is refused
 *    4  y      Float64  output [n]            y = K u (direct feedthrough)
 *    5  x      Float64  output [n]            x(t + h) = x(t) + h y unless hold
 *    6  v      Float32  input
 *    7  w      Float32  output                w = 2 v, in Float32 (feedthrough)
 *    8  k      Int32    input
 *    9  count  Int32    output                count = k + steps (feedthrough)
 *   10  base   Int64    parameter             fixed
 *   11  big    Int64    output                big = base + steps
 *   12  hold   Boolean  input                 while true, x is held
 *   13  odd    Boolean  output                steps is odd
 *
 * steps counts the completed fmi3DoStep calls.  x integrates y exactly for
 * u and K held over the step.  An array is read and written whole: one value
 * reference stands for all its elements, in row-major order, and nValues
 * counts them.  n is set in Configuration Mode only; changing it resets K to
 * the identity and u, x to zero.
 *
 * Model Exchange, Scheduled Execution, event mode, clocks and FMU states
 * are not offered; their functions exist (every importer binds the whole
 * API) and fail with a message saying so.
 */
#include <math.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"

/* Must equal instantiationToken in modelDescription.xml; cbuild.py checks
 * that it does before compiling. */
#define INSTANTIATION_TOKEN "{4f0b7c2e-93a1-4d6e-b8c5-2a7e19d06f3b}"

#define N_MAX 3

enum {
    VR_TIME, VR_N, VR_K, VR_U, VR_Y, VR_X, VR_V, VR_W, VR_KIN, VR_COUNT_OUT, VR_BASE, VR_BIG,
    VR_HOLD, VR_ODD, N_VARIABLES
};

typedef enum {
    MODE_INSTANTIATED,
    MODE_CONFIGURATION,
    MODE_INITIALIZATION,
    MODE_STEP,
    MODE_TERMINATED
} Mode;

typedef enum { T_FLOAT64, T_FLOAT32, T_INT32, T_INT64, T_UINT64, T_BOOLEAN } Type;

typedef struct {
    fmi3Float64 time;
    fmi3UInt64 n;
    fmi3Float64 K[N_MAX * N_MAX]; /* row-major, n x n */
    fmi3Float64 u[N_MAX];
    fmi3Float64 y[N_MAX];
    fmi3Float64 x[N_MAX];
    fmi3Float32 v;
    fmi3Float32 w;
    fmi3Int32 k;
    fmi3Int32 count;
    fmi3Int64 base;
    fmi3Int64 big;
    fmi3Boolean hold;
    fmi3Boolean odd;
    fmi3Int64 steps;
} Model;

typedef struct {
    Model s;
    Mode mode;
    char *instance_name;
    fmi3InstanceEnvironment env;
    fmi3LogMessageCallback log;
    fmi3Boolean logging_on;
} Instance;

#define M(mode) (1u << (mode))
#define ANY_MODE                                                                                   \
    (M(MODE_INSTANTIATED) | M(MODE_CONFIGURATION) | M(MODE_INITIALIZATION) | M(MODE_STEP) |        \
     M(MODE_TERMINATED))
#define BEFORE_START (M(MODE_INSTANTIATED) | M(MODE_INITIALIZATION))

/* Each variable: its name, type, shape (0 scalar, 1 vector [n], 2 matrix
 * [n, n]) and the modes in which it may be set (0: never). */
typedef struct {
    const char *name;
    Type type;
    int rank;
    unsigned settable;
} Variable;

static const Variable VARIABLES[N_VARIABLES] = {
    [VR_TIME] = {"time", T_FLOAT64, 0, 0},
    [VR_N] = {"n", T_UINT64, 0, M(MODE_CONFIGURATION)},
    [VR_K] = {"K", T_FLOAT64, 2, BEFORE_START | M(MODE_STEP)},
    [VR_U] = {"u", T_FLOAT64, 1, BEFORE_START | M(MODE_STEP)},
    [VR_Y] = {"y", T_FLOAT64, 1, 0},
    [VR_X] = {"x", T_FLOAT64, 1, BEFORE_START},
    [VR_V] = {"v", T_FLOAT32, 0, BEFORE_START | M(MODE_STEP)},
    [VR_W] = {"w", T_FLOAT32, 0, 0},
    [VR_KIN] = {"k", T_INT32, 0, BEFORE_START | M(MODE_STEP)},
    [VR_COUNT_OUT] = {"count", T_INT32, 0, 0},
    [VR_BASE] = {"base", T_INT64, 0, BEFORE_START},
    [VR_BIG] = {"big", T_INT64, 0, 0},
    [VR_HOLD] = {"hold", T_BOOLEAN, 0, BEFORE_START | M(MODE_STEP)},
    [VR_ODD] = {"odd", T_BOOLEAN, 0, 0},
};

static const char *const TYPE_NAMES[] = {"Float64", "Float32", "Int32", "Int64", "UInt64",
                                         "Boolean"};
static const size_t TYPE_SIZES[] = {sizeof(fmi3Float64), sizeof(fmi3Float32), sizeof(fmi3Int32),
                                    sizeof(fmi3Int64), sizeof(fmi3UInt64), sizeof(fmi3Boolean)};

/* ------------------------------------------------------------------------
 * The model
 * --------------------------------------------------------------------- */

/* Size n, K = identity, u = x = 0. */
static void resize(Model *s, fmi3UInt64 n)
{
    s->n = n;
    memset(s->K, 0, sizeof s->K);
    for (fmi3UInt64 i = 0; i < n; i++) {
        s->K[i * n + i] = 1.0;
    }
    memset(s->u, 0, sizeof s->u);
    memset(s->x, 0, sizeof s->x);
}

static void reset(Model *s)
{
    memset(s, 0, sizeof *s);
    resize(s, N_MAX);
}

/* The outputs from the inputs, parameters and steps. */
static void evaluate(Model *s)
{
    const fmi3UInt64 n = s->n;
    for (fmi3UInt64 i = 0; i < n; i++) {
        double sum = 0.0;
        for (fmi3UInt64 j = 0; j < n; j++) {
            sum += s->K[i * n + j] * s->u[j];
        }
        s->y[i] = sum;
    }
    s->w = 2.0f * s->v;
    s->count = (fmi3Int32)(s->k + s->steps);
    s->big = s->base + s->steps;
    s->odd = (s->steps % 2) == 1;
}

/* Number of values variable vr holds now. */
static size_t size_of(const Model *s, unsigned vr)
{
    switch (VARIABLES[vr].rank) {
    case 1: return (size_t)s->n;
    case 2: return (size_t)(s->n * s->n);
    default: return 1;
    }
}

static void *address(Model *s, unsigned vr)
{
    switch (vr) {
    case VR_TIME: return &s->time;
    case VR_N: return &s->n;
    case VR_K: return s->K;
    case VR_U: return s->u;
    case VR_Y: return s->y;
    case VR_X: return s->x;
    case VR_V: return &s->v;
    case VR_W: return &s->w;
    case VR_KIN: return &s->k;
    case VR_COUNT_OUT: return &s->count;
    case VR_BASE: return &s->base;
    case VR_BIG: return &s->big;
    case VR_HOLD: return &s->hold;
    default: return &s->odd;
    }
}

/* ------------------------------------------------------------------------
 * Logging
 * --------------------------------------------------------------------- */

static const char *const LOG_ERROR = "logStatusError";

/* Errors are always reported, so that a host that did not switch on debug
 * logging still learns why a call failed. */
__attribute__((format(printf, 4, 5))) static void
log_message(const Instance *m, fmi3Status status, const char *category, const char *fmt, ...)
{
    if (m == NULL || m->log == NULL || (status == fmi3OK && !m->logging_on)) {
        return;
    }
    char msg[512];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof msg, fmt, ap);
    va_end(ap);
    m->log(m->env, status, category, msg);
}

#define FAIL(m, ...)                                                                               \
    do {                                                                                           \
        log_message((m), fmi3Error, LOG_ERROR, __VA_ARGS__);                                       \
        return fmi3Error;                                                                          \
    } while (0)

static const char *mode_name(Mode mode)
{
    switch (mode) {
    case MODE_INSTANTIATED: return "Instantiated";
    case MODE_CONFIGURATION: return "Configuration Mode";
    case MODE_INITIALIZATION: return "Initialization Mode";
    case MODE_STEP: return "Step Mode";
    case MODE_TERMINATED: return "Terminated";
    }
    return "unknown mode";
}

/* Return fmi3Error (after logging) unless m may call `function` now. */
#define REQUIRE_MODE(m, function, allowed)                                                         \
    do {                                                                                           \
        if ((m) == NULL) {                                                                         \
            return fmi3Error;                                                                      \
        }                                                                                          \
        if (!(M((m)->mode) & (allowed))) {                                                         \
            FAIL((m), "%s is not allowed in %s", (function), mode_name((m)->mode));                \
        }                                                                                          \
    } while (0)

/* For the parts of the API this FMU does not offer. */
#define UNSUPPORTED(function, why)                                                                 \
    Instance *m = (Instance *)instance;                                                            \
    REQUIRE_MODE(m, function, ANY_MODE);                                                           \
    FAIL(m, "%s is not supported: %s", function, why)

/* ------------------------------------------------------------------------
 * Getting and setting values: one function per type over the table above
 * --------------------------------------------------------------------- */

/* The variable vr if it exists and has type `type`, else NULL after
 * logging which one it is. */
static const Variable *typed_variable(const Instance *m, const char *function, Type type,
                                      fmi3ValueReference vr)
{
    if (vr >= N_VARIABLES) {
        log_message(m, fmi3Error, LOG_ERROR, "%s: no variable has value reference %u (valid: 0..%d)",
                    function, vr, N_VARIABLES - 1);
        return NULL;
    }
    const Variable *v = &VARIABLES[vr];
    if (v->type != type) {
        log_message(m, fmi3Error, LOG_ERROR,
                    "%s: value reference %u is %s, a %s variable; use fmi3Get%s / fmi3Set%s",
                    function, vr, v->name, TYPE_NAMES[v->type], TYPE_NAMES[v->type],
                    TYPE_NAMES[v->type]);
        return NULL;
    }
    return v;
}

/* nValues must be the sum of the sizes of the variables requested. */
static fmi3Status check_count(Instance *m, const char *function,
                              const fmi3ValueReference vrs[], size_t nvr, size_t nValues)
{
    size_t total = 0;
    for (size_t i = 0; i < nvr; i++) {
        total += vrs[i] < N_VARIABLES ? size_of(&m->s, vrs[i]) : 1;
    }
    if (total != nValues) {
        FAIL(m, "%s: nValues = %zu, but the %zu variables requested hold %zu values (an array "
                "counts all its elements: u, y, x have n = %llu, K has n x n)",
             function, nValues, nvr, total, (unsigned long long)m->s.n);
    }
    return fmi3OK;
}

static fmi3Status get_values(Instance *m, const char *function, Type type,
                             const fmi3ValueReference vrs[], size_t nvr, void *values,
                             size_t nValues)
{
    REQUIRE_MODE(m, function, ANY_MODE);
    if (check_count(m, function, vrs, nvr, nValues) != fmi3OK) {
        return fmi3Error;
    }
    evaluate(&m->s);
    char *out = (char *)values;
    for (size_t i = 0; i < nvr; i++) {
        if (typed_variable(m, function, type, vrs[i]) == NULL) {
            return fmi3Error;
        }
        const size_t bytes = size_of(&m->s, vrs[i]) * TYPE_SIZES[type];
        memcpy(out, address(&m->s, vrs[i]), bytes);
        out += bytes;
    }
    return fmi3OK;
}

/* The new value of n, checked: 1..N_MAX; the arrays are reset only when it
 * changes. */
static fmi3Status set_size(Instance *m, const char *function, fmi3UInt64 n)
{
    if (n < 1 || n > N_MAX) {
        FAIL(m, "%s: n = %llu is out of range; the arrays hold 1..%d elements", function,
             (unsigned long long)n, N_MAX);
    }
    if (n != m->s.n) {
        resize(&m->s, n);
    }
    return fmi3OK;
}

/* A non-finite element of u is refused before anything is set, so that a
 * master can be shown failing on a set in the middle of a run. */
static fmi3Status refuse_non_finite_u(Instance *m, const char *function,
                                      const fmi3ValueReference vrs[], size_t nvr,
                                      const fmi3Float64 values[])
{
    for (size_t i = 0, at = 0; i < nvr && vrs[i] < N_VARIABLES; i++) {
        const size_t n = size_of(&m->s, vrs[i]);
        for (size_t j = 0; vrs[i] == VR_U && j < n; j++) {
            if (!isfinite(values[at + j])) {
                FAIL(m, "%s: u[%zu] = %g is not finite; nothing was set", function, j + 1,
                     values[at + j]);
            }
        }
        at += n;
    }
    return fmi3OK;
}

static fmi3Status set_values(Instance *m, const char *function, Type type,
                             const fmi3ValueReference vrs[], size_t nvr, const void *values,
                             size_t nValues)
{
    REQUIRE_MODE(m, function, ANY_MODE & ~M(MODE_TERMINATED));
    if (check_count(m, function, vrs, nvr, nValues) != fmi3OK) {
        return fmi3Error;
    }
    if (type == T_FLOAT64 && refuse_non_finite_u(m, function, vrs, nvr, values) != fmi3OK) {
        return fmi3Error;
    }
    const char *in = (const char *)values;
    for (size_t i = 0; i < nvr; i++) {
        const Variable *v = typed_variable(m, function, type, vrs[i]);
        if (v == NULL) {
            return fmi3Error;
        }
        if (!(M(m->mode) & v->settable)) {
            FAIL(m, "%s: %s cannot be set in %s (%s)", function, v->name, mode_name(m->mode),
                 v->settable == 0 ? "it is computed by the FMU"
                 : vrs[i] == VR_N ? "a structural parameter is set in Configuration Mode"
                                  : "it is fixed after initialization");
        }
        const size_t bytes = size_of(&m->s, vrs[i]) * TYPE_SIZES[type];
        if (vrs[i] == VR_N) {
            fmi3UInt64 n;
            memcpy(&n, in, sizeof n);
            if (set_size(m, function, n) != fmi3OK) {
                return fmi3Error;
            }
        } else {
            memcpy(address(&m->s, vrs[i]), in, bytes);
        }
        in += bytes;
    }
    return fmi3OK;
}

#define GETTER_SETTER(T, type)                                                                     \
    fmi3Status fmi3Get##T(fmi3Instance instance, const fmi3ValueReference valueReferences[],       \
                          size_t nValueReferences, fmi3##T values[], size_t nValues)               \
    {                                                                                              \
        return get_values((Instance *)instance, "fmi3Get" #T, type, valueReferences,              \
                          nValueReferences, values, nValues);                                      \
    }                                                                                              \
    fmi3Status fmi3Set##T(fmi3Instance instance, const fmi3ValueReference valueReferences[],       \
                          size_t nValueReferences, const fmi3##T values[], size_t nValues)         \
    {                                                                                              \
        return set_values((Instance *)instance, "fmi3Set" #T, type, valueReferences,              \
                          nValueReferences, values, nValues);                                      \
    }

GETTER_SETTER(Float64, T_FLOAT64)
GETTER_SETTER(Float32, T_FLOAT32)
GETTER_SETTER(Int32, T_INT32)
GETTER_SETTER(Int64, T_INT64)
GETTER_SETTER(UInt64, T_UINT64)
GETTER_SETTER(Boolean, T_BOOLEAN)

/* The model has no variables of the other types: an empty request
 * succeeds, a value reference is an error. */
#define NO_VARIABLES_OF_TYPE(function, type_name)                                                  \
    Instance *m = (Instance *)instance;                                                            \
    (void)values;                                                                                  \
    (void)nValues;                                                                                 \
    REQUIRE_MODE(m, function, ANY_MODE);                                                           \
    if (nValueReferences > 0) {                                                                    \
        FAIL(m, "%s: the model has no " type_name " variables (value reference %u requested)",    \
             function, valueReferences[0]);                                                        \
    }                                                                                              \
    return fmi3OK

#define GETTER_SETTER_WITHOUT_VARIABLES(T)                                                         \
    fmi3Status fmi3Get##T(fmi3Instance instance, const fmi3ValueReference valueReferences[],       \
                          size_t nValueReferences, fmi3##T values[], size_t nValues)               \
    {                                                                                              \
        NO_VARIABLES_OF_TYPE("fmi3Get" #T, #T);                                                    \
    }                                                                                              \
    fmi3Status fmi3Set##T(fmi3Instance instance, const fmi3ValueReference valueReferences[],       \
                          size_t nValueReferences, const fmi3##T values[], size_t nValues)         \
    {                                                                                              \
        NO_VARIABLES_OF_TYPE("fmi3Set" #T, #T);                                                    \
    }

GETTER_SETTER_WITHOUT_VARIABLES(Int8)
GETTER_SETTER_WITHOUT_VARIABLES(UInt8)
GETTER_SETTER_WITHOUT_VARIABLES(Int16)
GETTER_SETTER_WITHOUT_VARIABLES(UInt16)
GETTER_SETTER_WITHOUT_VARIABLES(UInt32)
GETTER_SETTER_WITHOUT_VARIABLES(String)

fmi3Status fmi3GetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                         size_t nValueReferences, size_t valueSizes[], fmi3Binary values[],
                         size_t nValues)
{
    (void)valueSizes;
    NO_VARIABLES_OF_TYPE("fmi3GetBinary", "Binary");
}

fmi3Status fmi3SetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                         size_t nValueReferences, const size_t valueSizes[],
                         const fmi3Binary values[], size_t nValues)
{
    (void)valueSizes;
    NO_VARIABLES_OF_TYPE("fmi3SetBinary", "Binary");
}

fmi3Status fmi3GetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, fmi3Clock values[])
{
    const size_t nValues = 0;
    NO_VARIABLES_OF_TYPE("fmi3GetClock", "Clock");
}

fmi3Status fmi3SetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, const fmi3Clock values[])
{
    const size_t nValues = 0;
    NO_VARIABLES_OF_TYPE("fmi3SetClock", "Clock");
}

/* ------------------------------------------------------------------------
 * Version, logging, instantiation
 * --------------------------------------------------------------------- */

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[])
{
    Instance *m = (Instance *)instance;
    REQUIRE_MODE(m, "fmi3SetDebugLogging", ANY_MODE);
    for (size_t i = 0; i < nCategories; i++) {
        if (strcmp(categories[i], LOG_ERROR) != 0) {
            FAIL(m, "fmi3SetDebugLogging: unknown log category '%s' (the category is %s)",
                 categories[i], LOG_ERROR);
        }
    }
    m->logging_on = loggingOn;
    return fmi3OK;
}

static void log_without_instance(fmi3InstanceEnvironment env, fmi3LogMessageCallback log,
                                 const char *message)
{
    if (log != NULL) {
        log(env, fmi3Error, LOG_ERROR, message);
    }
}

fmi3Instance fmi3InstantiateCoSimulation(
    fmi3String instanceName, fmi3String instantiationToken, fmi3String resourcePath,
    fmi3Boolean visible, fmi3Boolean loggingOn, fmi3Boolean eventModeUsed,
    fmi3Boolean earlyReturnAllowed, const fmi3ValueReference requiredIntermediateVariables[],
    size_t nRequiredIntermediateVariables, fmi3InstanceEnvironment instanceEnvironment,
    fmi3LogMessageCallback logMessage, fmi3IntermediateUpdateCallback intermediateUpdate)
{
    (void)resourcePath;                  /* the model needs no resources */
    (void)visible;                       /* nothing to show */
    (void)earlyReturnAllowed;            /* a step always completes */
    (void)requiredIntermediateVariables; /* no intermediate updates */
    (void)intermediateUpdate;
    if (instantiationToken == NULL || strcmp(instantiationToken, INSTANTIATION_TOKEN) != 0) {
        log_without_instance(instanceEnvironment, logMessage,
                             "fmi3InstantiateCoSimulation: the instantiation token does not match "
                             "this binary's " INSTANTIATION_TOKEN "; the modelDescription.xml and "
                             "the shared library come from different builds");
        return NULL;
    }
    if (eventModeUsed || nRequiredIntermediateVariables > 0) {
        log_without_instance(instanceEnvironment, logMessage,
                             "fmi3InstantiateCoSimulation: neither event mode nor intermediate "
                             "variable access is offered (hasEventMode and "
                             "providesIntermediateUpdate are false)");
        return NULL;
    }
    const char *name = instanceName != NULL ? instanceName : "CArray3";
    Instance *m = (Instance *)calloc(1, sizeof(Instance));
    if (m == NULL) {
        return NULL;
    }
    m->instance_name = (char *)malloc(strlen(name) + 1);
    if (m->instance_name == NULL) {
        free(m);
        return NULL;
    }
    strcpy(m->instance_name, name);
    m->env = instanceEnvironment;
    m->log = logMessage;
    m->logging_on = loggingOn;
    reset(&m->s);
    m->mode = MODE_INSTANTIATED;
    return m;
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible,
                                          fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage)
{
    (void)instanceName;
    (void)instantiationToken;
    (void)resourcePath;
    (void)visible;
    (void)loggingOn;
    log_without_instance(instanceEnvironment, logMessage,
                         "fmi3InstantiateModelExchange: CArray3 offers Co-Simulation only");
    return NULL;
}

fmi3Instance fmi3InstantiateScheduledExecution(
    fmi3String instanceName, fmi3String instantiationToken, fmi3String resourcePath,
    fmi3Boolean visible, fmi3Boolean loggingOn, fmi3InstanceEnvironment instanceEnvironment,
    fmi3LogMessageCallback logMessage, fmi3ClockUpdateCallback clockUpdate,
    fmi3LockPreemptionCallback lockPreemption, fmi3UnlockPreemptionCallback unlockPreemption)
{
    (void)instanceName;
    (void)instantiationToken;
    (void)resourcePath;
    (void)visible;
    (void)loggingOn;
    (void)clockUpdate;
    (void)lockPreemption;
    (void)unlockPreemption;
    log_without_instance(instanceEnvironment, logMessage,
                         "fmi3InstantiateScheduledExecution: CArray3 offers Co-Simulation only");
    return NULL;
}

void fmi3FreeInstance(fmi3Instance instance)
{
    Instance *m = (Instance *)instance;
    if (m == NULL) {
        return;
    }
    free(m->instance_name);
    free(m);
}

/* ------------------------------------------------------------------------
 * Configuration, initialization, termination, reset
 * --------------------------------------------------------------------- */

fmi3Status fmi3EnterConfigurationMode(fmi3Instance instance)
{
    Instance *m = (Instance *)instance;
    REQUIRE_MODE(m, "fmi3EnterConfigurationMode", M(MODE_INSTANTIATED));
    m->mode = MODE_CONFIGURATION;
    return fmi3OK;
}

fmi3Status fmi3ExitConfigurationMode(fmi3Instance instance)
{
    Instance *m = (Instance *)instance;
    REQUIRE_MODE(m, "fmi3ExitConfigurationMode", M(MODE_CONFIGURATION));
    m->mode = MODE_INSTANTIATED;
    return fmi3OK;
}

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined,
                                       fmi3Float64 tolerance, fmi3Float64 startTime,
                                       fmi3Boolean stopTimeDefined, fmi3Float64 stopTime)
{
    Instance *m = (Instance *)instance;
    (void)toleranceDefined; /* the step is exact */
    (void)tolerance;
    (void)stopTimeDefined; /* the model is valid for all t */
    (void)stopTime;
    REQUIRE_MODE(m, "fmi3EnterInitializationMode", M(MODE_INSTANTIATED));
    m->s.time = startTime;
    m->mode = MODE_INITIALIZATION;
    return fmi3OK;
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance)
{
    Instance *m = (Instance *)instance;
    REQUIRE_MODE(m, "fmi3ExitInitializationMode", M(MODE_INITIALIZATION));
    m->mode = MODE_STEP;
    return fmi3OK;
}

fmi3Status fmi3EnterEventMode(fmi3Instance instance)
{
    UNSUPPORTED("fmi3EnterEventMode", "hasEventMode is false");
}

fmi3Status fmi3Terminate(fmi3Instance instance)
{
    Instance *m = (Instance *)instance;
    REQUIRE_MODE(m, "fmi3Terminate", M(MODE_STEP));
    m->mode = MODE_TERMINATED;
    return fmi3OK;
}

fmi3Status fmi3Reset(fmi3Instance instance)
{
    Instance *m = (Instance *)instance;
    REQUIRE_MODE(m, "fmi3Reset", ANY_MODE);
    reset(&m->s);
    m->mode = MODE_INSTANTIATED;
    return fmi3OK;
}

/* ------------------------------------------------------------------------
 * Co-Simulation
 * --------------------------------------------------------------------- */

fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint,
                      fmi3Float64 communicationStepSize,
                      fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                      fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation,
                      fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime)
{
    Instance *m = (Instance *)instance;
    (void)noSetFMUStatePriorToCurrentPoint; /* no FMU states are offered */
    REQUIRE_MODE(m, "fmi3DoStep", M(MODE_STEP));
    *eventHandlingNeeded = fmi3False;
    *terminateSimulation = fmi3False;
    *earlyReturn = fmi3False;
    *lastSuccessfulTime = m->s.time;
    const double h = communicationStepSize;
    if (!(h >= 0.0) || !isfinite(h)) {
        FAIL(m, "fmi3DoStep at t = %.17g s: communication step size %g s is not a finite "
                "non-negative number", currentCommunicationPoint, h);
    }
    Model *s = &m->s;
    evaluate(s);
    if (!s->hold) {
        for (fmi3UInt64 i = 0; i < s->n; i++) {
            s->x[i] += h * s->y[i];
        }
    }
    s->steps += 1;
    s->time = currentCommunicationPoint + h;
    *lastSuccessfulTime = s->time;
    return fmi3OK;
}

fmi3Status fmi3EnterStepMode(fmi3Instance instance)
{
    UNSUPPORTED("fmi3EnterStepMode", "the instance enters Step Mode directly from "
                                     "fmi3ExitInitializationMode (hasEventMode is false)");
}

fmi3Status fmi3GetOutputDerivatives(fmi3Instance instance,
                                    const fmi3ValueReference valueReferences[],
                                    size_t nValueReferences, const fmi3Int32 orders[],
                                    fmi3Float64 values[], size_t nValues)
{
    (void)valueReferences;
    (void)nValueReferences;
    (void)orders;
    (void)values;
    (void)nValues;
    UNSUPPORTED("fmi3GetOutputDerivatives", "maxOutputDerivativeOrder is 0");
}

fmi3Status fmi3ActivateModelPartition(fmi3Instance instance, fmi3ValueReference clockReference,
                                      fmi3Float64 activationTime)
{
    (void)clockReference;
    (void)activationTime;
    UNSUPPORTED("fmi3ActivateModelPartition", "CArray3 offers Co-Simulation only");
}

/* ------------------------------------------------------------------------
 * What is not offered: dependencies at run time, partial derivatives, FMU
 * states, clocks, Model Exchange
 * --------------------------------------------------------------------- */

#define NO_STATES "canGetAndSetFMUState is false"
#define NO_CLOCKS "the model has no clocks"
#define CS_ONLY "CArray3 offers Co-Simulation only"

fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance instance,
                                               fmi3ValueReference valueReference,
                                               size_t *nDependencies)
{
    (void)valueReference;
    (void)nDependencies;
    UNSUPPORTED("fmi3GetNumberOfVariableDependencies",
                "the dependencies are declared in modelDescription.xml");
}

fmi3Status fmi3GetVariableDependencies(fmi3Instance instance, fmi3ValueReference dependent,
                                       size_t elementIndicesOfDependent[],
                                       fmi3ValueReference independents[],
                                       size_t elementIndicesOfIndependents[],
                                       fmi3DependencyKind dependencyKinds[], size_t nDependencies)
{
    (void)dependent;
    (void)elementIndicesOfDependent;
    (void)independents;
    (void)elementIndicesOfIndependents;
    (void)dependencyKinds;
    (void)nDependencies;
    UNSUPPORTED("fmi3GetVariableDependencies",
                "the dependencies are declared in modelDescription.xml");
}

fmi3Status fmi3GetDirectionalDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[],
                                        size_t nUnknowns, const fmi3ValueReference knowns[],
                                        size_t nKnowns, const fmi3Float64 seed[], size_t nSeed,
                                        fmi3Float64 sensitivity[], size_t nSensitivity)
{
    (void)unknowns;
    (void)nUnknowns;
    (void)knowns;
    (void)nKnowns;
    (void)seed;
    (void)nSeed;
    (void)sensitivity;
    (void)nSensitivity;
    UNSUPPORTED("fmi3GetDirectionalDerivative", "providesDirectionalDerivative is false");
}

fmi3Status fmi3GetAdjointDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[],
                                    size_t nUnknowns, const fmi3ValueReference knowns[],
                                    size_t nKnowns, const fmi3Float64 seed[], size_t nSeed,
                                    fmi3Float64 sensitivity[], size_t nSensitivity)
{
    (void)unknowns;
    (void)nUnknowns;
    (void)knowns;
    (void)nKnowns;
    (void)seed;
    (void)nSeed;
    (void)sensitivity;
    (void)nSensitivity;
    UNSUPPORTED("fmi3GetAdjointDerivative", "providesAdjointDerivatives is false");
}

fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *FMUState)
{
    (void)FMUState;
    UNSUPPORTED("fmi3GetFMUState", NO_STATES);
}

fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState FMUState)
{
    (void)FMUState;
    UNSUPPORTED("fmi3SetFMUState", NO_STATES);
}

fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *FMUState)
{
    (void)FMUState;
    UNSUPPORTED("fmi3FreeFMUState", NO_STATES);
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState FMUState, size_t *size)
{
    (void)FMUState;
    (void)size;
    UNSUPPORTED("fmi3SerializedFMUStateSize", NO_STATES);
}

fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState FMUState,
                                 fmi3Byte serializedState[], size_t size)
{
    (void)FMUState;
    (void)serializedState;
    (void)size;
    UNSUPPORTED("fmi3SerializeFMUState", NO_STATES);
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte serializedState[],
                                   size_t size, fmi3FMUState *FMUState)
{
    (void)serializedState;
    (void)size;
    (void)FMUState;
    UNSUPPORTED("fmi3DeserializeFMUState", NO_STATES);
}

fmi3Status fmi3GetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                  size_t nValueReferences, fmi3Float64 intervals[],
                                  fmi3IntervalQualifier qualifiers[])
{
    (void)valueReferences;
    (void)nValueReferences;
    (void)intervals;
    (void)qualifiers;
    UNSUPPORTED("fmi3GetIntervalDecimal", NO_CLOCKS);
}

fmi3Status fmi3GetIntervalFraction(fmi3Instance instance,
                                   const fmi3ValueReference valueReferences[],
                                   size_t nValueReferences, fmi3UInt64 counters[],
                                   fmi3UInt64 resolutions[], fmi3IntervalQualifier qualifiers[])
{
    (void)valueReferences;
    (void)nValueReferences;
    (void)counters;
    (void)resolutions;
    (void)qualifiers;
    UNSUPPORTED("fmi3GetIntervalFraction", NO_CLOCKS);
}

fmi3Status fmi3GetShiftDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                               size_t nValueReferences, fmi3Float64 shifts[])
{
    (void)valueReferences;
    (void)nValueReferences;
    (void)shifts;
    UNSUPPORTED("fmi3GetShiftDecimal", NO_CLOCKS);
}

fmi3Status fmi3GetShiftFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                size_t nValueReferences, fmi3UInt64 counters[],
                                fmi3UInt64 resolutions[])
{
    (void)valueReferences;
    (void)nValueReferences;
    (void)counters;
    (void)resolutions;
    UNSUPPORTED("fmi3GetShiftFraction", NO_CLOCKS);
}

fmi3Status fmi3SetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                  size_t nValueReferences, const fmi3Float64 intervals[])
{
    (void)valueReferences;
    (void)nValueReferences;
    (void)intervals;
    UNSUPPORTED("fmi3SetIntervalDecimal", NO_CLOCKS);
}

fmi3Status fmi3SetIntervalFraction(fmi3Instance instance,
                                   const fmi3ValueReference valueReferences[],
                                   size_t nValueReferences, const fmi3UInt64 counters[],
                                   const fmi3UInt64 resolutions[])
{
    (void)valueReferences;
    (void)nValueReferences;
    (void)counters;
    (void)resolutions;
    UNSUPPORTED("fmi3SetIntervalFraction", NO_CLOCKS);
}

fmi3Status fmi3SetShiftDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                               size_t nValueReferences, const fmi3Float64 shifts[])
{
    (void)valueReferences;
    (void)nValueReferences;
    (void)shifts;
    UNSUPPORTED("fmi3SetShiftDecimal", NO_CLOCKS);
}

fmi3Status fmi3SetShiftFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                size_t nValueReferences, const fmi3UInt64 counters[],
                                const fmi3UInt64 resolutions[])
{
    (void)valueReferences;
    (void)nValueReferences;
    (void)counters;
    (void)resolutions;
    UNSUPPORTED("fmi3SetShiftFraction", NO_CLOCKS);
}

fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance instance)
{
    UNSUPPORTED("fmi3EvaluateDiscreteStates", CS_ONLY);
}

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean *discreteStatesNeedUpdate,
                                    fmi3Boolean *terminateSimulation,
                                    fmi3Boolean *nominalsOfContinuousStatesChanged,
                                    fmi3Boolean *valuesOfContinuousStatesChanged,
                                    fmi3Boolean *nextEventTimeDefined, fmi3Float64 *nextEventTime)
{
    (void)discreteStatesNeedUpdate;
    (void)terminateSimulation;
    (void)nominalsOfContinuousStatesChanged;
    (void)valuesOfContinuousStatesChanged;
    (void)nextEventTimeDefined;
    (void)nextEventTime;
    UNSUPPORTED("fmi3UpdateDiscreteStates", CS_ONLY);
}

fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance)
{
    UNSUPPORTED("fmi3EnterContinuousTimeMode", CS_ONLY);
}

fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance,
                                       fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi3Boolean *enterEventMode,
                                       fmi3Boolean *terminateSimulation)
{
    (void)noSetFMUStatePriorToCurrentPoint;
    (void)enterEventMode;
    (void)terminateSimulation;
    UNSUPPORTED("fmi3CompletedIntegratorStep", CS_ONLY);
}

fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time)
{
    (void)time;
    UNSUPPORTED("fmi3SetTime", CS_ONLY);
}

fmi3Status fmi3SetContinuousStates(fmi3Instance instance, const fmi3Float64 continuousStates[],
                                   size_t nContinuousStates)
{
    (void)continuousStates;
    (void)nContinuousStates;
    UNSUPPORTED("fmi3SetContinuousStates", CS_ONLY);
}

fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance instance, fmi3Float64 derivatives[],
                                             size_t nContinuousStates)
{
    (void)derivatives;
    (void)nContinuousStates;
    UNSUPPORTED("fmi3GetContinuousStateDerivatives", CS_ONLY);
}

fmi3Status fmi3GetEventIndicators(fmi3Instance instance, fmi3Float64 eventIndicators[],
                                  size_t nEventIndicators)
{
    (void)eventIndicators;
    (void)nEventIndicators;
    UNSUPPORTED("fmi3GetEventIndicators", CS_ONLY);
}

fmi3Status fmi3GetContinuousStates(fmi3Instance instance, fmi3Float64 continuousStates[],
                                   size_t nContinuousStates)
{
    (void)continuousStates;
    (void)nContinuousStates;
    UNSUPPORTED("fmi3GetContinuousStates", CS_ONLY);
}

fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance instance, fmi3Float64 nominals[],
                                             size_t nContinuousStates)
{
    (void)nominals;
    (void)nContinuousStates;
    UNSUPPORTED("fmi3GetNominalsOfContinuousStates", CS_ONLY);
}

fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t *nEventIndicators)
{
    (void)nEventIndicators;
    UNSUPPORTED("fmi3GetNumberOfEventIndicators", CS_ONLY);
}

fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t *nContinuousStates)
{
    (void)nContinuousStates;
    UNSUPPORTED("fmi3GetNumberOfContinuousStates", CS_ONLY);
}
