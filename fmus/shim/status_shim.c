/*
 * Status shim between an FMI 2.0 host and a pythonfmu co-simulation binary.
 *
 * pythonfmu can only return fmi2OK, fmi2Discard (doStep returned False) or
 * fmi2Fatal (a Python exception, which also destroys the Python instance).
 * The project's slaves report a refused call by logging a message with
 * fmi2Error status instead.  This shim loads the pythonfmu binary shipped
 * next to it (<model>.pythonfmu.so), forwards every call, and returns the
 * worst status logged during the call when it is worse than the one the
 * call returned: an invalid parameter makes fmi2ExitInitializationMode
 * return fmi2Error, a NaN input makes fmi2DoStep return fmi2Error.
 *
 * The inner binary always logs (so errors are seen); the shim forwards
 * messages of status fmi2Error and worse always, others only when the host
 * asked for logging (fmi2Instantiate loggingOn / fmi2SetDebugLogging).
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

typedef struct {
    fmi2Component inner;
    fmi2CallbackFunctions callbacks;       /* given to the inner binary */
    const fmi2CallbackFunctions *host;     /* the host's */
    fmi2Boolean logging;
    fmi2Status worst;                      /* worst status logged in this call */
} Shim;

static void *inner_lib = NULL;

static void *load_inner(void) {
    Dl_info info;
    char path[4096];
    if (inner_lib) return inner_lib;
    if (!dladdr((void *)&load_inner, &info) || !info.dli_fname) return NULL;
    size_t n = strlen(info.dli_fname);
    if (n < 3 || n + 16 > sizeof(path)) return NULL;
    memcpy(path, info.dli_fname, n - 3);               /* strip ".so" */
    strcpy(path + n - 3, ".pythonfmu.so");
    inner_lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    return inner_lib;
}

static void *sym(const char *name) {
    void *lib = load_inner();
    return lib ? dlsym(lib, name) : NULL;
}

static void shim_logger(fmi2ComponentEnvironment env, fmi2String instance, fmi2Status status,
                        fmi2String category, fmi2String message, ...) {
    Shim *s = (Shim *)env;
    char buf[8192];
    va_list ap;
    if (status > s->worst && status != fmi2Pending) s->worst = status;
    if (!s->host || !s->host->logger) return;
    if (!s->logging && status < fmi2Error) return;
    va_start(ap, message);
    vsnprintf(buf, sizeof(buf), message ? message : "", ap);
    va_end(ap);
    s->host->logger(s->host->componentEnvironment, instance, status, category, "%s", buf);
}

static fmi2Status escalate(Shim *s, fmi2Status st) {
    return (s->worst > st) ? s->worst : st;
}

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid,
                              fmi2String resources, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn) {
    fmi2InstantiateTYPE *f = (fmi2InstantiateTYPE *)sym("fmi2Instantiate");
    Shim *s;
    if (!f) {
        if (functions && functions->logger)
            functions->logger(functions->componentEnvironment, name, fmi2Fatal, "logStatusFatal",
                              "cannot load the pythonfmu binary next to this one: %s", dlerror());
        return NULL;
    }
    s = (Shim *)calloc(1, sizeof(Shim));
    if (!s) return NULL;
    s->host = functions;
    s->logging = loggingOn;
    if (functions) s->callbacks = *functions;
    s->callbacks.logger = shim_logger;
    s->callbacks.componentEnvironment = s;
    s->inner = f(name, type, guid, resources, &s->callbacks, visible, fmi2True);
    if (!s->inner) { free(s); return NULL; }
    return s;
}

void fmi2FreeInstance(fmi2Component c) {
    fmi2FreeInstanceTYPE *f = (fmi2FreeInstanceTYPE *)sym("fmi2FreeInstance");
    Shim *s = (Shim *)c;
    if (!s) return;
    if (f) f(s->inner);
    free(s);
}

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t n,
                               const fmi2String categories[]) {
    (void)n; (void)categories;
    ((Shim *)c)->logging = loggingOn;
    return fmi2OK;
}

