/*
 * A stand-in of pythonfmu's DLL (<model>.pythonfmu.dll) for
 * tests/test_win64_shim.py.  It does what pythonfmu's binary and the
 * project's slaves do as seen from the status shim, with one input u
 * (value reference 0), one output y = 2 u + t (1), a parameter k (2):
 *
 *   - every call logs its name and returns fmi2OK (pythonfmu checks nothing);
 *   - an empty fmi2GetReal announces the slave's fast table (fast_layout.h)
 *     in a message of category "fastpath", as fmus/slave.py does; the table
 *     has no kernels, so the shim forwards fmi2DoStep here;
 *   - fmi2DoStep integrates u with its first input derivative (din), uses
 *     the input derivatives up and updates the outputs in the slave's arrays
 *     (v, and dout: dy/dt = 2 du/dt + 1 with the du/dt of that step, higher
 *     orders 0), as a slave that is not lazy does;
 *   - FMU states copy (u, y, k, t); serialized they are those 4 doubles;
 *   - fmi2SetInteger of value reference 99 logs a caught KeyboardInterrupt
 *     (category "interrupt"), as a slave does.
 *
 * It links python3.dll, as pythonfmu's DLL does.
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fast_layout.h"
#include "fmi2Functions.h"

__declspec(dllimport) int Py_IsInitialized(void);

#define N 4
typedef struct {
    fmi2CallbackFunctions cb;
    char name[256];
    double v[N], ctx[N_CTX], din[MAX_ORDER * N], dout[MAX_ORDER * N];
    double t, rate;  /* rate: du/dt in the last step */
    uint8_t flags[N];
    Fast fast;
} Inst;

/* The text is passed as the format, as pythonfmu passes its messages (the
 * shim reads a "fastpath" message unformatted); none of them has a '%'. */
static void say(Inst *m, fmi2Status st, const char *category, const char *text) {
    if (m->cb.logger) m->cb.logger(m->cb.componentEnvironment, m->name, st, category, text);
}

static void defaults(Inst *m) {
    memset(m->v, 0, sizeof(m->v));
    memset(m->ctx, 0, sizeof(m->ctx));
    memset(m->din, 0, sizeof(m->din));
    memset(m->dout, 0, sizeof(m->dout));
    m->v[2] = 2.0;
    m->t = 0.0;
    m->rate = 0.0;
    m->ctx[CTX_STALE] = 1.0;
    m->ctx[CTX_DSTALE] = 1.0;
}

static void outputs(Inst *m) {
    m->v[1] = 2.0 * m->v[0] + m->t;
    m->dout[1] = 2.0 * m->rate + 1.0;
    for (int k = 2; k <= MAX_ORDER; k++) m->dout[(k - 1) * N + 1] = 0.0;
    m->ctx[CTX_STALE] = 0.0;
    m->ctx[CTX_DSTALE] = 0.0;
}

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid,
                              fmi2String resources, const fmi2CallbackFunctions *cb,
                              fmi2Boolean visible, fmi2Boolean logging) {
    (void)type; (void)guid; (void)resources; (void)visible; (void)logging;
    if (!Py_IsInitialized()) return NULL;
    Inst *m = (Inst *)calloc(1, sizeof(Inst));
    m->cb = *cb;
    snprintf(m->name, sizeof(m->name), "%s", name);
    defaults(m);
    m->flags[0] = F_REAL | F_SETTABLE | F_DER_IN;
    m->flags[1] = F_REAL | F_DER_OUT;
    m->flags[2] = F_REAL | F_SETTABLE;
    m->flags[3] = F_REAL;
    m->fast.version = FAST_VERSION;
    m->fast.n = N;
    m->fast.v = m->v;
    m->fast.ctx = m->ctx;
    m->fast.flags = m->flags;
    m->fast.in_order = MAX_ORDER;
    m->fast.out_order = MAX_ORDER;
    m->fast.din = m->din;
    m->fast.dout = m->dout;
    say(m, fmi2OK, "logAll", "inner fmi2Instantiate");
    return m;
}

