/*
 * Front of a pythonfmu co-simulation binary for FMI 2.0 hosts.
 *
 * pythonfmu's binary (<model>.pythonfmu.so, shipped next to this one) runs
 * the slave class in the host's interpreter or in one it starts.  This shim
 * loads it and stands in front of every call:
 *
 * Call sequence.  Each function is checked against the states of the FMI 2.0
 * co-simulation state machine (standard section 4.2.4) in which it may be
 * called: instantiated, initializationMode, stepComplete, stepFailed,
 * terminated, error, fatal (stepInProgress and stepCanceled never occur: a
 * step returns when it is done).  Called elsewhere it returns fmi2Error with a
 * message naming the call and the state.  fmi2DoStep also checks its
 * arguments: h > 0 and the communication point is the FMU's time.  A refused
 * call changes nothing, neither the model nor the state of the call sequence,
 * and a refused step leaves the model as it was before the step, so that a
 * master can correct the call (a smaller step, the right time) and go on;
 * fmi2SetFMUstate, fmi2Reset and fmi2FreeInstance work as well.  The error
 * state is entered when initialization fails or the slave reports an
 * internal error; from there the standard's ways out apply.
 *
 * Status.  pythonfmu returns only fmi2OK, fmi2Discard (do_step returned
 * False) or fmi2Fatal (a Python exception).  The slaves report a refused call
 * by logging with fmi2Error status (and never let an exception reach the
 * wrapper); the shim returns the worst status logged during a call when it is
 * worse than the one returned.  The inner binary always logs; messages of
 * status fmi2Error and worse are forwarded always, others only when the host
 * asked for logging (fmi2Instantiate loggingOn / fmi2SetDebugLogging).
 *
 * Instances and states.  The live instances and the FMU states handed out
 * are registered: a pointer that is not (a second fmi2FreeInstance, a state
 * of another instance) is refused instead of followed.  A serialized state
 * starts with a header (this model's GUID, the state of the call sequence,
 * the time, a checksum of the rest) checked before the bytes reach Python:
 * garbage, zeros or the state of another FMU are refused with fmi2Error.
 *
 * Exit.  pythonfmu's binary releases its interpreter state from a library
 * destructor (onLibraryUnload -> finalizePythonInterpreter, `pyState =
 * nullptr`).  At exit that destructor runs in _dl_fini, after exit() has run
 * the destructor of that same static std::shared_ptr: the assignment then
 * releases the control block a second time, decrementing a counter inside
 * freed memory, and a later exit-time free (often libgfortran's, which numpy
 * and SciPy load) aborts with 'corrupted double-linked list' or 'free():
 * corrupted unsorted chunks'.  So once the inner binary is loaded the shim
 * registers an exit handler that calls finalizePythonInterpreter itself:
 * exit handlers run last-registered first, so it runs before the static
 * destructor, which then, like the library destructor, finds an empty
 * pointer.  The shim pins itself (RTLD_NODELETE) so that the handler stays
 * valid after the host unloads the FMU; the inner binary is never unloaded
 * (it holds the interpreter's state).
 *
 * Reuse.  pythonfmu's fmi2Instantiate executes the slave's module again and
 * keeps what that defines (about 20 kB a time), so a process that creates and
 * frees instances in a loop would grow without bound.  A freed instance is
 * reset (fmi2Reset: a new Python object of the slave class) and kept; the
 * next fmi2Instantiate with the same instance name, resource location and
 * visibility takes it instead of a new one.
 *
 * Fast path.  The slave keeps its Real variables in one array and names
 * compiled kernels for its step, its outputs and its output derivatives
 * (fmus/fastpath.py): it hands this shim their table in a log message of
 * category "fastpath" (kept here, never forwarded).  In stepComplete and
 * while the slave allows it (initialized, not in error), logging on or off
 * (a call the fast path serves is one that succeeds, of which the slaves
 * log nothing; hosts such as libcosim instantiate with logging on),
 * fmi2GetReal, fmi2SetReal and fmi2DoStep are then served here without
 * entering Python; a call the fast path cannot serve (an unknown value
 * reference, a kernel that declines, a variable that is not an input) goes
 * to the slave, which reports it.  The input and output derivatives of FMI
 * 2.0 co-simulation (fmi2SetRealInputDerivatives,
 * fmi2GetRealOutputDerivatives) are always served here, from the slave's
 * arrays: pythonfmu has no such calls.
 *
 * Interrupts.  A KeyboardInterrupt raised inside the slave (Ctrl-C in a
 * Python host) is caught there and logged with category "interrupt": the
 * call returns fmi2Error and the shim raises the interrupt again in the host
 * (PyErr_SetInterrupt), where it belongs.
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <math.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

enum {
    INSTANTIATED = 1 << 0,
    INITIALIZATION_MODE = 1 << 1,
    STEP_COMPLETE = 1 << 2,
    STEP_IN_PROGRESS = 1 << 3,
    STEP_FAILED = 1 << 4,
    STEP_CANCELED = 1 << 5,
    TERMINATED = 1 << 6,
    ERROR = 1 << 7,
    FATAL = 1 << 8,
};

static const char *const STATE_NAMES[] = {
    "instantiated", "initializationMode", "stepComplete", "stepInProgress",
    "stepFailed", "stepCanceled", "terminated", "error", "fatal",
};
#define N_STATES 9

/* States in which each function may be called (FMI 2.0, section 4.2.4). */
#define ALIVE (INSTANTIATED | INITIALIZATION_MODE | STEP_COMPLETE | STEP_FAILED | \
               STEP_CANCELED | TERMINATED | ERROR)
