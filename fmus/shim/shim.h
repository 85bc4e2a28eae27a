/*
 * The status shim: the front of a pythonfmu co-simulation binary for FMI 2.0
 * and FMI 3.0 hosts, co-simulation and (for the FMUs with continuous states)
 * model exchange.
 *
 * pythonfmu's binary (<model>.pythonfmu.so, <model>.pythonfmu.dll on
 * Windows, shipped next to this one) runs the slave class in the host's
 * interpreter or in one it starts.  This shim finds a Python runtime for
 * it, loads it and stands in front of every call.  The same sources build
 * for linux64 (gcc) and win64 (mingw-w64); what differs is in the platform
 * and runtime files below.
 * One file a concern, all behind this header:
 *
 *   runtime.c      finding and loading a Python runtime in a host without one
 *   load.c         loading pythonfmu's binary, releasing it at exit, the GUID
 *   log.c          the host's logger, the statuses the slaves log
 *   front.c        the state machine: every FMI call checked, then forwarded
 *   fmi3.c         the FMI 3.0 front: its calls checked, then served by the FMI 2.0 ones
 *   instances.c    fmi2Instantiate, fmi2FreeInstance, reuse of freed instances
 *   fastpath.c     calls served from the slave's arrays without Python
 *   derivatives.c  fmi2SetRealInputDerivatives, fmi2GetRealOutputDerivatives
 *   me.c           model exchange: time, continuous states, their derivatives
 *                  (for both versions: fmi3.c serves FMI 3.0's through it)
 *   fmustate.c     FMU states, their registry and their serialized form
 *   platform_posix.c, platform_win32.c
 *                  loading libraries, this binary's path, locks: one of the
 *                  two is compiled, the other is empty
 *   runtime_win32.c  what runtime.c does, on Windows (runtime.c is empty there)
 *
 * and fast_layout.h, the layout shared with Python, generated from
 * fmus/fastpath.py by fmus/build.py.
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
 * internal error; from there the standard's ways out apply.  A model-exchange
 * instance (me.c) moves through the states of FMI 2.0 model exchange
 * (section 3.2.3: instantiated, initializationMode, eventMode,
 * continuousTimeMode, terminated, error, fatal), checked the same way, over
 * the same co-simulation instance of pythonfmu's binary.
 *
 * Interrupts.  A KeyboardInterrupt raised inside the slave (Ctrl-C in a
 * Python host) is caught there and logged with category "interrupt": the
 * call returns fmi2Error and the shim raises the interrupt again in the host
 * (PyErr_SetInterrupt), where it belongs (end() in log.c).
 */
#ifndef AUV2SM_SHIM_H
#define AUV2SM_SHIM_H

#define _GNU_SOURCE
#ifdef _WIN32
#define __USE_MINGW_ANSI_STDIO 1  /* C99 printf: %zu, %llx as on Linux */
#endif
#include <stddef.h>
#include <stdint.h>
#ifndef _WIN32
#include <pthread.h>
#endif

#include "fast_layout.h"
#include "fmi2Functions.h"

/* The states of FMI 2.0 co-simulation, one bit each. */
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
    EVENT_MODE = 1 << 9,            /* model exchange */
    CONTINUOUS_TIME_MODE = 1 << 10, /* model exchange */
};
#define N_STATES 11
/* The states each interface's instances go through. */
#define ME_STATES (INSTANTIATED | INITIALIZATION_MODE | EVENT_MODE | CONTINUOUS_TIME_MODE | \
                   TERMINATED | ERROR | FATAL)
#define CS_STATES ((1 << N_STATES) - 1 - (EVENT_MODE | CONTINUOUS_TIME_MODE))

/* States in which each function may be called (FMI 2.0, sections 4.2.4 and
 * 3.2.3: an instance is in the states of its interface only). */
#define MODES (EVENT_MODE | CONTINUOUS_TIME_MODE)
#define ALIVE (INSTANTIATED | INITIALIZATION_MODE | STEP_COMPLETE | STEP_FAILED | \
               STEP_CANCELED | TERMINATED | ERROR | MODES)
#define MASK_SetDebugLogging (ALIVE | STEP_IN_PROGRESS)
#define MASK_SetupExperiment INSTANTIATED
#define MASK_EnterInitializationMode INSTANTIATED
#define MASK_ExitInitializationMode INITIALIZATION_MODE
#define MASK_Terminate (STEP_COMPLETE | STEP_FAILED | MODES)
#define MASK_Reset ALIVE
#define MASK_Get (INITIALIZATION_MODE | STEP_COMPLETE | STEP_FAILED | STEP_CANCELED | \
                  TERMINATED | ERROR | MODES)
#define MASK_Set (INSTANTIATED | INITIALIZATION_MODE | STEP_COMPLETE | EVENT_MODE)
#define MASK_SetReal (MASK_Set | CONTINUOUS_TIME_MODE)
#define MASK_FMUstate ALIVE
#define MASK_GetDirectionalDerivative MASK_Get
#define MASK_SetRealInputDerivatives (INSTANTIATED | INITIALIZATION_MODE | STEP_COMPLETE)
#define MASK_GetRealOutputDerivatives (STEP_COMPLETE | STEP_FAILED | STEP_CANCELED | \
                                       TERMINATED | ERROR)