void fmi2FreeInstance(fmi2Component c) { free(c); }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cat[]) {
    (void)c; (void)on; (void)n; (void)cat;
    return fmi2OK;
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean td, fmi2Real tol, fmi2Real t0,
                               fmi2Boolean sd, fmi2Real stop) {
    Inst *m = (Inst *)c;
    (void)td; (void)tol; (void)sd; (void)stop;
    m->t = t0;
    say(m, fmi2OK, "logAll", "inner fmi2SetupExperiment");
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    say((Inst *)c, fmi2OK, "logAll", "inner fmi2EnterInitializationMode");
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    Inst *m = (Inst *)c;
    outputs(m);
    m->ctx[CTX_ENABLED] = 1.0;
    say(m, fmi2OK, "logAll", "inner fmi2ExitInitializationMode");
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c) {
    say((Inst *)c, fmi2OK, "logAll", "inner fmi2Terminate");
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c) {
    Inst *m = (Inst *)c;
    defaults(m);
    say(m, fmi2OK, "logAll", "inner fmi2Reset");
    return fmi2OK;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[]) {
    Inst *m = (Inst *)c;
    char text[64];
    if (n == 0) {
        snprintf(text, sizeof(text), "%llx", (unsigned long long)(uintptr_t)&m->fast);
        say(m, fmi2OK, "fastpath", text);
        return fmi2OK;
    }
    outputs(m);
    for (size_t i = 0; i < n; i++) {
        if (vr[i] >= N) {
            say(m, fmi2Error, "logStatusError", "inner fmi2GetReal: unknown value reference");
            return fmi2OK;  /* as pythonfmu: the status is in the log */
        }
        v[i] = m->v[vr[i]];
    }
    say(m, fmi2OK, "logAll", "inner fmi2GetReal");
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                       const fmi2Real v[]) {
    Inst *m = (Inst *)c;
    for (size_t i = 0; i < n; i++) m->v[vr[i] % N] = v[i];
    m->ctx[CTX_STALE] = m->ctx[CTX_DSTALE] = 1.0;
    say(m, fmi2OK, "logAll", "inner fmi2SetReal");
    return fmi2OK;
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSet) {
    Inst *m = (Inst *)c;
    (void)noSet;
    m->rate = m->din[0];
    m->v[0] += m->rate * h;
    memset(m->din, 0, sizeof(m->din));
    m->ctx[CTX_ORDER] = 0.0;
    m->t = t + h;
    m->ctx[CTX_TIME] = m->t;
    outputs(m);
    say(m, fmi2OK, "logAll", "inner fmi2DoStep");
    return fmi2OK;
}

/* FMU states: u, y, k, t. */
fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) {
    Inst *m = (Inst *)c;
    double *x = (double *)malloc(4 * sizeof(double));
    memcpy(x, m->v, 3 * sizeof(double));
    x[3] = m->t;
    *s = x;
    return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) {
    Inst *m = (Inst *)c;
    const double *x = (const double *)s;
    memcpy(m->v, x, 3 * sizeof(double));
    m->t = x[3];
    m->ctx[CTX_TIME] = m->t;
    m->ctx[CTX_STALE] = m->ctx[CTX_DSTALE] = 1.0;
    return fmi2OK;
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) {
    (void)c;
    free(*s);
    *s = NULL;
    return fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *n) {
    (void)c; (void)s;
    *n = 4 * sizeof(double);
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n) {
    (void)c;
    memcpy(b, s, n);
    return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t n,
                                   fmi2FMUstate *s) {
    (void)c;
    *s = malloc(n);
    memcpy(*s, b, n);
    return fmi2OK;
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                          const fmi2Integer v[]) {
    (void)v;
    if (n == 1 && vr[0] == 99)
        say((Inst *)c, fmi2Error, "interrupt", "KeyboardInterrupt caught in the slave");
    return fmi2OK;
}

#define TRIVIAL(NAME, PARAMS) fmi2Status NAME PARAMS { return fmi2OK; }
TRIVIAL(fmi2GetInteger, (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer v[]))
TRIVIAL(fmi2GetBoolean, (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[]))
TRIVIAL(fmi2GetString, (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[]))
TRIVIAL(fmi2SetBoolean, (fmi2Component c, const fmi2ValueReference vr[], size_t n,
                         const fmi2Boolean v[]))
TRIVIAL(fmi2SetString, (fmi2Component c, const fmi2ValueReference vr[], size_t n,
                        const fmi2String v[]))
TRIVIAL(fmi2GetDirectionalDerivative, (fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                       const fmi2ValueReference z[], size_t nz,
                                       const fmi2Real dv[], fmi2Real dz[]))
TRIVIAL(fmi2CancelStep, (fmi2Component c))
TRIVIAL(fmi2GetStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Status *v))
TRIVIAL(fmi2GetRealStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Real *v))
TRIVIAL(fmi2GetIntegerStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Integer *v))
TRIVIAL(fmi2GetBooleanStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Boolean *v))
TRIVIAL(fmi2GetStringStatus, (fmi2Component c, const fmi2StatusKind k, fmi2String *v))