#define MASK_SetDebugLogging (ALIVE | STEP_IN_PROGRESS)
#define MASK_SetupExperiment INSTANTIATED
#define MASK_EnterInitializationMode INSTANTIATED
#define MASK_ExitInitializationMode INITIALIZATION_MODE
#define MASK_Terminate (STEP_COMPLETE | STEP_FAILED)
#define MASK_Reset ALIVE
#define MASK_Get (INITIALIZATION_MODE | STEP_COMPLETE | STEP_FAILED | STEP_CANCELED | \
                  TERMINATED | ERROR)
#define MASK_Set (INSTANTIATED | INITIALIZATION_MODE | STEP_COMPLETE)
#define MASK_FMUstate ALIVE
#define MASK_GetDirectionalDerivative MASK_Get
#define MASK_SetRealInputDerivatives (INSTANTIATED | INITIALIZATION_MODE | STEP_COMPLETE)
#define MASK_GetRealOutputDerivatives (STEP_COMPLETE | STEP_FAILED | STEP_CANCELED | \
                                       TERMINATED | ERROR)
#define MASK_DoStep STEP_COMPLETE
#define MASK_CancelStep STEP_IN_PROGRESS
#define MASK_GetStatus (STEP_COMPLETE | STEP_IN_PROGRESS | STEP_FAILED | TERMINATED)

/* The slave's fast table (fmus/fastpath.py FastTable, same layout). */
#define FAST_VERSION 1
enum { CTX_TIME, CTX_STALE, CTX_ENABLED, CTX_ORDER, CTX_DSTALE };
enum { F_REAL = 1, F_SETTABLE = 2, F_DER_IN = 4, F_DER_OUT = 8 };
/* Fast.lazy: outputs stored (0), computed on read (LAZY_READ), or computed on read and held
 * across a step until an input is set (LAZY_HOLD: a sampled component) */
enum { LAZY_READ = 1, LAZY_HOLD = 2 };
typedef int32_t (*Kernel)(double t, double h, const int64_t *table);
typedef struct {
    int64_t version;
    int64_t n;               /* value references 0..n-1 */
    double *v;               /* the Real values, by value reference */
    double *ctx;             /* CTX_* */
    const uint8_t *flags;    /* F_* by value reference */
    Kernel step, refresh, derivatives;  /* NULL: Python */
    const int64_t *table;
    int64_t lazy;            /* 0, LAZY_READ or LAZY_HOLD */
    int64_t in_order;        /* input derivatives accepted up to this order */
    int64_t out_order;       /* output derivatives served up to this order */
    double *din;             /* din[(k-1)*n + vr] */
    double *dout;            /* dout[(k-1)*n + vr] */
} Fast;

typedef struct State {
    fmi2FMUstate inner;
    int state;
    double time;
    struct State *next;
} State;

typedef struct Shim {
    fmi2Component inner;
    fmi2CallbackFunctions callbacks;  /* given to the inner binary */
    fmi2CallbackFunctions host;       /* the host's */
    char *name;
    char *guid;
    fmi2Boolean logging;
    fmi2Status worst;                 /* worst status logged in this call */
    int internal;                     /* the slave reported an internal error */
    int interrupted;                  /* the slave caught a KeyboardInterrupt */
    int state;
    double time;
    State *states;
    char *resources;
    fmi2Boolean visible;
    Fast *fast;                       /* the slave's fast table, once announced */
    int asked;                        /* the slave was asked to announce it */
    struct Shim *next;
} Shim;

static pthread_mutex_t registry = PTHREAD_MUTEX_INITIALIZER;
static Shim *live = NULL;
static Shim *kept = NULL;  /* freed instances, reset, for reuse */
static int n_kept = 0;
#define MAX_KEPT 16
static void *inner_lib = NULL;

/* -- loading the inner binary and releasing it at exit ---------------------- */

static void release_interpreter_state(void) {
    void (*finalize)(void) = (void (*)(void))dlsym(inner_lib, "finalizePythonInterpreter");
    if (finalize) finalize();
}

static void *load_inner(void) {
    Dl_info info;
    char path[4096];
    void *lib, *self;
    if (inner_lib) return inner_lib;
    if (!dladdr((void *)&load_inner, &info) || !info.dli_fname) return NULL;
    size_t n = strlen(info.dli_fname);
    if (n < 3 || n + 16 > sizeof(path)) return NULL;
    memcpy(path, info.dli_fname, n - 3);               /* strip ".so" */
    strcpy(path + n - 3, ".pythonfmu.so");
    lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!lib) return NULL;
    self = dlopen(info.dli_fname, RTLD_NOW | RTLD_NOLOAD | RTLD_NODELETE);
    inner_lib = lib;
    if (self && dlsym(lib, "finalizePythonInterpreter")) atexit(release_interpreter_state);
    return inner_lib;
}

static void *sym(const char *name) {
    void *lib = load_inner();
    return lib ? dlsym(lib, name) : NULL;
}

/* The GUID in this FMU's modelDescription.xml (binaries/linux64/<model>.so
 * is three levels below it), or NULL if it cannot be read. */