/* Forward FN(c, ARGS...) to the inner binary and escalate its status. */
#define FORWARD(FN, PARAMS, ARGS)                                              \
    fmi2Status FN PARAMS {                                                     \
        static FN##TYPE *f = NULL;                                             \
        Shim *s = (Shim *)c;                                                   \
        fmi2Status st;                                                         \
        if (!f) f = (FN##TYPE *)sym(#FN);                                      \
        if (!f) return fmi2Error;                                              \
        s->worst = fmi2OK;                                                     \
        st = f ARGS;                                                           \
        return escalate(s, st);                                                \
    }

FORWARD(fmi2SetupExperiment,
        (fmi2Component c, fmi2Boolean tolDef, fmi2Real tol, fmi2Real t0, fmi2Boolean stopDef,
         fmi2Real stop),
        (s->inner, tolDef, tol, t0, stopDef, stop))
FORWARD(fmi2EnterInitializationMode, (fmi2Component c), (s->inner))
FORWARD(fmi2ExitInitializationMode, (fmi2Component c), (s->inner))
FORWARD(fmi2Terminate, (fmi2Component c), (s->inner))
FORWARD(fmi2Reset, (fmi2Component c), (s->inner))
FORWARD(fmi2GetReal, (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[]),
        (s->inner, vr, n, v))
FORWARD(fmi2GetInteger,
        (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer v[]),
        (s->inner, vr, n, v))
FORWARD(fmi2GetBoolean,
        (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[]),
        (s->inner, vr, n, v))
FORWARD(fmi2GetString,
        (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[]),
        (s->inner, vr, n, v))
FORWARD(fmi2SetReal,
        (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real v[]),
        (s->inner, vr, n, v))
FORWARD(fmi2SetInteger,
        (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer v[]),
        (s->inner, vr, n, v))
FORWARD(fmi2SetBoolean,
        (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean v[]),
        (s->inner, vr, n, v))
FORWARD(fmi2SetString,
        (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String v[]),
        (s->inner, vr, n, v))
FORWARD(fmi2GetFMUstate, (fmi2Component c, fmi2FMUstate *state), (s->inner, state))
FORWARD(fmi2SetFMUstate, (fmi2Component c, fmi2FMUstate state), (s->inner, state))
FORWARD(fmi2FreeFMUstate, (fmi2Component c, fmi2FMUstate *state), (s->inner, state))
FORWARD(fmi2SerializedFMUstateSize, (fmi2Component c, fmi2FMUstate state, size_t *size),
        (s->inner, state, size))
FORWARD(fmi2SerializeFMUstate,
        (fmi2Component c, fmi2FMUstate state, fmi2Byte bytes[], size_t size),
        (s->inner, state, bytes, size))
FORWARD(fmi2DeSerializeFMUstate,
        (fmi2Component c, const fmi2Byte bytes[], size_t size, fmi2FMUstate *state),
        (s->inner, bytes, size, state))
FORWARD(fmi2GetDirectionalDerivative,
        (fmi2Component c, const fmi2ValueReference u[], size_t nu, const fmi2ValueReference z[],
         size_t nz, const fmi2Real dv[], fmi2Real dz[]),
        (s->inner, u, nu, z, nz, dv, dz))
FORWARD(fmi2SetRealInputDerivatives,
        (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer order[],
         const fmi2Real v[]),
        (s->inner, vr, n, order, v))
FORWARD(fmi2GetRealOutputDerivatives,
        (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer order[],
         fmi2Real v[]),
        (s->inner, vr, n, order, v))
FORWARD(fmi2DoStep,
        (fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSetPrior),
        (s->inner, t, h, noSetPrior))
FORWARD(fmi2CancelStep, (fmi2Component c), (s->inner))
FORWARD(fmi2GetStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Status *v),
        (s->inner, k, v))
FORWARD(fmi2GetRealStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Real *v),
        (s->inner, k, v))
FORWARD(fmi2GetIntegerStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Integer *v),
        (s->inner, k, v))
FORWARD(fmi2GetBooleanStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Boolean *v),
        (s->inner, k, v))
FORWARD(fmi2GetStringStatus, (fmi2Component c, const fmi2StatusKind k, fmi2String *v),
        (s->inner, k, v))