#define MASK_DoStep STEP_COMPLETE
#define MASK_CancelStep STEP_IN_PROGRESS
#define MASK_GetStatus (STEP_COMPLETE | STEP_IN_PROGRESS | STEP_FAILED | TERMINATED)
#define MASK_EnterEventMode MODES
#define MASK_NewDiscreteStates EVENT_MODE
#define MASK_EnterContinuousTimeMode EVENT_MODE
#define MASK_CompletedIntegratorStep CONTINUOUS_TIME_MODE
#define MASK_SetTime MODES
#define MASK_SetContinuousStates CONTINUOUS_TIME_MODE
#define MASK_GetEventIndicators (INITIALIZATION_MODE | MODES | TERMINATED | ERROR)
#define MASK_GetContinuousStates MASK_GetEventIndicators
#define MASK_GetDerivatives (MODES | TERMINATED | ERROR)
#define MASK_GetNominalsOfContinuousStates (INSTANTIATED | MODES | TERMINATED | ERROR)

/* An FMU state handed out (fmustate.c). */
typedef struct State {
    fmi2FMUstate inner;
    int state;
    double time;
    struct State *next;
} State;

/* An instance: the inner binary's, and what the shim keeps about it. */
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
    int me;                           /* instantiated for model exchange */
    struct Shim *next;
} Shim;

/* Printf-like functions: checked as GNU printf (mingw's C99 stdio on Windows). */
#define SHIM_PRINTF(fmt, args) __attribute__((format(gnu_printf, fmt, args)))

/* platform_posix.c, platform_win32.c */
#ifdef _WIN32
typedef struct { void *ptr; } plat_mutex;  /* an SRWLOCK */
#define PLAT_MUTEX_INIT {0}                 /* SRWLOCK_INIT */
void plat_error_text(unsigned long err, char *out, size_t size);
#else
typedef pthread_mutex_t plat_mutex;
#define PLAT_MUTEX_INIT PTHREAD_MUTEX_INITIALIZER
#endif
void *plat_open(const char *path, int global);  /* NULL: plat_open_error() says why */
const char *plat_open_error(void);
void *plat_sym(void *lib, const char *name);
void *plat_process_sym(const char *name);       /* NAME in the process's Python */
int plat_self(char *path, size_t size);         /* this binary's path; 0 if found */
int plat_pin_self(void);                        /* never unload this binary; 0 if done */
void plat_lock(plat_mutex *m);
void plat_unlock(plat_mutex *m);

/* runtime.c, runtime_win32.c */
int runtime_ensure(char *report, size_t size);
const char *runtime_chosen(void);
void runtime_enter(void);
void runtime_leave(void);

/* load.c */
void *load_inner(void);
void *sym(const char *name);
char *model_guid(void);
int model_exchange_declared(void);
const char *load_error(void);
int fmu_folder(char *path, size_t size);

/* log.c */
void shim_logger(fmi2ComponentEnvironment env, fmi2String instance, fmi2Status status,
                 fmi2String category, fmi2String message, ...);
void shim_log(Shim *s, fmi2Status status, const char *fmt, ...)
    SHIM_PRINTF(3, 4);
void log_direct(const fmi2CallbackFunctions *f, fmi2String name, const char *fmt, ...)
    SHIM_PRINTF(3, 4);
/* snprintf at the end of BUF (of SIZE), cutting what does not fit (the messages are for people). */
void appendf(char *buf, size_t size, const char *fmt, ...) SHIM_PRINTF(3, 4);
fmi2Status refuse(Shim *s, const char *call, int mask);
fmi2Status refuse_as(Shim *s, const char *call, int mask, const char *standard,
                     const char *const names[N_STATES]);
void begin(Shim *s);
fmi2Status end(Shim *s, fmi2Status st);

/* instances.c */
Shim *find(fmi2Component c);

/* fastpath.c */
Fast *fast_table(Shim *s);
Fast *serving(Shim *s);
int fast_refresh(Fast *f);
void forget_fast(Shim *s);
int fast_get_real(Shim *s, const fmi2ValueReference vr[], size_t n, fmi2Real v[]);
int fast_set_real(Shim *s, const fmi2ValueReference vr[], size_t n, const fmi2Real v[]);
int fast_do_step(Shim *s, fmi2Real t, fmi2Real h);

/* me.c: the nominals and the derivatives of the continuous states, in any state */
fmi2Status me_nominals(Shim *s, const char *call, double x[], size_t nx);
fmi2Status me_derivatives(Shim *s, const char *call, double dx[], size_t nx);

/* fmustate.c */
void free_states(Shim *s);

/* The instance C (declared SHIM S), refused unless it is live and in MASK. */
#define ENTER(CALL, MASK)                                                      \
    Shim *s = find(c);                                                         \
    if (!s) return fmi2Error;                                                  \
    if (!(s->state & (MASK))) return refuse(s, CALL, MASK);

/* ENTER for a call of one interface: ME 1 for model exchange, 0 for
 * co-simulation; an instance of the other interface refuses it. */
#define ENTER_ONLY(CALL, MASK, ME)                                             \
    Shim *s = find(c);                                                         \
    if (!s) return fmi2Error;                                                  \
    if (s->me != (ME)) return refuse(s, CALL, 0);                              \
    if (!(s->state & (MASK))) return refuse(s, CALL, MASK);

/* The inner function FN, looked up once. */
#define INNER(FN) \
    static FN##TYPE *f = NULL; \
    if (!f) f = (FN##TYPE *)sym(#FN); \
    if (!f) return fmi2Error;

#endif