static char *model_guid(void) {
    Dl_info info;
    char path[4096], buf[4096];
    if (!dladdr((void *)&model_guid, &info) || !info.dli_fname) return NULL;
    if (strlen(info.dli_fname) >= sizeof(path) - 32) return NULL;
    strcpy(path, info.dli_fname);
    for (int up = 0; up < 3; up++) {
        char *slash = strrchr(path, '/');
        if (!slash) return NULL;
        *slash = '\0';
    }
    strcat(path, "/modelDescription.xml");
    FILE *f = fopen(path, "rb");
    if (!f) return NULL;
    size_t got = fread(buf, 1, sizeof(buf) - 1, f);
    fclose(f);
    buf[got] = '\0';
    char *start = strstr(buf, " guid=\"");
    if (!start) return NULL;
    start += 7;
    char *end = strchr(start, '"');
    if (!end) return NULL;
    *end = '\0';
    return strdup(start);
}

/* -- registry ------------------------------------------------------------------- */

static Shim *find(fmi2Component c) {
    Shim *s;
    pthread_mutex_lock(&registry);
    for (s = live; s && s != (Shim *)c; s = s->next) {}
    pthread_mutex_unlock(&registry);
    return s;
}

static State *find_state(Shim *s, fmi2FMUstate state) {
    State *p;
    for (p = s->states; p && p != (State *)state; p = p->next) {}
    return p;
}

/* -- logging ---------------------------------------------------------------------- */

/* The host's logger gets the message already formatted, with every '%'
 * doubled and no arguments: a host that formats it (fmusim, fmpy's proxy)
 * prints it as is, and one that cannot format variadic arguments (a ctypes
 * logger) still gets the text, not a bare "%s". */
static void forward(Shim *s, fmi2Status status, fmi2String category, const char *text) {
    char out[16384];
    size_t j = 0;
    for (size_t i = 0; text[i] && j + 2 < sizeof(out); i++) {
        if (text[i] == '%') out[j++] = '%';
        out[j++] = text[i];
    }
    out[j] = '\0';
    s->host.logger(s->host.componentEnvironment, s->name, status, category, out);
}

static void shim_logger(fmi2ComponentEnvironment env, fmi2String instance, fmi2Status status,
                        fmi2String category, fmi2String message, ...) {
    Shim *s = (Shim *)env;
    char buf[8192];
    va_list ap;
    (void)instance;
    if (category && strcmp(category, "fastpath") == 0) {
        unsigned long long address = 0;
        if (message && sscanf(message, "%llx", &address) == 1 && address) {
            Fast *f = (Fast *)(uintptr_t)address;
            s->fast = f->version == FAST_VERSION ? f : NULL;
        }
        return;
    }
    if (status > s->worst && status != fmi2Pending) s->worst = status;
    if (category && strcmp(category, "internal") == 0) s->internal = 1;
    if (category && strcmp(category, "interrupt") == 0) s->interrupted = 1;
    if (!s->host.logger) return;
    if (!s->logging && status < fmi2Error) return;
    va_start(ap, message);
    vsnprintf(buf, sizeof(buf), message ? message : "", ap);
    va_end(ap);
    if (status >= fmi2Error && category &&
        (strcmp(category, "internal") == 0 || strcmp(category, "interrupt") == 0))
        category = "logStatusError";
    forward(s, status, category, buf);
}

static void shim_log(Shim *s, fmi2Status status, const char *fmt, ...) {
    char buf[2048];
    va_list ap;
    if (!s->host.logger) return;
    va_start(ap, fmt);
    vsnprintf(buf, sizeof(buf), fmt, ap);
    va_end(ap);
    forward(s, status, status >= fmi2Error ? "logStatusError" : "logAll", buf);
}

static const char *state_name(int state) {
    for (int i = 0; i < N_STATES; i++)
        if (state == (1 << i)) return STATE_NAMES[i];
    return "unknown";
}

static fmi2Status refuse(Shim *s, const char *call, int mask) {
    char allowed[256] = "";
    for (int i = 0; i < N_STATES; i++) {
        if (!(mask & (1 << i))) continue;
        if (allowed[0]) strcat(allowed, ", ");
        strcat(allowed, STATE_NAMES[i]);
    }
    shim_log(s, fmi2Error,
             "%s: not allowed in state %s (FMI 2.0 co-simulation allows it in: %s); "
             "the call was ignored", call, state_name(s->state), allowed);
    return fmi2Error;
}

/* -- around every forwarded call ------------------------------------------------------ */

static void begin(Shim *s) {
    s->worst = fmi2OK;
    s->internal = 0;
    s->interrupted = 0;
}

/* The status of a forwarded call; an internal error or fmi2Fatal moves the
 * instance to the error or fatal state, an interrupt goes on in the host. */
static fmi2Status end(Shim *s, fmi2Status st) {
    if (s->worst > st) st = s->worst;
    if (st == fmi2Fatal) {
        s->state = FATAL;
    } else if (s->internal) {
        s->state = ERROR;
    }
    if (s->interrupted) {
        void (*interrupt)(void) = (void (*)(void))dlsym(RTLD_DEFAULT, "PyErr_SetInterrupt");
        if (interrupt) interrupt();
    }
    return st;
}

/* -- fast path ------------------------------------------------------------------------- */

/* The slave's fast table, asking for it once (an empty fmi2GetReal makes the
 * slave announce it); NULL if there is none. */
