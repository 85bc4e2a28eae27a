/*
 * The host's logger, and the status of a forwarded call.
 *
 * Status.  pythonfmu returns only fmi2OK, fmi2Discard (do_step returned
 * False) or fmi2Fatal (a Python exception).  The slaves report a refused call
 * by logging with fmi2Error status (and never let an exception reach the
 * wrapper); the shim returns the worst status logged during a call when it is
 * worse than the one returned.  The inner binary always logs; messages of
 * status fmi2Error and worse are forwarded always, others only when the host
 * asked for logging (fmi2Instantiate loggingOn / fmi2SetDebugLogging).
 */
#include "shim.h"  /* first: it defines _GNU_SOURCE */

#include <stdarg.h>
#include <stdio.h>
#include <string.h>

static const char *const STATE_NAMES[N_STATES] = {
    "instantiated", "initializationMode", "stepComplete", "stepInProgress",
    "stepFailed", "stepCanceled", "terminated", "error", "fatal", "eventMode",
    "continuousTimeMode",
};

/* The host's logger gets the message already formatted, with every '%'
 * doubled and no arguments: a host that formats it (fmusim, fmpy's proxy)
 * prints it as is, and one that cannot format variadic arguments (a ctypes
 * logger) still gets the text, not a bare "%s". */
static void escape(const char *text, char *out, size_t size) {
    size_t j = 0;
    for (size_t i = 0; text[i] && j + 2 < size; i++) {
        if (text[i] == '%') out[j++] = '%';
        out[j++] = text[i];
    }
    out[j] = '\0';
}

static void forward(Shim *s, fmi2Status status, fmi2String category, const char *text) {
    char out[16384];
    escape(text, out, sizeof(out));
    s->host.logger(s->host.componentEnvironment, s->name, status, category, out);
}

void shim_logger(fmi2ComponentEnvironment env, fmi2String instance, fmi2Status status,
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

void appendf(char *buf, size_t size, const char *fmt, ...) {
    size_t n = strlen(buf);
    va_list ap;
    if (n + 1 >= size) return;
    va_start(ap, fmt);
    vsnprintf(buf + n, size - n, fmt, ap);
    va_end(ap);
}

void shim_log(Shim *s, fmi2Status status, const char *fmt, ...) {
    char buf[2048];
    va_list ap;
    if (!s->host.logger) return;
    va_start(ap, fmt);
    vsnprintf(buf, sizeof(buf), fmt, ap);
    va_end(ap);
    forward(s, status, status >= fmi2Error ? "logStatusError" : "logAll", buf);
}

static const char *state_name(int state, const char *const names[N_STATES]) {
    for (int i = 0; i < N_STATES; i++)
        if (state == (1 << i)) return names[i];
    return "unknown";
}

fmi2Status refuse(Shim *s, const char *call, int mask) {
    return refuse_as(s, call, mask, s->me ? "FMI 2.0 model exchange" : "FMI 2.0 co-simulation",
                     STATE_NAMES);
}

/* refuse() in the words of STANDARD, whose states are NAMES. */
fmi2Status refuse_as(Shim *s, const char *call, int mask, const char *standard,
                     const char *const names[N_STATES]) {
    char allowed[256] = "";
    const char *interface = s->me ? "model exchange" : "co-simulation";
    mask &= s->me ? ME_STATES : CS_STATES;
    if (!mask) {  /* STANDARD names the version and the instance's interface */
        shim_log(s, fmi2Error, "%s: not a call of %s (this instance was instantiated "
                 "for %s); the call was ignored", call, standard, interface);
        return fmi2Error;
    }
    for (int i = 0; i < N_STATES; i++) {
        if (!(mask & (1 << i))) continue;
        if (allowed[0]) strcat(allowed, ", ");
        strcat(allowed, names[i]);
    }
    shim_log(s, fmi2Error,
             "%s: not allowed in state %s (%s allows it in: %s); "
             "the call was ignored", call, state_name(s->state, names), standard, allowed);
    return fmi2Error;
}

/* Before every forwarded call. */
void begin(Shim *s) {
    s->worst = fmi2OK;
    s->internal = 0;
    s->interrupted = 0;
}

/* The status of a forwarded call; an internal error or fmi2Fatal moves the
 * instance to the error or fatal state, an interrupt goes on in the host. */
fmi2Status end(Shim *s, fmi2Status st) {
    if (s->worst > st) st = s->worst;
    if (st == fmi2Fatal) {
        s->state = FATAL;
    } else if (s->internal) {
        s->state = ERROR;
    }
    if (s->interrupted) {
        void (*interrupt)(void) = (void (*)(void))plat_process_sym("PyErr_SetInterrupt");
        if (interrupt) interrupt();
    }
    return st;
}

/* Log to the host's callbacks F before there is an instance (fmi2Instantiate
 * refusing), formatted and escaped as forward() does. */
void log_direct(const fmi2CallbackFunctions *f, fmi2String name, const char *fmt, ...) {
    char buf[8192], out[16384];
    va_list ap;
    if (!f || !f->logger) return;
    va_start(ap, fmt);
    vsnprintf(buf, sizeof(buf), fmt, ap);
    va_end(ap);
    escape(buf, out, sizeof(out));
    f->logger(f->componentEnvironment, name ? name : "", fmi2Error, "logStatusError", out);
}