static Fast *fast_table(Shim *s) {
    if (!s->fast && !s->asked) {
        fmi2GetRealTYPE *get = (fmi2GetRealTYPE *)sym("fmi2GetReal");
        fmi2ValueReference vr = 0;
        fmi2Real value = 0.0;
        s->asked = 1;
        if (get && s->state != FATAL) {
            fmi2Status worst = s->worst;
            get(s->inner, &vr, 0, &value);
            s->worst = worst;
        }
    }
    return s->fast;
}

/* The fast table if this call may be served by it. */
static Fast *serving(Shim *s) {
    Fast *f;
    if (s->state != STEP_COMPLETE) return NULL;
    f = fast_table(s);
    return f && f->ctx[CTX_ENABLED] != 0.0 ? f : NULL;
}

/* Outputs of a lazy slave computed from the current values; 0 if done. */
static int fast_refresh(Fast *f) {
    if (!f->lazy || f->ctx[CTX_STALE] == 0.0) return 0;
    if (!f->refresh || f->refresh(f->ctx[CTX_TIME], 0.0, f->table) != 0) return 1;
    f->ctx[CTX_STALE] = 0.0;
    return 0;
}

static void forget_fast(Shim *s) {
    s->fast = NULL;
    s->asked = 0;
}

#define ENTER(CALL, MASK)                                                      \
    Shim *s = find(c);                                                         \
    if (!s) return fmi2Error;                                                  \
    if (!(s->state & (MASK))) return refuse(s, CALL, MASK);

/* The inner function FN, looked up once. */
#define INNER(FN) \
    static FN##TYPE *f = NULL; \
    if (!f) f = (FN##TYPE *)sym(#FN); \
    if (!f) return fmi2Error;

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid,
                              fmi2String resources, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn) {
    fmi2InstantiateTYPE *f = (fmi2InstantiateTYPE *)sym("fmi2Instantiate");
    fmi2CallbackLogger log = functions ? functions->logger : NULL;
    fmi2ComponentEnvironment env = functions ? functions->componentEnvironment : NULL;
    char *expected;
    Shim *s;
    if (!f) {
        if (log) log(env, name, fmi2Error, "logStatusError",
                     "fmi2Instantiate: cannot load the pythonfmu binary next to this one: %s",
                     dlerror());
        return NULL;
    }
    if (!name || !name[0]) {
        if (log) log(env, "", fmi2Error, "logStatusError",
                     "fmi2Instantiate: the instance name is empty; give each instance a name");
        return NULL;
    }
    if (type != fmi2CoSimulation) {
        if (log) log(env, name, fmi2Error, "logStatusError",
                     "fmi2Instantiate: this FMU is for co-simulation only (fmuType %d "
                     "requested); instantiate it as fmi2CoSimulation", (int)type);
        return NULL;
    }
    expected = model_guid();
    if (expected && (!guid || strcmp(guid, expected) != 0)) {
        if (log) log(env, name, fmi2Error, "logStatusError",
                     "fmi2Instantiate: GUID '%s' is not this FMU's ('%s', modelDescription.xml); "
                     "the host read another modelDescription", guid ? guid : "(null)", expected);
        free(expected);
        return NULL;
    }
    pthread_mutex_lock(&registry);
    Shim **p;
    for (p = &kept; *p; p = &(*p)->next) {
        Shim *k = *p;
        if (strcmp(k->name, name) == 0 && k->visible == visible &&
            strcmp(k->resources, resources ? resources : "") == 0) break;
    }
    s = *p;
    if (s) {
        *p = s->next;
        n_kept--;
    }
    pthread_mutex_unlock(&registry);
    if (!s) {
        s = (Shim *)calloc(1, sizeof(Shim));
        if (!s) { free(expected); return NULL; }
        if (functions) s->host = *functions;  /* the inner binary may log while it starts */
        s->name = strdup(name);
        s->resources = strdup(resources ? resources : "");
        s->visible = visible;
        s->callbacks.logger = shim_logger;
        s->callbacks.componentEnvironment = s;
        if (!s->name || !s->resources ||
            !(s->inner = f(name, type, guid, resources, &s->callbacks, visible, fmi2True))) {
            free(s->name);
            free(s->resources);
            free(s);
            free(expected);
            return NULL;
        }
    }
    if (functions) s->host = *functions;
    s->callbacks.allocateMemory = s->host.allocateMemory;
    s->callbacks.freeMemory = s->host.freeMemory;
    s->callbacks.stepFinished = s->host.stepFinished;
    free(s->guid);
    s->guid = expected ? expected : strdup(guid ? guid : "");
    s->logging = loggingOn;
    s->state = INSTANTIATED;
    s->time = 0.0;
    pthread_mutex_lock(&registry);
    s->next = live;
    live = s;
    pthread_mutex_unlock(&registry);
    return s;
}

/* Free the shim's part of an instance, and the inner instance unless it
 * reported fmi2Fatal: pythonfmu has then released its Python objects already
 * and would release them again (a heap corruption); it is left allocated. */
static void destroy(Shim *s) {
    fmi2FreeInstanceTYPE *f = (fmi2FreeInstanceTYPE *)sym("fmi2FreeInstance");
    if (f && s->state != FATAL) f(s->inner);
    free(s->name);
    free(s->guid);
    free(s->resources);
    free(s);
}

void fmi2FreeInstance(fmi2Component c) {
    fmi2ResetTYPE *reset = (fmi2ResetTYPE *)sym("fmi2Reset");
    fmi2FreeFMUstateTYPE *free_state = (fmi2FreeFMUstateTYPE *)sym("fmi2FreeFMUstate");
    Shim **p, *s = NULL;
    pthread_mutex_lock(&registry);
    for (p = &live; *p; p = &(*p)->next) {
        if (*p == (Shim *)c) {
            s = *p;
            *p = s->next;
            break;
        }
    }
    pthread_mutex_unlock(&registry);
    if (!s) return;  /* NULL, freed already, or never ours */
    while (s->states) {
        State *st = s->states;
        s->states = st->next;
        if (free_state && s->state != FATAL) free_state(s->inner, &st->inner);
        free(st);
    }
    if (s->state != FATAL && reset) {
        begin(s);
        forget_fast(s);
        fmi2Status st = reset(s->inner);
        s->host.logger = NULL;  /* the host's callbacks end with this instance */
        if (st == fmi2Fatal || s->worst == fmi2Fatal) s->state = FATAL;
        if (st == fmi2OK && s->worst <= fmi2Warning) {
            Shim *oldest = NULL;
            pthread_mutex_lock(&registry);
            s->next = kept;
            kept = s;
            if (++n_kept > MAX_KEPT) {
                Shim **p = &kept;
                while ((*p)->next) p = &(*p)->next;
                oldest = *p;
                *p = NULL;
                n_kept--;
            }
            pthread_mutex_unlock(&registry);
            if (oldest) destroy(oldest);
            return;
        }
    }
    destroy(s);
}

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t n,
                               const fmi2String categories[]) {
    ENTER("fmi2SetDebugLogging", MASK_SetDebugLogging)
    (void)n; (void)categories;
    s->logging = loggingOn;
    return fmi2OK;
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tolDef, fmi2Real tol, fmi2Real t0,
                               fmi2Boolean stopDef, fmi2Real stop) {
    ENTER("fmi2SetupExperiment", MASK_SetupExperiment)
    INNER(fmi2SetupExperiment)
    if (!isfinite(t0) || (stopDef && !(stop >= t0))) {
        shim_log(s, fmi2Error, "fmi2SetupExperiment: startTime = %.17g, stopTime = %.17g: "
                 "the start time must be finite and the stop time (if defined) not before it; "
                 "the call was ignored", t0, stop);
        return fmi2Error;
    }
    begin(s);
    fmi2Status st = end(s, f(s->inner, tolDef, tol, t0, stopDef, stop));
    if (st <= fmi2Warning) s->time = t0;
    return st;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    ENTER("fmi2EnterInitializationMode", MASK_EnterInitializationMode)
    INNER(fmi2EnterInitializationMode)
    begin(s);
    fmi2Status st = end(s, f(s->inner));
    if (st <= fmi2Warning && s->state == INSTANTIATED) s->state = INITIALIZATION_MODE;
    return st;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    ENTER("fmi2ExitInitializationMode", MASK_ExitInitializationMode)
    INNER(fmi2ExitInitializationMode)
    begin(s);
    fmi2Status st = end(s, f(s->inner));
    if (s->state == INITIALIZATION_MODE) s->state = st <= fmi2Warning ? STEP_COMPLETE : ERROR;
    return st;
}

fmi2Status fmi2Terminate(fmi2Component c) {
    ENTER("fmi2Terminate", MASK_Terminate)
    INNER(fmi2Terminate)
    begin(s);
    fmi2Status st = end(s, f(s->inner));
    if (st <= fmi2Warning && s->state & MASK_Terminate) s->state = TERMINATED;
    return st;
}

fmi2Status fmi2Reset(fmi2Component c) {
    ENTER("fmi2Reset", MASK_Reset)
    INNER(fmi2Reset)
    forget_fast(s);  /* the slave is made anew: its arrays go */
    begin(s);
    fmi2Status st = end(s, f(s->inner));
    if (st <= fmi2Warning) {
        s->state = INSTANTIATED;
        s->time = 0.0;
    }
    return st;
}

/* Forward FN(c, ARGS...) in the states MASK, escalating its status. */
#define FORWARD(FN, MASK, PARAMS, ARGS)                                         \
    fmi2Status FN PARAMS {                                                     \
        ENTER(#FN, MASK)                                                       \
        INNER(FN)                                                              \
        begin(s);                                                              \
        return end(s, f ARGS);                                                 \
    }

FORWARD(fmi2GetInteger, MASK_Get,
        (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer v[]),
        (s->inner, vr, n, v))
FORWARD(fmi2GetBoolean, MASK_Get,
        (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[]),
        (s->inner, vr, n, v))
FORWARD(fmi2GetString, MASK_Get,
        (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[]),
        (s->inner, vr, n, v))
FORWARD(fmi2SetInteger, MASK_Set,
        (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer v[]),
        (s->inner, vr, n, v))
FORWARD(fmi2SetBoolean, MASK_Set,
        (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean v[]),
        (s->inner, vr, n, v))
FORWARD(fmi2SetString, MASK_Set,
        (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String v[]),
        (s->inner, vr, n, v))
FORWARD(fmi2GetDirectionalDerivative, MASK_GetDirectionalDerivative,
        (fmi2Component c, const fmi2ValueReference u[], size_t nu, const fmi2ValueReference z[],
         size_t nz, const fmi2Real dv[], fmi2Real dz[]),
        (s->inner, u, nu, z, nz, dv, dz))

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[]) {
    ENTER("fmi2GetReal", MASK_Get)
    INNER(fmi2GetReal)
    Fast *fast = serving(s);
    if (fast && (n == 0 || (vr && v))) {
        size_t i;
        for (i = 0; i < n; i++)
            if (vr[i] >= (fmi2ValueReference)fast->n || !(fast->flags[vr[i]] & F_REAL)) break;
        if (i == n && fast_refresh(fast) == 0) {
            const double *x = fast->v;
            for (i = 0; i < n; i++) v[i] = x[vr[i]];
            return fmi2OK;
        }
    }
    begin(s);
    return end(s, f(s->inner, vr, n, v));
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                       const fmi2Real v[]) {
    ENTER("fmi2SetReal", MASK_Set)
    INNER(fmi2SetReal)
    Fast *fast = serving(s);
    if (fast && (n == 0 || (vr && v))) {
        size_t i;
        for (i = 0; i < n; i++)
            if (vr[i] >= (fmi2ValueReference)fast->n || !(fast->flags[vr[i]] & F_SETTABLE)) break;
        if (i == n) {
            double *x = fast->v;
            for (i = 0; i < n; i++) x[vr[i]] = v[i];
            fast->ctx[CTX_STALE] = 1.0;
            fast->ctx[CTX_DSTALE] = 1.0;
            return fmi2OK;
        }
    }
    begin(s);
    return end(s, f(s->inner, vr, n, v));
}

/* Check the value references and orders of a derivative call against the
 * flag BIT and the highest order MAX; 0 if all are valid. */
static int check_derivatives(Shim *s, const char *call, Fast *fast, const fmi2ValueReference vr[],
                             size_t n, const fmi2Integer order[], int bit, int64_t max) {
    if (n && (!vr || !order)) {
        shim_log(s, fmi2Error, "%s: NULL value references or orders; nothing was done", call);
        return 1;
    }
    for (size_t i = 0; i < n; i++) {
        if (vr[i] >= (fmi2ValueReference)fast->n || !(fast->flags[vr[i]] & bit)) {
            shim_log(s, fmi2Error, "%s: value reference %u is not %s; nothing was done", call,
                     (unsigned)vr[i], bit == F_DER_IN ? "an input that interpolates derivatives"
                     : "an output whose derivatives this FMU serves");
            return 1;
        }
        if (order[i] < 1 || order[i] > max) {
            shim_log(s, fmi2Error, "%s: order %d of value reference %u: this FMU %s orders 1..%d; "
                     "nothing was done", call, (int)order[i], (unsigned)vr[i],
                     bit == F_DER_IN ? "interpolates" : "serves", (int)max);
            return 1;
        }
    }
    return 0;
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                       const fmi2Integer order[], const fmi2Real v[]) {
    ENTER("fmi2SetRealInputDerivatives", MASK_SetRealInputDerivatives)
    Fast *fast = fast_table(s);
    if (!fast || fast->in_order < 1) {
        shim_log(s, fmi2Error, "fmi2SetRealInputDerivatives: this FMU does not interpolate its "
                 "inputs (canInterpolateInputs = false); nothing was done");
        return fmi2Error;
    }
    if (check_derivatives(s, "fmi2SetRealInputDerivatives", fast, vr, n, order, F_DER_IN,
                          fast->in_order))
        return fmi2Error;
    for (size_t i = 0; i < n; i++) {
        if (!isfinite(v[i])) {
            shim_log(s, fmi2Error, "fmi2SetRealInputDerivatives: derivative of order %d of "
                     "value reference %u is %g, not finite; nothing was done", (int)order[i],
                     (unsigned)vr[i], v[i]);
            return fmi2Error;
        }
    }
    for (size_t i = 0; i < n; i++) {
        fast->din[(order[i] - 1) * fast->n + vr[i]] = v[i];
        if (order[i] > fast->ctx[CTX_ORDER]) fast->ctx[CTX_ORDER] = order[i];
    }
    return fmi2OK;
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                        const fmi2Integer order[], fmi2Real v[]) {
    ENTER("fmi2GetRealOutputDerivatives", MASK_GetRealOutputDerivatives)
    Fast *fast = fast_table(s);
    if (!fast || fast->out_order < 1) {
        shim_log(s, fmi2Error, "fmi2GetRealOutputDerivatives: this FMU serves no output "
                 "derivatives (maxOutputDerivativeOrder = 0); nothing was read");
        return fmi2Error;
    }
    if (check_derivatives(s, "fmi2GetRealOutputDerivatives", fast, vr, n, order, F_DER_OUT,
                          fast->out_order))
        return fmi2Error;
    if (n == 0) return fmi2OK;
    if (!v) return fmi2Error;
    if (fast->ctx[CTX_DSTALE] != 0.0) {
        Fast *fast_call = serving(s);
        if (fast_call && fast->derivatives &&
            fast->derivatives(fast->ctx[CTX_TIME], 0.0, fast->table) == 0) {
            fast->ctx[CTX_DSTALE] = 0.0;
        } else {  /* the slave computes them when its outputs are read */
            fmi2GetRealTYPE *get = (fmi2GetRealTYPE *)sym("fmi2GetReal");
            fmi2Status st;
            if (!get) return fmi2Error;
            begin(s);
            st = end(s, get(s->inner, vr, 1, v));
            if (st > fmi2Warning) return st;
        }
    }
    for (size_t i = 0; i < n; i++) v[i] = fast->dout[(order[i] - 1) * fast->n + vr[i]];
    return fmi2OK;
}
FORWARD(fmi2CancelStep, MASK_CancelStep, (fmi2Component c), (s->inner))
FORWARD(fmi2GetStatus, MASK_GetStatus,
        (fmi2Component c, const fmi2StatusKind k, fmi2Status *v), (s->inner, k, v))
FORWARD(fmi2GetRealStatus, MASK_GetStatus,
        (fmi2Component c, const fmi2StatusKind k, fmi2Real *v), (s->inner, k, v))
FORWARD(fmi2GetIntegerStatus, MASK_GetStatus,
        (fmi2Component c, const fmi2StatusKind k, fmi2Integer *v), (s->inner, k, v))
FORWARD(fmi2GetBooleanStatus, MASK_GetStatus,
        (fmi2Component c, const fmi2StatusKind k, fmi2Boolean *v), (s->inner, k, v))
FORWARD(fmi2GetStringStatus, MASK_GetStatus,
        (fmi2Component c, const fmi2StatusKind k, fmi2String *v), (s->inner, k, v))

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSetPrior) {
    ENTER("fmi2DoStep", MASK_DoStep)
    INNER(fmi2DoStep)
    double tol = 1e-9 * fmax(1.0, fabs(s->time));
    if (!(h > 0.0) || !isfinite(h)) {
        shim_log(s, fmi2Error, "fmi2DoStep: communicationStepSize = %.17g at t = %.17g s: it must "
                 "be > 0 and finite; the step was not taken", h, s->time);
        return fmi2Error;
    }
    if (!(fabs(t - s->time) <= tol)) {
        shim_log(s, fmi2Error, "fmi2DoStep: currentCommunicationPoint = %.17g s is not this "
                 "FMU's time %.17g s (the start time, then the end of the last step); the step "
                 "was not taken", t, s->time);
        return fmi2Error;
    }
    Fast *fast = serving(s);
    if (fast && fast->step && fast_refresh(fast) == 0 && fast->step(t, h, fast->table) == 0) {
        int order = (int)fast->ctx[CTX_ORDER];
        if (order > 0) {  /* the input derivatives are used up */
            memset(fast->din, 0, (size_t)order * (size_t)fast->n * sizeof(double));
            fast->ctx[CTX_ORDER] = 0.0;
        }
        fast->ctx[CTX_TIME] = t + h;
        if (fast->lazy != LAZY_HOLD) fast->ctx[CTX_STALE] = 1.0;
        fast->ctx[CTX_DSTALE] = 1.0;
        s->time = t + h;
        return fmi2OK;
    }
    begin(s);
    fmi2Status st = end(s, f(s->inner, t, h, noSetPrior));
    if (s->state == STEP_COMPLETE) {
        if (st <= fmi2Warning) s->time = t + h;
        else if (st == fmi2Discard) s->state = STEP_FAILED;
    }
    return st;
}

/* -- FMU states ------------------------------------------------------------------------ */

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *state) {
    ENTER("fmi2GetFMUstate", MASK_FMUstate)
    INNER(fmi2GetFMUstate)
    fmi2FreeFMUstateTYPE *free_state = (fmi2FreeFMUstateTYPE *)sym("fmi2FreeFMUstate");
    State *old = NULL, *w;
    fmi2FMUstate inner = NULL;
    if (!state) {
        shim_log(s, fmi2Error, "fmi2GetFMUstate: the state pointer is NULL");
        return fmi2Error;
    }
    if (*state) {
        old = find_state(s, *state);
        if (!old) {
            shim_log(s, fmi2Error, "fmi2GetFMUstate: *FMUstate is neither NULL nor a state of "
                     "this instance; pass NULL to get a new state");
            return fmi2Error;
        }
    }
    begin(s);
    fmi2Status st = end(s, f(s->inner, &inner));
    if (st > fmi2Warning) return st;
    if (old) {
        if (free_state) free_state(s->inner, &old->inner);
        w = old;
    } else {
        w = (State *)calloc(1, sizeof(State));
        if (!w) {
            if (free_state) free_state(s->inner, &inner);
            shim_log(s, fmi2Error, "fmi2GetFMUstate: out of memory");
            return fmi2Error;
        }
        w->next = s->states;
        s->states = w;
    }
    w->inner = inner;
    w->state = s->state;
    w->time = s->time;
    *state = w;
    return st;
}

static State *known_state(Shim *s, const char *call, fmi2FMUstate state) {
    State *w = state ? find_state(s, state) : NULL;
    if (!w) shim_log(s, fmi2Error, "%s: %p is not a state of this instance (got from its "
                     "fmi2GetFMUstate or fmi2DeSerializeFMUstate and not freed); the call was "
                     "ignored", call, state);
    return w;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate state) {
    ENTER("fmi2SetFMUstate", MASK_FMUstate)
    INNER(fmi2SetFMUstate)
    State *w = known_state(s, "fmi2SetFMUstate", state);
    if (!w) return fmi2Error;
    begin(s);
    fmi2Status st = end(s, f(s->inner, w->inner));
    if (st <= fmi2Warning) {
        s->state = w->state;
        s->time = w->time;
    }
    return st;
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *state) {
    ENTER("fmi2FreeFMUstate", MASK_FMUstate)
    INNER(fmi2FreeFMUstate)
    State **p;
    if (!state || !*state) return fmi2OK;  /* nothing to free */
    for (p = &s->states; *p && *p != (State *)*state; p = &(*p)->next) {}
    if (!*p) {
        known_state(s, "fmi2FreeFMUstate", *state);
        return fmi2Error;
    }
    State *w = *p;
    *p = w->next;
    begin(s);
    fmi2Status st = end(s, f(s->inner, &w->inner));
    free(w);
    *state = NULL;
    return st;
}

/* Serialized state: header, GUID, then the inner binary's bytes. */
#define MAGIC "AUV2SMS1"
typedef struct {
    char magic[8];
    uint32_t state;
    uint32_t guid_len;
    double time;
    uint64_t checksum;  /* FNV-1a of the inner bytes */
    uint64_t inner_len;
} Header;

static uint64_t fnv1a(const unsigned char *p, size_t n) {
    uint64_t h = 1469598103934665603ULL;
    for (size_t i = 0; i < n; i++) {
        h ^= p[i];
        h *= 1099511628211ULL;
    }
    return h;
}

static fmi2Status inner_size(Shim *s, State *w, size_t *n) {
    INNER(fmi2SerializedFMUstateSize)
    begin(s);
    return end(s, f(s->inner, w->inner, n));
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate state, size_t *size) {
    ENTER("fmi2SerializedFMUstateSize", MASK_FMUstate)
    State *w = known_state(s, "fmi2SerializedFMUstateSize", state);
    size_t n = 0;
    if (!w || !size) return fmi2Error;
    fmi2Status st = inner_size(s, w, &n);
    if (st <= fmi2Warning) *size = sizeof(Header) + strlen(s->guid) + n;
    return st;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate state, fmi2Byte bytes[],
                                 size_t size) {
    ENTER("fmi2SerializeFMUstate", MASK_FMUstate)
    INNER(fmi2SerializeFMUstate)
    State *w = known_state(s, "fmi2SerializeFMUstate", state);
    size_t n = 0, g = strlen(s->guid);
    Header h;
    if (!w) return fmi2Error;
    fmi2Status st = inner_size(s, w, &n);
    if (st > fmi2Warning) return st;
    if (!bytes || size < sizeof(Header) + g + n) {
        shim_log(s, fmi2Error, "fmi2SerializeFMUstate: the buffer has %zu bytes, the state needs "
                 "%zu (fmi2SerializedFMUstateSize)", size, sizeof(Header) + g + n);
        return fmi2Error;
    }
    begin(s);
    st = end(s, f(s->inner, w->inner, bytes + sizeof(Header) + g, n));
    if (st > fmi2Warning) return st;
    memcpy(h.magic, MAGIC, 8);
    h.state = (uint32_t)w->state;
    h.guid_len = (uint32_t)g;
    h.time = w->time;
    h.inner_len = n;
    h.checksum = fnv1a((const unsigned char *)bytes + sizeof(Header) + g, n);
    memcpy(bytes, &h, sizeof(Header));
    memcpy(bytes + sizeof(Header), s->guid, g);
    return st;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte bytes[], size_t size,
                                   fmi2FMUstate *state) {
    ENTER("fmi2DeSerializeFMUstate", MASK_FMUstate)
    INNER(fmi2DeSerializeFMUstate)
    fmi2FreeFMUstateTYPE *free_state = (fmi2FreeFMUstateTYPE *)sym("fmi2FreeFMUstate");
    Header h;
    size_t g = strlen(s->guid);
    fmi2FMUstate inner = NULL;
    if (!state) {
        shim_log(s, fmi2Error, "fmi2DeSerializeFMUstate: the state pointer is NULL");
        return fmi2Error;
    }
    if (!bytes || size < sizeof(Header) || memcmp(bytes, MAGIC, 8) != 0) {
        shim_log(s, fmi2Error, "fmi2DeSerializeFMUstate: %zu bytes that are not a state "
                 "serialized by this FMU (no header); nothing was changed", size);
        return fmi2Error;
    }
    memcpy(&h, bytes, sizeof(Header));
    if (h.guid_len > size - sizeof(Header) || h.guid_len != g ||
        memcmp(bytes + sizeof(Header), s->guid, g) != 0) {
        int shown = h.guid_len <= size - sizeof(Header) && h.guid_len < 200 ? (int)h.guid_len : 0;
        shim_log(s, fmi2Error, "fmi2DeSerializeFMUstate: the state is of another FMU (GUID "
                 "'%.*s', this one is '%s'); nothing was changed", shown,
                 bytes + sizeof(Header), s->guid);
        return fmi2Error;
    }
    if (h.inner_len != size - sizeof(Header) - g ||
        h.checksum != fnv1a((const unsigned char *)bytes + sizeof(Header) + g, h.inner_len) ||
        !(h.state & ALIVE) || (h.state & (h.state - 1)) || !isfinite(h.time)) {
        shim_log(s, fmi2Error, "fmi2DeSerializeFMUstate: the serialized state is corrupted "
                 "(its size or checksum does not match); nothing was changed");
        return fmi2Error;
    }
    begin(s);
    fmi2Status st = end(s, f(s->inner, bytes + sizeof(Header) + g, h.inner_len, &inner));
    if (st > fmi2Warning) return st;
    State *w = (State *)calloc(1, sizeof(State));
    if (!w) {
        if (free_state) free_state(s->inner, &inner);
        shim_log(s, fmi2Error, "fmi2DeSerializeFMUstate: out of memory");
        return fmi2Error;
    }
    w->inner = inner;
    w->state = (int)h.state;
    w->time = h.time;
    w->next = s->states;
    s->states = w;
    *state = w;
    return st;
}
